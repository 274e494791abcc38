"""A team's own outputs (``ExplorationEnv(num_robots=R > 1)``): each robot's new cells and
teammate collisions, the episode's overlap and marks, the per-robot reward, on both backends
and both reset routes; and the settings ``env.num_robots`` / ``env.robot_reward``. The
rules of moves, starts and the shared map are in ``tests/test_robots.py``."""

import numpy as np
import pytest
import torch
from test_robots import FixedStarts, assert_identical, step_team, team_actions, team_rollout
from torchrl.envs.utils import check_env_specs

from ccrl.env.actions import FORWARD, TURN_LEFT, TURN_RIGHT
from ccrl.env.maps import FREE, UNKNOWN
from ccrl.env.rewards import Reward, step_reward
from ccrl.env.settings import EnvKeys, EnvSettings, Evaluation, RobotReward
from ccrl.env.simulator import ExplorationEnv
from ccrl.experiments.evaluation_config import POLICY_OWN, EpisodesConfig, EvalEnvConfig
from ccrl.settings import config_key, settings_fields
from ccrl.training.resume import RESUME_KEYS

BACKENDS = ["numba", "torch"]


def check_marks(env):
    """The invariants of a team's marks: every known cell was marked by some robot, no
    robot marked an unknown one, and the overlap counts the cells of two or more."""
    marked = env.seen_by.any(1)
    assert torch.equal(marked, env.known != UNKNOWN)
    assert torch.equal(env.overlap_cells, (env.seen_by.sum(1) >= 2).flatten(1).sum(-1))


