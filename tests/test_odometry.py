"""Odometry slip: the believed pose drifts by whole cells at the asked rate, the map is
written where the belief puts it, and the truth (rate, reward, collisions) is untouched."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from ccrl.env.actions import FORWARD, HEADINGS
from ccrl.env.builders import make_env
from ccrl.env.maps import UNKNOWN
from ccrl.env.settings import EnvSettings
from ccrl.env.simulator import ExplorationEnv
from ccrl.experiments.evaluation_config import EvalEnvConfig
from ccrl.experiments.subjects import sensor_settings
from ccrl.training.config import ConfigError, load_config


def _actions(num_envs: int, steps: int, seed: int = 0) -> torch.Tensor:
    """Mostly forward moves, some turns: long [steps, num_envs]."""
    generator = torch.Generator().manual_seed(seed)
    return torch.multinomial(torch.tensor([0.15, 0.7, 0.15]), steps * num_envs, replacement=True,
                             generator=generator).reshape(steps, num_envs)


def _action_td(env: ExplorationEnv, action: torch.Tensor) -> TensorDict:
    return TensorDict(action=action, batch_size=env.batch_size)


def test_a_successful_forward_move_slips_at_the_asked_rate_by_one_cell_either_way():
    env = ExplorationEnv("paper/l5_combination", 64, seed=0, odometry_slip=0.2, num_obstacles=0,
                         max_steps=10_000)
    env.reset()
    moved = slipped = 0
    increments = []
    for action in _actions(64, 150):
        before_position, before_offset = env.position.clone(), env.odometry.offset.clone()
        out = env.step(_action_td(env, action))["next"]
        forward = (action == FORWARD) & ~out["collision"].reshape(-1)
        assert torch.equal(forward, (env.position != before_position).any(-1))
        assert not (env.odometry.slipped & ~forward).any()  # only moves slip
        step = env.odometry.offset - before_offset
        heading = torch.tensor(HEADINGS)[env.orientation]
        assert torch.equal(step, heading * (step * heading).sum(-1, keepdim=True))  # along it
        assert ((step * heading).sum(-1).abs() == env.odometry.slipped.long()).all()  # one cell
        moved += int(forward.sum())
        slipped += int(env.odometry.slipped.sum())
        increments += (step * heading).sum(-1)[env.odometry.slipped].tolist()
    rate = slipped / moved
    assert abs(rate - 0.2) < 4 * np.sqrt(0.2 * 0.8 / moved)
    assert abs(np.mean(increments)) < 4 / np.sqrt(len(increments))  # short and long alike


def test_each_revealed_cell_is_written_where_the_believed_pose_puts_it():
    env = ExplorationEnv("paper/t3", 8, seed=1, odometry_slip=0.3, max_steps=10_000)
    env.reset()
    believed = env.known.clone().numpy()  # the first scan: no error yet
    assert np.array_equal(env.odometry.known.numpy(), believed)
    height, width = believed.shape[1:]
    for action in _actions(8, 120, seed=1):
        before = env.known.clone()
        out = env.step(_action_td(env, action))["next"]
        offset = env.odometry.offset.numpy()
        for copy, row, col in np.argwhere((env.known != before).numpy()):
            to_row, to_col = row + offset[copy, 0], col + offset[copy, 1]
            if 0 <= to_row < height and 0 <= to_col < width:
                believed[copy, to_row, to_col] = env.known[copy, row, col]
        assert np.array_equal(env.odometry.known.numpy(), believed)
        assert torch.equal(out["known_map"], env.odometry.known)
        expected = (env.position + env.odometry.offset).clamp(min=0)
        expected[:, 0].clamp_(max=height - 1)
        expected[:, 1].clamp_(max=width - 1)
        assert torch.equal(out["position"], expected)
    assert (env.odometry.slips > 0).any()
    assert not np.array_equal(believed, env.known.numpy())  # the belief went wrong


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_the_truth_is_the_precise_robot_s_and_only_the_observation_drifts(backend):
    precise = ExplorationEnv("paper/t2", 16, seed=4, backend=backend)
    slipping = ExplorationEnv("paper/t2", 16, seed=4, backend=backend, odometry_slip=0.5)
    first = precise.reset(), slipping.reset()
    assert torch.equal(precise.ground_truth, slipping.ground_truth)  # the same episodes
    assert torch.equal(first[0]["known_map"], first[1]["known_map"])
    for action in _actions(16, 60, seed=4):
        a = precise.step(_action_td(precise, action))["next"]
        b = slipping.step(_action_td(slipping, action))["next"]
        for key in ("explore_rate", "reward", "collision", "done", "lidar", "orientation"):
            assert torch.equal(a[key], b[key]), key
        assert torch.equal(precise.position, slipping.position)
    assert not torch.equal(a["known_map"], b["known_map"])


def test_slips_are_seeded_and_both_backends_slip_alike():
    def believed_maps(seed, backend="numba"):
        env = make_env("paper/t4", 8, EnvSettings(odometry_slip=0.25, backend=backend),
                       seed=seed, keep_raw=True).base_env
        env.reset()
        return torch.stack([env.step(_action_td(env, action))["next", "known_map"]
                            for action in _actions(8, 60)])

    first = believed_maps(2)
    assert torch.equal(believed_maps(2), first)
    assert torch.equal(believed_maps(2, "torch"), first)
    assert not torch.equal(believed_maps(3), first)


def test_a_restarted_episode_starts_with_an_exact_pose():
    env = ExplorationEnv("paper/t1", 4, seed=0, odometry_slip=1.0, max_steps=10_000)
    env.reset()
    for action in _actions(4, 40):
        env.step(_action_td(env, action))
    assert (env.odometry.offset != 0).any()
    env.reset()
    assert (env.odometry.offset == 0).all() and (env.odometry.slips == 0).all()
    assert torch.equal(env.odometry.known, env.known)


def test_the_training_key_reaches_the_env_and_bad_values_are_refused():
    config = load_config(["env.odometry_slip=0.1"])
    assert config.env.settings().odometry_slip == 0.1
    with pytest.raises(ConfigError, match="odometry_slip"):
        load_config(["env.odometry_slip=1.5"])
    with pytest.raises(ValueError, match=r"odometry_slip must be in \[0, 1\], got -0.1"):
        ExplorationEnv("tiny/box", 1, odometry_slip=-0.1)
    assert ExplorationEnv("tiny/box", 1).odometry is None  # nothing kept without slip
    assert (ExplorationEnv("tiny/box", 1, odometry_slip=0.5).odometry.known == UNKNOWN).all()


def test_evaluation_keeps_the_checkpoint_s_slip_unless_told_another(caplog):
    trained = {"env": {"lidar": {"model": "sampled"}, "agent_mark": "paper",
                       "odometry_slip": 0.05}}
    assert sensor_settings(trained, EvalEnvConfig(), "run").odometry_slip == 0.05
    assert sensor_settings({"env": {"agent_mark": "paper"}}, EvalEnvConfig(),
                           "old run").odometry_slip == 0.0  # trained before the key existed
    told = sensor_settings(trained, EvalEnvConfig(odometry_slip=0.2), "run")
    assert told.odometry_slip == 0.2 and told.agent_mark == "paper"
    assert "env.odometry_slip=0.2" in caplog.text and "trained with 0.05" in caplog.text
    with pytest.raises(ConfigError, match=r"^env.odometry_slip must be in \[0, 1\], got 3"):
        sensor_settings(trained, EvalEnvConfig(odometry_slip=3.0), "run")
