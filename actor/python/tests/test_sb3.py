"""stable-baselines3 trains on the pick-place env: a short SAC run on the hybrid task
(SB3's MultiInputPolicy over the image and the state) completes and its policy acts."""

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.env_checker import check_env

import armada


def test_a_short_sb3_sac_run_on_pick_place_hybrid_completes():
    env = armada.PickPlaceEnv(mode="hybrid", objects=1)
    check_env(env, warn=False)
    model = SAC("MultiInputPolicy", env, learning_starts=40, batch_size=16, buffer_size=1_000,
                train_freq=1, gradient_steps=1, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=120)
    assert model.num_timesteps >= 120
    assert model.replay_buffer.size() >= 120 - 1
    obs, _ = env.reset(seed=3)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (7,) and np.all(np.abs(action) <= 1.0)
    obs, reward, terminated, truncated, info = env.step(action)
    assert np.isfinite(reward) and "is_success" in info
