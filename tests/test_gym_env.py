"""The Gymnasium entry point reuses the simulator and transforms and passes the checker."""

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import ccrl  # noqa: F401  (registers the id)
from ccrl.env.gym import ENV_ID


def test_env_checker_passes():
    env = gym.make(ENV_ID, map="train/l1_loop", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)


def test_observation_matches_the_torchrl_state():
    env = gym.make(ENV_ID, map="tiny/box")
    obs, info = env.reset(seed=3)
    assert obs["map_obs"].shape == (2, 24, 24) and obs["map_obs"].dtype == np.uint8
    assert obs["aux_obs"].shape == (32,) and obs["aux_obs"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert 0 < info["explore_rate"] <= 1


def test_collision_terminates_and_step_limit_truncates():
    env = gym.make(ENV_ID, map="tiny/box", max_steps=500)
    env.reset(seed=0)
    terminated = truncated = False
    for _ in range(50):  # straight ahead: the wall comes within 8 cells
        _, reward, terminated, truncated, info = env.step(1)
        if terminated:
            break
    assert terminated and not truncated and info["collision"] and reward == -1.0

    env = gym.make(ENV_ID, map="tiny/box", max_steps=3)
    env.reset(seed=0)
    results = [env.step(0) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]
    assert not any(r[2] for r in results)


def test_same_seed_same_episode_and_other_seeds_differ():
    first, second = gym.make(ENV_ID, map="train/l3_rooms"), gym.make(ENV_ID, map="train/l3_rooms")
    second.reset()  # moves its episode stream on: only reset(seed=...) can align the two
    a, _ = first.reset(seed=11)
    b, _ = second.reset(seed=11)
    assert np.array_equal(a["map_obs"], b["map_obs"])
    others = [first.reset(seed=seed)[0]["map_obs"] for seed in (12, 13, 14)]
    assert any(not np.array_equal(a["map_obs"], other) for other in others)


def test_render_returns_an_rgb_array():
    env = gym.make(ENV_ID, map="tiny/box", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
