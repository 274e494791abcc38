"""The Gymnasium entry point reuses the simulator and transforms and passes the checker."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ccrl  # noqa: F401  (registers the id)
from ccrl.env.actions import Action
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


def test_reset_without_a_seed_draws_fresh_episodes():
    # Gymnasium's convention: no seed means fresh entropy, so two instances (or two copies
    # of make_vec) do not play the same episodes.
    starts = [gym.make(ENV_ID, map="train/l3_rooms").reset()[0]["map_obs"] for _ in range(4)]
    assert any(not np.array_equal(starts[0], other) for other in starts[1:])
    vec = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="sync", map="train/l3_rooms")
    maps = vec.reset()[0]["map_obs"]
    assert any(not np.array_equal(maps[0], other) for other in maps[1:])


@pytest.mark.parametrize("backend", ["numba", "torch"])
@pytest.mark.parametrize("action", [3, -1, 7, 1.7, "1", True, None, np.array([1])])
def test_an_invalid_action_is_a_one_line_error(backend, action):
    env = gym.make(ENV_ID, map="tiny/box", backend=backend)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in 0\.\.2") as error:
        env.step(action)
    assert "\n" not in str(error.value)


def test_valid_actions_of_any_integer_type_are_taken():
    env = gym.make(ENV_ID, map="tiny/box")
    env.reset(seed=0)
    for action in (0, np.int64(2), np.array(1), Action.FORWARD):
        env.step(action)


def test_no_obstacles_need_no_room_for_them(tmp_path):
    corridor = tmp_path / "corridor.txt"
    corridor.write_text("#######\n#.....#\n#######\n")  # no cell with a free 3x3 neighbourhood
    env = gym.make(ENV_ID, map=str(corridor), num_obstacles=0)
    obs, info = env.reset(seed=0)
    assert 0 < info["explore_rate"] <= 1


def _python(code: str) -> subprocess.CompletedProcess:
    """``code`` as a script of its own (no main guard), in a fresh interpreter."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=600, check=False)


def test_importing_ccrl_leaves_the_multiprocessing_start_method_as_it_was():
    # A fresh interpreter: this one imported torchrl long ago.
    result = _python("""
        import multiprocessing
        multiprocessing.set_start_method("forkserver")
        import ccrl.env.gym, ccrl.training.loop
        print(multiprocessing.get_start_method())
        """)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "forkserver"
    result = _python("""
        import multiprocessing
        import ccrl.env.gym
        print(multiprocessing.get_start_method(allow_none=True))
        """)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "None"  # unset: the platform's default applies


@pytest.mark.slow
def test_an_async_vector_env_runs_in_a_script_without_a_main_guard():
    result = _python(f"""
        import gymnasium as gym
        import ccrl.env.gym
        envs = gym.make_vec("{ENV_ID}", num_envs=2, vectorization_mode="async", map="tiny/box")
        envs.reset(seed=0)
        observations, *_ = envs.step(envs.action_space.sample())
        envs.close()
        print(observations["map_obs"].shape)
        """)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[-1:] == ["(2, 2, 24, 24)"]


def test_a_closed_env_does_not_step():
    env = gym.make(ENV_ID, map="tiny/box")
    env.reset(seed=0)
    env.step(Action.FORWARD)
    env.close()
    with pytest.raises(RuntimeError, match="step\\(\\) after close\\(\\)"):
        env.step(Action.FORWARD)
