"""The Gymnasium environments: API conformance, determinism, configuration."""

import os

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import armada


def small_push_grasp(**kw):
    # Three blocks: the same API, a quicker scene than the reference's ten.
    return armada.PushGraspEnv(objects=3, **kw)


def test_pick_place_passes_the_gymnasium_checker():
    env = gymnasium.make("armada/PickPlace-v0", render_mode="rgb_array")
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=1)
    assert obs["image"].shape == (64, 64, 3) and obs["image"].dtype == np.uint8
    assert obs["state"].shape == (26,) and obs["state"].dtype == np.float32
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.max() > 0


def test_push_grasp_passes_the_gymnasium_checker():
    env = small_push_grasp(render_mode="rgb_array")
    check_env(env)
    obs, _ = env.reset(seed=1)
    assert obs["depth"].shape == (224, 224) and obs["depth"].dtype == np.float32
    assert obs["depth"].max() > 0.02, "the blocks are in the heightmap"
    assert env.render().shape == (224, 224, 3)


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            break
    return out


def same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def test_pick_place_same_seed_same_trajectory():
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, 7).astype(np.float32) for _ in range(30)]
    a = rollout(armada.PickPlaceEnv(), 7, actions)
    b = rollout(armada.PickPlaceEnv(), 7, actions)
    c = rollout(armada.PickPlaceEnv(), 8, actions)
    assert same(a, b)
    assert not same(a, c)


def test_push_grasp_same_seed_same_trajectory():
    env = small_push_grasp()
    obs, _ = env.reset(seed=3)
    # Grasp the highest cell: a real action on a block.
    r, c = np.unravel_index(np.argmax(obs["depth"]), obs["depth"].shape)
    actions = [(1, 0, r, c), (0, 4, r, c)]
    a = rollout(small_push_grasp(), 3, actions)
    b = rollout(small_push_grasp(), 3, actions)
    assert same(a, b)


def test_a_hybrid_expert_episode_succeeds():
    env = armada.PickPlaceEnv(mode="hybrid", objects=1)
    env.reset(seed=2)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(env.expert_action())
        if terminated or truncated:
            break
    assert info["is_success"], info


def test_configuration_keys_reach_the_scene():
    env = armada.PushGraspEnv(objects=2, config={"sim.push-grasp.heightmap_resolution": 0.004})
    obs, _ = env.reset(seed=1)
    assert obs["depth"].shape == (112, 112)
    assert "heightmap_resolution" in armada.default_config()


def test_the_learned_detector_is_an_object_source(tmp_path):
    # Weights written by tests/tests/python_package.rs (untrained): both environments
    # load them and run; a file that holds no detector is a clear error.
    detector = lambda weights: {
        "sim.pick-place.object_source": "detector",
        "sim.pick-place.detector_weights": str(weights),
    }
    weights = os.environ["ARMADA_DETECTOR_WEIGHTS"]
    env = armada.PickPlaceEnv(objects=1, config=detector(weights))
    obs, _ = env.reset(seed=3)
    assert obs["state"].shape == (26,)
    for _ in range(3):
        env.step(env.action_space.sample())
    vector = armada.vector.PickPlaceVectorEnv(2, config=detector(weights))
    vector.reset(seed=0)
    vector.step(vector.action_space.sample())
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="junk.safetensors"):
        armada.PickPlaceEnv(config=detector(junk))


def test_bad_configuration_is_a_clear_error():
    with pytest.raises(ValueError, match="no_such_key"):
        armada.PickPlaceEnv(config={"sim.pick-place.no_such_key": 1})
    with pytest.raises(ValueError, match="objects"):
        armada.PushGraspEnv(objects=0)
    with pytest.raises(ValueError, match="armada detector train"):
        armada.PickPlaceEnv(
            config={
                "sim.pick-place.object_source": "detector",
                "sim.pick-place.detector_weights": "no/such/detector.safetensors",
            }
        )
    env = armada.PushGraspEnv(objects=1)
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step((1, 99, 0, 0))
    with pytest.raises(ValueError):
        armada.PickPlaceEnv().step(np.zeros(3, np.float32))


def test_the_vector_env_steps_every_scene_and_resets_ended_ones():
    from armada import _native
    from armada.vector import PickPlaceVectorEnv

    n = 3
    cfg = {"sim.pick-place.hybrid_policy_steps": 5}
    venv = PickPlaceVectorEnv(n, config=cfg)
    obs, _ = venv.reset(seed=[11, 12, 13])
    assert obs["image"].shape == (n, 64, 64, 3) and obs["state"].shape == (n, 26)
    # Scene i starts as a single scene reset with seed i.
    image, state = _native.PickPlaceCore(overrides=["sim.pick-place.hybrid_policy_steps=5"]).reset(12)
    assert np.array_equal(obs["image"][1], image) and np.array_equal(obs["state"][1], state)
    ended = np.zeros(n, bool)
    ends = 0
    for _ in range(14):
        obs, rewards, terminated, truncated, info = venv.step(np.zeros((n, 7), np.float32))
        assert rewards.shape == (n,) and info["is_success"].shape == (n,)
        # The step after an ended episode is its reset: reward 0, not ended.
        assert np.all(rewards[ended] == 0.0) and not np.any((terminated | truncated)[ended])
        ended = terminated | truncated
        ends += int(ended.sum())
    # Standing still, every scene's episode is cut after 5 policy steps, twice in 14.
    assert ends == 2 * n, ends
    assert venv.observation_space.contains(obs)


def test_the_vector_env_steps_each_scene_as_it_would_step_alone():
    from armada import _native
    from armada.vector import PickPlaceVectorEnv

    n, steps = 5, 12
    overrides = ["sim.pick-place.mode=pure", "sim.pick-place.object_source=ground-truth"]
    venv = PickPlaceVectorEnv(
        n, mode="pure", config={"sim.pick-place.object_source": "ground-truth"}
    )
    seeds = [21 + i for i in range(n)]
    obs, _ = venv.reset(seed=seeds)
    actions = np.random.default_rng(3).uniform(-1, 1, (steps, n, 7)).astype(np.float32)
    alone = [_native.PickPlaceCore(overrides=overrides) for _ in range(n)]
    for scene, seed in zip(alone, seeds):
        scene.reset(seed)
    for a in actions:
        obs, rewards, terminated, truncated, infos = venv.step(a)
        for i, scene in enumerate(alone):
            # No episode ends within 12 steps, so no scene resets.
            (image, state), reward, term, trunc, info = scene.step(a[i])
            assert sorted(infos) == sorted(info)
            assert all(infos[k][i] == info[k] for k in info), i
            assert not (term or trunc)
            assert np.array_equal(obs["image"][i], image), i
            assert np.array_equal(obs["state"][i], state), i
            assert rewards[i] == reward and not terminated[i] and not truncated[i]