# -- keys and specs ---------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("num_robots", [2, 3])
def test_a_team_s_outputs_pass_torchrl_s_checks(backend, num_robots):
    env = ExplorationEnv(["tiny/box", "train/l1_loop"], 3, num_robots=num_robots,
                         backend=backend, seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td["agents", "new_cells"].shape == (3, num_robots, 1)
    assert td["agents", "new_cells"].dtype == torch.long
    assert td["agents", "teammate_collision"].shape == (3, num_robots, 1)
    assert td["overlap_cells"].shape == (3,) and env.seen_by.shape == (3, num_robots,
                                                                       *env.maps.shape)


def test_one_robot_has_none_of_a_team_s_outputs():
    env = ExplorationEnv("tiny/box", 2, seed=0)
    keys = set(env.full_observation_spec.keys(True, True))
    assert {"new_cells", "teammate_collision", "overlap_cells"}.isdisjoint(keys)
    assert not hasattr(env, "seen_by")


# -- new cells, marks and overlap against each robot alone ----------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_new_cells_marks_and_overlap_are_those_of_each_robot_alone(backend):
    # Robots that only turn see what each would see alone, so each robot's marks are its
    # own known map alone, and its new cells those of them the team did not know before.
    grid = ExplorationEnv("train/l3_rooms", 1).base_grid.numpy()
    row, col = np.argwhere(grid == FREE)[len(np.argwhere(grid == FREE)) // 3]
    assert (grid[row, col:col + 6] == FREE).all()  # the second robot 5 cells to the right
    starts, headings = [[row, col], [row, col + 5]], [2, 0]  # back to back
    team = ExplorationEnv("train/l3_rooms", 1, num_robots=2, backend=backend,
                          episodes=FixedStarts(starts, headings))
    alone = [ExplorationEnv("train/l3_rooms", 1, backend=backend,
                            episodes=FixedStarts(start, heading))
             for start, heading in zip(starts, headings)]
    td, solo = team.reset(), [env.reset() for env in alone]
    before = torch.full_like(td["known_map"], UNKNOWN)
    for step in range(6):
        maps = [out["known_map"] != UNKNOWN for out in solo]
        assert torch.equal(team.seen_by[:, 0], maps[0]) and torch.equal(team.seen_by[:, 1],
                                                                        maps[1])
        new = [((before == UNKNOWN) & known).sum().item() for known in maps]
        assert td["agents", "new_cells"].flatten().tolist() == new
        assert td["overlap_cells"].item() == (maps[0] & maps[1]).sum().item()
        before = td["known_map"]
        td = step_team(team, td, TURN_LEFT, TURN_RIGHT)
        solo = [env.step(out.set("action", torch.tensor([action])))["next"]
                for env, out, action in zip(alone, solo, (TURN_LEFT, TURN_RIGHT))]
    assert td["overlap_cells"].item() > 0  # the two robots saw common cells
    assert td["agents", "new_cells"].sum() == 0  # everything in reach already known


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_cell_two_robots_reveal_at_once_is_new_to_both(backend):
    # The first scans of an episode are one step's: the room they both see counts twice.
    starts, headings = [[16, 14], [16, 19]], [0, 2]
    team = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend,
                          episodes=FixedStarts(starts, headings))
    td = team.reset()
    alone = [(ExplorationEnv("tiny/box", 1, backend=backend, episodes=FixedStarts(
        start, heading)).reset()["known_map"] != UNKNOWN).sum().item()
        for start, heading in zip(starts, headings)]
    assert td["agents", "new_cells"].flatten().tolist() == alone
    assert sum(alone) > (td["known_map"] != UNKNOWN).sum().item()


@pytest.mark.parametrize("route", ["masked", "native"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_marks_and_overlap_restart_with_each_episode(backend, route):
    env = ExplorationEnv("tiny/corridor", 4, num_robots=2, seed=5, backend=backend,
                         max_steps=12, native_autoreset=route == "native")
    td = env.reset()
    check_marks(env)
    ends = 0
    for action in team_actions(60, 4, 2, seed=3):
        td["agents", "action"] = action
        out, td = env.step_and_maybe_reset(td)
        ends += out["next", "done"].sum().item()
        check_marks(env)  # after the restarts too: no marks of an earlier episode survive
        assert torch.equal(td["overlap_cells"], env.overlap_cells)
    assert ends > 4


@pytest.mark.parametrize("map_spec, lidar, num_robots", [
    ("train/l1_loop", {}, 2),
    (["tiny/box", "tiny/corridor"], {"model": "sampled"}, 3),
])
def test_both_backends_give_identical_marks(map_spec, lidar, num_robots):
    actions = team_actions(60, 4, num_robots, seed=1)
    envs = [ExplorationEnv(map_spec, 4, num_robots=num_robots, seed=2, backend=backend,
                           lidar=lidar, max_steps=20) for backend in BACKENDS]
    runs = [team_rollout(env, actions) for env in envs]
    assert_identical(*runs)  # new_cells, teammate_collision and overlap_cells among them
    assert torch.equal(envs[0].seen_by, envs[1].seen_by)
    assert runs[0]["next", "overlap_cells"].any() and runs[0]["next", "agents",
                                                               "new_cells"].any()


# -- teammate collisions --------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_move_into_a_teammate_s_cell_is_a_teammate_collision(backend):
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend,
                         episodes=FixedStarts([[15, 15], [15, 16]], [0, 1]))
    out = step_team(env, env.reset(), FORWARD, TURN_LEFT)
    assert out["agents", "teammate_collision"].flatten().tolist() == [True, False]


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_moves_into_one_cell_are_both_teammate_collisions(backend):
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend,
                         episodes=FixedStarts([[15, 14], [15, 16]], [0, 2]))
    out = step_team(env, env.reset(), FORWARD, FORWARD)
    assert out["agents", "teammate_collision"].flatten().tolist() == [True, True]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_move_into_a_wall_is_no_teammate_collision(backend):
    # Both face the wall at column 21 (free cells 13..20), one of them a cell away.
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend,
                         episodes=FixedStarts([[14, 20], [18, 19]], [0, 0]))
    out = step_team(env, env.reset(), FORWARD, FORWARD)
    assert out["agents", "collision"].flatten().tolist() == [True, False]
    assert not out["agents", "teammate_collision"].any()
    assert not env.reset()["agents", "teammate_collision"].any()


