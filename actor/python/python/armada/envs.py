"""The Gymnasium classes around the native environments."""

from __future__ import annotations

import json
import math
from typing import Any, Mapping

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _native


def _toml_value(value: Any) -> str:
    """A Python value as a TOML literal (the right-hand side of ``--set KEY=VALUE``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"configuration values must be finite, not {value}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot set a configuration value of type {type(value).__name__}")


def _overrides(config: Mapping[str, Any] | None, **keys: Any) -> list[str]:
    """``KEY=VALUE`` overrides from a mapping of dotted keys (and named keyword keys)."""
    items = dict(config or {})
    items.update({k: v for k, v in keys.items() if v is not None})
    return [f"{k}={_toml_value(v)}" for k, v in items.items()]


def _render_mode(mode: str | None) -> str | None:
    if mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', not {mode!r}")
    return mode


def _seed_from(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**63 - 1))


class PushGraspEnv(gymnasium.Env):
    """Push-grasp (Zeng et al. 2018's task): clear the workspace of blocks.

    Observation: ``{"colour": uint8 (rows, cols, 3), "depth": float32 (rows, cols)}``,
    the top-down heightmaps (2 mm cells, heights in metres above the table).
    Action: ``MultiDiscrete([2, rotations, rows, cols])``: primitive (0 push, 1 grasp),
    rotation k (angle k * 360 / rotations degrees), and the heightmap pixel.
    Reward: the reference's (1 for a grasp that lifts a block, 0.5 for a push that
    changed the scene, minus a penalty per block pushed out of the workspace).
    ``terminated``: no block is left; ``truncated``: too many actions in a row changed
    nothing, with blocks left (the reference's reset rule).

    Scenes: ``objects`` blocks dropped at random (``novel=True``: the novel shapes;
    ``training=True``: with the generated structured arrangements of training), or a
    preset arrangement file (``scenario="scenarios/push-grasp/...toml"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        objects: int | None = None,
        novel: bool = False,
        training: bool = False,
        scenario: str | None = None,
        config: Mapping[str, Any] | None = None,
        config_file: str | None = None,
        render_mode: str | None = None,
    ):
        self.render_mode = _render_mode(render_mode)
        self._core = _native.PushGraspCore(
            overrides=_overrides(config),
            config_file=config_file,
            scenario=scenario,
            objects=objects,
            novel=novel,
            training=training,
        )
        rows, cols = self._core.shape
        self.observation_space = spaces.Dict(
            {
                "colour": spaces.Box(0, 255, (rows, cols, 3), np.uint8),
                "depth": spaces.Box(-1.0, 1.0, (rows, cols), np.float32),
            }
        )
        self.action_space = spaces.MultiDiscrete([2, self._core.rotations, rows, cols])
        self._last: dict[str, np.ndarray] | None = None

    def _obs(self, views) -> dict[str, np.ndarray]:
        colour, depth = views
        self._last = {"colour": colour, "depth": depth}
        return self._last

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self._obs(self._core.reset(_seed_from(self.np_random))), {}

    def step(self, action):
        primitive, rotation, row, col = (int(a) for a in np.asarray(action).reshape(4))
        views, reward, terminated, truncated, info = self._core.step(primitive, rotation, row, col)
        return self._obs(views), float(reward), bool(terminated), bool(truncated), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._last is None:
            self._obs(self._core.observe())
        return self._last["colour"]

    def close(self):
        self._last = None


class PickPlaceEnv(gymnasium.Env):
    """Pick-place (seed 001's task): a 7-DOF Panda moves objects between two trays.

    Observation: ``{"image": uint8 (64, 64, 3), "state": float32 (26,)}``.
    Action: ``Box(-1, 1, (7,))``: hand motion (x, y, z), rotation (3) and gripper.
    ``mode="hybrid"``: the policy approaches and a scripted grasp takes over from stage
    1 (seed 001's hybrid environment); ``"pure"``: the policy controls everything.
    ``info["is_success"]``: every object reached its goal. ``truncated``: the episode hit
    its step limit.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        mode: str = "hybrid",
        objects: int = 1,
        config: Mapping[str, Any] | None = None,
        config_file: str | None = None,
        render_mode: str | None = None,
    ):
        self.render_mode = _render_mode(render_mode)
        self._core = _native.PickPlaceCore(
            overrides=_overrides(
                config, **{"sim.pick-place.mode": mode, "sim.pick-place.num_objects": objects}
            ),
            config_file=config_file,
        )
        side = self._core.image_size
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (side, side, 3), np.uint8),
                "state": spaces.Box(-np.inf, np.inf, (_native.STATE_DIM,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (_native.ACTION_DIM,), np.float32)

    @staticmethod
    def _obs(views) -> dict[str, np.ndarray]:
        image, state = views
        return {"image": image, "state": state}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self._obs(self._core.reset(_seed_from(self.np_random))), {}

    def step(self, action):
        a = np.ascontiguousarray(action, dtype=np.float32).reshape(-1)
        views, reward, terminated, truncated, info = self._core.step(a)
        return self._obs(views), float(reward), bool(terminated), bool(truncated), info

    def expert_action(self) -> np.ndarray:
        """The scripted expert's action in the current state (for demonstrations)."""
        return self._core.expert_action()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._core.render()
