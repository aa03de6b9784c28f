"""Vectorised environments: N scenes stepped together on Rust threads."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _native
from .envs import _overrides


class PickPlaceVectorEnv(VectorEnv):
    """``n`` pick-place scenes, each step run with the GIL released on the env's own
    Rust threads, one per core, which share the scenes and their camera rows.

    Gymnasium's vector API with next-step autoreset: the step after an episode ended
    returns that scene's first observation of a new episode (reward 0). ``infos`` holds
    one array per key (Gymnasium's vector convention).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        n: int,
        mode: str = "hybrid",
        objects: int = 1,
        config: Mapping[str, Any] | None = None,
        config_file: str | None = None,
    ):
        self._core = _native.PickPlaceVecCore(
            n,
            overrides=_overrides(
                config, **{"sim.pick-place.mode": mode, "sim.pick-place.num_objects": objects}
            ),
            config_file=config_file,
        )
        side = self._core.image_size
        self.num_envs = n
        self.single_observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (side, side, 3), np.uint8),
                "state": spaces.Box(-np.inf, np.inf, (_native.STATE_DIM,), np.float32),
            }
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (_native.ACTION_DIM,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, (list, tuple)):
            seeds = [int(s) for s in seed]
        else:
            if seed is not None:
                self._rng = np.random.default_rng(seed)
            seeds = [int(s) for s in self._rng.integers(0, 2**63 - 1, self.num_envs)]
        images, states = self._core.reset(seeds)
        return {"image": images, "state": states}, {}

    def step(self, actions):
        a = np.ascontiguousarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        images, states, rewards, terminated, truncated, info = self._core.step(a)
        return {"image": images, "state": states}, rewards, terminated, truncated, info
