#!/usr/bin/env python3
"""Armada's environments from Python, measured as `armada bench sim` measures them in
Rust, one JSON line per figure ({"bench", "value", "unit"}):

- py_pp_steps_per_s: pick-place control steps/s, pure mode, ground-truth object
  position, the 64x64 image rendered each step, uniform random actions, resets
  included (Rust: pp_steps_image_per_s);
- py_pp_vector_steps_per_s_N: the same over PickPlaceVectorEnv(N), scene steps/s;
- py_pg_actions_per_s: push-grasp actions/s on 10 blocks, alternating push and grasp
  at the highest cell, one renderer thread (Rust: pg_actions_per_s);
- with --panda, in the same minute: panda_pp_steps_per_s, panda-gym's
  PandaPickAndPlace-v3 steps/s with random actions (pybullet DIRECT, no images, resets
  included), and py_pp_vs_panda_ratio = py_pp_steps_per_s / panda_pp_steps_per_s
  (needs `pip install panda-gym`).

    RAYON_NUM_THREADS=1 python actor/python/bench/bench_envs.py [--scale S] [--panda]
"""

import argparse
import json
import os
import time

import numpy as np

os.environ.setdefault("RAYON_NUM_THREADS", "1")
import armada  # noqa: E402  (after the thread setting, which the native module reads)
from armada.vector import PickPlaceVectorEnv  # noqa: E402

PURE = {"sim.pick-place.mode": "pure", "sim.pick-place.object_source": "ground-truth"}


def emit(name, value, unit):
    print(json.dumps({"bench": name, "value": round(value, 3), "unit": unit}), flush=True)


def pick_place(steps):
    env = armada.PickPlaceEnv(mode="pure", config=PURE)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps, 7)).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def pick_place_vector(n, steps):
    venv = PickPlaceVectorEnv(n, mode="pure", config=PURE)
    venv.reset(seed=1)
    rng = np.random.default_rng(1)
    rounds = max(1, steps // n)
    actions = rng.uniform(-1, 1, (rounds, n, 7)).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        venv.step(a)
    return rounds * n / (time.perf_counter() - t0)


def panda_pick_and_place(steps):
    try:
        import gymnasium as gym
        import panda_gym  # noqa: F401  (registers the envs)
    except ImportError as e:
        raise SystemExit(f"--panda needs panda-gym (pip install panda-gym): {e}")
    env = gym.make("PandaPickAndPlace-v3")
    env.action_space.seed(1)
    env.reset(seed=1)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def push_grasp(actions):
    env = armada.PushGraspEnv(objects=10)
    obs, _ = env.reset(seed=1)
    t0 = time.perf_counter()
    for i in range(actions):
        r, c = np.unravel_index(np.argmax(obs["depth"]), obs["depth"].shape)
        obs, _, terminated, truncated, _ = env.step((i % 2, i % 16, r, c))
        if terminated or truncated:
            obs, _ = env.reset()
    return actions / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scale", type=float, default=1.0, help="scale the number of steps")
    p.add_argument("--panda", action="store_true",
                   help="also time panda-gym's PandaPickAndPlace-v3 (needs panda-gym)")
    args = p.parse_args()
    n = max(10, round(400 * args.scale))
    ours = pick_place(n)
    emit("py_pp_steps_per_s", ours, "steps/s")
    if args.panda:
        panda = panda_pick_and_place(max(50, round(3000 * args.scale)))
        emit("panda_pp_steps_per_s", panda, "steps/s")
        emit("py_pp_vs_panda_ratio", ours / panda, "x")
    for envs in (2, 4):
        emit(f"py_pp_vector_steps_per_s_{envs}", pick_place_vector(envs, n), "steps/s")
    emit("py_pg_actions_per_s", push_grasp(max(2, round(20 * args.scale))), "actions/s")


if __name__ == "__main__":
    main()
