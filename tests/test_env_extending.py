"""The simulator's parts are replaced from outside the package: a lidar model by import
path, an episode generator and a reward by object, on both backends."""

import textwrap

import pytest
import torch
from torchrl.envs.utils import step_mdp

from ccrl.env.actions import Action
from ccrl.env.episodes import EpisodeGenerator, EpisodeStart
from ccrl.env.lidar import LidarConfig
from ccrl.env.rewards import Reward
from ccrl.env.simulator import ExplorationEnv

BACKENDS = ["numba", "torch"]

NOISY_LIDAR = '''
import torch

from ccrl.env.lidar import ExactLidar


class NoisyLidar(ExactLidar):
    """The exact lidar with Gaussian noise on every reading, kept in [0, 1]."""

    def observe(self, readings, generator):
        noise = torch.randn(readings.shape, generator=generator, device=readings.device)
        return (readings + 0.05 * noise).clamp(0.0, 1.0)
'''

FIXED_START = '''
import torch

from ccrl.env.episodes import EpisodeGenerator, EpisodeStart


class FixedStart(EpisodeGenerator):
    """No obstacles; every episode starts on the first free cell, facing +row."""

    def draw(self, env, copies, generator):
        count = copies.numel()
        truth = env.base_grid.expand(count, *env.base_grid.shape).clone()
        position = env.free_cells[:1].expand(count, 2).clone()
        orientation = torch.ones(count, dtype=torch.long, device=env.device)
        return EpisodeStart(truth, position, orientation)
'''


def _module(tmp_path, monkeypatch, name, source):
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
    monkeypatch.syspath_prepend(str(tmp_path))


def _readings(env, steps=20):
    td = env.reset()
    readings = [td["lidar"]]
    for step in range(steps):
        td["action"] = torch.full((env.num_envs,), int(Action.TURN_LEFT))
        td = env.step(td)["next"]
        readings.append(td["lidar"])
    return torch.stack(readings)


# -- a lidar model by import path -------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_lidar_model_named_by_import_path_adds_seeded_noise(tmp_path, monkeypatch, backend):
    _module(tmp_path, monkeypatch, "noisy_lidar", NOISY_LIDAR)

    def make(model, seed=0):
        return ExplorationEnv("train/l1_loop", 3, backend=backend, seed=seed,
                              lidar={"model": model})

    exact = _readings(make("exact"))
    noisy = _readings(make("noisy_lidar:NoisyLidar"))
    assert type(make("noisy_lidar.NoisyLidar").lidar).__name__ == "NoisyLidar"
    assert not torch.equal(noisy, exact)
    assert (noisy - exact).abs().max() < 0.5  # noise on the same scans, not other episodes
    assert noisy.min() >= 0.0 and noisy.max() <= 1.0
    assert torch.equal(noisy, _readings(make("noisy_lidar:NoisyLidar")))
    assert not torch.equal(noisy, _readings(make("noisy_lidar:NoisyLidar", seed=1)))


def test_a_noisy_lidar_reads_the_same_on_both_backends(tmp_path, monkeypatch):
    _module(tmp_path, monkeypatch, "noisy_lidar", NOISY_LIDAR)
    runs = [_readings(ExplorationEnv("train/l2_corridor", 2, backend=backend, seed=4,
                                     lidar=LidarConfig(model="noisy_lidar:NoisyLidar")))
            for backend in BACKENDS]
    assert torch.equal(*runs)


def test_a_noisy_lidar_leaves_the_episodes_as_they_were(tmp_path, monkeypatch):
    _module(tmp_path, monkeypatch, "noisy_lidar", NOISY_LIDAR)
    exact = ExplorationEnv("train/l3_rooms", 4, seed=2)
    noisy = ExplorationEnv("train/l3_rooms", 4, seed=2, lidar={"model": "noisy_lidar:NoisyLidar"})
    for env in (exact, noisy):
        _readings(env, 5)
        env.reset()
    assert torch.equal(exact.ground_truth, noisy.ground_truth)
    assert torch.equal(exact.known, noisy.known)


@pytest.mark.parametrize("model, reason", [
    ("no_such_module_xyz:Lidar", "cannot be imported"),
    ("ccrl.env.lidar:NoSuchLidar", "cannot be imported"),
    ("ccrl.env.maps:GridMap", "is not a LidarModel subclass"),
    ("laser", "must be one of"),
])
def test_a_bad_lidar_model_is_a_one_line_error_naming_it(model, reason):
    with pytest.raises(ValueError, match=reason) as error:
        ExplorationEnv("tiny/box", lidar={"model": model})
    message = str(error.value)
    assert repr(model) in message and "\n" not in message


# -- an episode generator ----------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_an_episode_generator_of_ones_own_sets_the_start(tmp_path, monkeypatch, backend):
    _module(tmp_path, monkeypatch, "fixed_start", FIXED_START)
    from fixed_start import FixedStart

    env = ExplorationEnv("train/l1_loop", 3, backend=backend, seed=0, episodes=FixedStart())
    td = env.reset()
    first_free = env.free_cells[0].tolist()
    assert td["position"].tolist() == [first_free] * 3
    assert td["orientation"].tolist() == [1, 1, 1]
    assert torch.equal(env.ground_truth, env.base_grid.expand_as(env.ground_truth))
    assert (td["explore_rate"] > 0).all()  # the first scan ran from the new pose
    td["action"] = torch.full((3,), int(Action.TURN_RIGHT))
    td = step_mdp(env.step(td))
    td["_reset"] = torch.tensor([[False], [True], [False]])
    assert env.reset(td)["orientation"].tolist() == [2, 1, 2]


def test_the_default_episodes_are_random_obstacles_from_num_obstacles():
    env = ExplorationEnv("tiny/box", 2, num_obstacles=0)
    assert type(env.episodes).__name__ == "RandomObstacles"
    assert env.episodes.num_obstacles == 0


def test_a_generator_that_cannot_fit_the_map_says_so_when_the_env_is_built():
    class Refuses(EpisodeGenerator):
        def check(self, grid_map):
            raise ValueError(f"{grid_map.source}: no room")

        def draw(self, env, copies, generator):  # pragma: no cover - never reached
            return EpisodeStart(None, None, None)

    with pytest.raises(ValueError, match="no room"):
        ExplorationEnv("tiny/box", episodes=Refuses())


# -- a reward -----------------------------------------------------------------------------
class StepCost(Reward):
    """-0.1 per step, 5 per collision; success at half the map."""

    def __call__(self, previous_rate, rate, collision, env):
        reward = torch.where(collision, 5.0, -0.1).to(rate.dtype)
        return reward, ~collision & (rate >= 0.5) & (env.step_count > 0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_reward_of_ones_own_sets_reward_and_success(backend):
    env = ExplorationEnv("train/l1_loop", 2, backend=backend, seed=0, reward=StepCost())
    td = env.reset()
    td["action"] = torch.full((2,), int(Action.TURN_LEFT))
    out = env.step(td)["next"]
    assert out["reward"].flatten().tolist() == pytest.approx([-0.1, -0.1])
    assert torch.equal(out["terminated"].flatten(), out["explore_rate"] >= 0.5)


def test_a_plain_function_is_a_reward_too():
    def always_done(previous_rate, rate, collision, env):
        return torch.zeros_like(rate), torch.ones_like(collision)

    env = ExplorationEnv("tiny/box", 2, seed=0, reward=always_done)
    td = env.reset()
    td["action"] = torch.full((2,), int(Action.TURN_LEFT))
    out = env.step(td)["next"]
    assert out["terminated"].all() and (out["reward"] == 0).all()