# -- the reward of each robot ---------------------------------------------------------------
def test_own_rewards_for_one_robot_are_the_team_s():
    runs = []
    for reward in ("team", "own"):
        torch.manual_seed(0)  # the rollout's random actions
        runs.append(ExplorationEnv("train/l2_corridor", 4, seed=0, max_steps=20,
                                   robot_reward=reward).rollout(80, break_when_any_done=False))
    assert_identical(*runs)
    assert (runs[0]["next", "reward"] == -1).any() and (runs[0]["next", "reward"] > 0).any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_own_rewards_shape_each_robot_s_new_cells(backend):
    env = ExplorationEnv("train/l2_corridor", 4, num_robots=2, seed=0, max_steps=20,
                         robot_reward="own", backend=backend)
    run = team_rollout(env, team_actions(60, 4, 2, seed=6))
    reward = run["next", "agents", "reward"].squeeze(-1).double()  # [N, T, R]
    previous = run["explore_rate"].double()[..., None]
    cells = env.maps.num_cells[run["map_index"]].double()[..., None]
    own = previous + run["next", "agents", "new_cells"].squeeze(-1) / cells
    shaping = torch.where(own > previous, (10 * (own ** 2 - previous ** 2)).clamp(0, 1),
                          torch.full_like(own, -0.005))
    collided = run["next", "agents", "collision"].squeeze(-1)
    _, success = step_reward(run["explore_rate"].double(), run["next", "explore_rate"].double(),
                             collided.any(-1), 0.99)
    expected = torch.where(collided, -1.0, shaping) + success[..., None]
    assert torch.allclose(reward, expected, atol=1e-5)
    assert collided.any() and (collided[..., 0] != collided[..., 1]).any()
    assert (reward[..., 0] != reward[..., 1]).any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_own_rewards_penalise_the_robot_that_collided_only(backend):
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend, robot_reward="own",
                         episodes=FixedStarts([[15, 15], [15, 16]], [0, 1]))
    out = step_team(env, env.reset(), FORWARD, TURN_LEFT)
    reward = out["agents", "reward"].flatten().tolist()
    assert reward[0] == -1.0 and reward[1] != -1.0 and out["terminated"].item()


class TeamBonus(Reward):
    """A team's reward of its own: 0.5 for every step."""

    def __call__(self, previous_rate, rate, collision, env):
        return torch.full_like(rate, 0.5), torch.zeros_like(collision)


class WrongShape(Reward):
    def __call__(self, previous_rate, rate, collision, env):
        return torch.zeros(3), torch.zeros_like(collision)


def test_a_custom_team_reward_goes_to_every_robot_whatever_robot_reward_says():
    env = ExplorationEnv("tiny/box", 2, num_robots=3, robot_reward="own", reward=TeamBonus())
    td = env.reset()
    td["agents", "action"] = torch.zeros(2, 3, dtype=torch.long)
    assert (env.step(td)["next", "agents", "reward"] == 0.5).all()


def test_a_reward_of_neither_shape_is_a_one_line_error():
    env = ExplorationEnv("tiny/box", 2, num_robots=2, reward=WrongShape())
    td = env.reset()
    td["agents", "action"] = torch.zeros(2, 2, dtype=torch.long)
    with pytest.raises(ValueError, match=r"^WrongShape gave a reward of shape \[3\]; a team's "
                                         r"is the team's \[2\] or each robot's \[2, 2\]$"):
        env.step(td)


# -- the settings ---------------------------------------------------------------------------
def test_the_team_settings_are_episode_keys_of_every_command():
    fields = {spec.name: spec for spec in settings_fields(EnvSettings)}
    for name in ("num_robots", "robot_reward"):
        assert fields[name].metadata["evaluation"] is Evaluation.EPISODE
        assert f"env.{config_key(fields[name])}" in RESUME_KEYS
        # ccrl-evaluate takes the team size as the policy's own: an optional env.* key.
        evaluation_keys = EvalEnvConfig() if name in POLICY_OWN else EpisodesConfig()
        assert hasattr(EnvKeys(), name) and hasattr(evaluation_keys, name)
    assert (EnvKeys().num_robots, EnvKeys().robot_reward) == (1, RobotReward.team)


def test_num_robots_as_an_argument_is_the_setting():
    env = ExplorationEnv("tiny/box", 2, num_robots=2)
    assert env.settings.num_robots == 2 == env.num_robots
    assert ExplorationEnv("tiny/box", 2, EnvSettings(num_robots=3)).num_robots == 3


@pytest.mark.parametrize("changes, message", [
    ({"num_robots": 0}, "env.num_robots must be an integer >= 1, got 0"),
    ({"num_robots": "2"}, "env.num_robots must be an integer >= 1, got '2'"),
    ({"robot_reward": "mine"}, "env.robot_reward must be one of ['team', 'own'], got 'mine'"),
    ({"num_robots": 2, "odometry_slip": 0.1},
     "odometry_slip=0.1 models one robot's odometry; it needs env.num_robots=1, "
     "got env.num_robots=2"),
])
def test_bad_team_settings_are_one_line_errors_naming_the_key(changes, message):
    with pytest.raises(ValueError) as error:
        EnvSettings(**changes)
    assert str(error.value) == message
