"""Armada's environments from Python.

Two Gymnasium environments whose physics (rapier3d) runs in Rust with the GIL
released:

- ``armada.PushGraspEnv`` (``gymnasium.make("armada/PushGrasp-v0")``): a UR5 with a
  parallel-jaw gripper pushes and grasps blocks; observations are the colour and depth
  heightmaps, an action is (primitive, rotation, row, column).
- ``armada.PickPlaceEnv`` (``gymnasium.make("armada/PickPlace-v0")``): a Panda moves
  objects between two trays; observations are a 64x64 RGB image and a 26-d state, an
  action is 7 numbers in [-1, 1].

Every key of Armada's configuration (``armada config`` prints them) can be set with
``config={"sim.pick-place.friction": 0.9}``.
"""

import gymnasium

from . import _native, vector
from .envs import PickPlaceEnv, PushGraspEnv

__all__ = ["PickPlaceEnv", "PushGraspEnv", "default_config", "vector"]


def default_config() -> str:
    """Every configuration key and its default, as TOML."""
    return _native.default_config()


for _id, _entry in (
    ("armada/PushGrasp-v0", "armada.envs:PushGraspEnv"),
    ("armada/PickPlace-v0", "armada.envs:PickPlaceEnv"),
):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry)
