"""The greedy team frontier planner: claims, teammates as obstacles, whole team episodes."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from test_frontier import grid

from ccrl.env.actions import FORWARD, TURN_LEFT, TURN_RIGHT
from ccrl.env.frontier import FrontierPolicy, frontier_actions, frontier_cells
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN
from ccrl.env.simulator import ExplorationEnv
from ccrl.env.team_frontier import TeamFrontierPolicy, team_frontier_plan
from ccrl.experiments.metrics import episode_lengths, steps_to_reach


def plan(known, positions, orientations):
    actions, targets = team_frontier_plan(known[None], np.array([positions]),
                                          np.array([orientations]))
    return actions[0].tolist(), [tuple(cell) for cell in targets[0].tolist()]


# -- claims ------------------------------------------------------------------------------
# Two openings to the unknown: the left one (column 0) is nearer to both robots.
TWO_OPENINGS = """
    #########
    ?.......?
    #.......#
    #########
"""


def test_a_robot_takes_the_nearest_frontier_its_lower_index_teammates_left_unclaimed():
    known = grid(TWO_OPENINGS)
    actions, targets = plan(known, [[1, 2], [2, 3]], [2, 2])
    assert targets == [(1, 1), (1, 7)]  # robot 1's nearest, (1, 1), is robot 0's claim
    assert actions == [FORWARD, TURN_RIGHT]  # robot 1 turns away towards the far opening


def test_claims_are_distinct_whenever_there_are_as_many_frontiers_as_robots():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(300):
        known = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], dtype=np.uint8), size=(14, 14),
                           p=[0.7, 0.15, 0.15])
        free = np.argwhere(known == FREE)
        robots = free[rng.choice(len(free), size=3, replace=False)]
        _, targets = team_frontier_plan(known[None], robots[None], rng.integers(4, size=(1, 3)))
        reached = [tuple(cell) for cell in targets[0] if cell[0] >= 0]
        frontier = frontier_cells(known)
        # Only when every robot reached an ordinary frontier of its own region: then no
        # robot was left with claimed ones only.
        if len(reached) == 3 and all(frontier[cell] for cell in reached):
            checked += 1
            assert len(set(reached)) == 3
    assert checked > 50


def test_with_one_frontier_every_robot_heads_for_it():
    known = grid("""
        #######
        #.....#
        #.....#
        ###.###
        ###?###
    """)
    _, targets = plan(known, [[1, 1], [2, 1]], [0, 0])
    assert targets == [(3, 3), (3, 3)]


def test_one_robot_acts_as_the_one_robot_planner():
    rng = np.random.default_rng(1)
    known = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], dtype=np.uint8), size=(50, 12, 12),
                       p=[0.6, 0.2, 0.2])
    position = np.stack([np.argwhere(k == FREE)[0] for k in known])
    orientation = rng.integers(4, size=50)
    actions, _ = team_frontier_plan(known, position[:, None], orientation[:, None])
    assert actions[:, 0].tolist() == frontier_actions(known, position, orientation).tolist()


# -- teammates ---------------------------------------------------------------------------
# One frontier cell, (2, 2), below the unknown (1, 2); both robots are next to it.
ONE_CELL = """
    #####
    ##?##
    #...#
    ##.##
    #####
"""


def test_a_robot_turns_instead_of_moving_where_a_lower_index_teammate_moves():
    # Robot 1's way to its target, the corner frontier (2, 3), leads through (2, 2) too.
    actions, targets = plan(grid(ONE_CELL), [[2, 1], [3, 2]], [0, 3])
    assert targets == [(2, 2), (2, 3)]
    assert actions == [FORWARD, TURN_RIGHT]


def test_a_robot_never_plans_through_a_teammate_s_cell():
    # Robot 1 stands on the frontier; robot 0's only way there is through it.
    actions, targets = plan(grid(ONE_CELL), [[2, 1], [2, 2]], [0, 0])
    assert actions[0] != FORWARD and targets[0] == (-1, -1)
    assert actions[1] == TURN_LEFT  # facing +col, the unknown cell is to its left


def test_the_policy_writes_one_action_per_robot_for_any_batch_shape():
    known = torch.from_numpy(np.stack([grid(TWO_OPENINGS)] * 6).reshape(2, 3, 4, 9))
    td = TensorDict({"known_map": known,
                     "agents": TensorDict({"position": torch.tensor([[1, 2], [2, 3]]).expand(2, 3, 2, 2),
                                           "orientation": torch.tensor([2, 2]).expand(2, 3, 2)},
                                          batch_size=[2, 3, 2])}, batch_size=[2, 3])
    actions = TeamFrontierPolicy()(td)["agents", "action"]
    assert actions.shape == (2, 3, 2)
    assert (actions == torch.tensor([FORWARD, TURN_RIGHT])).all()


# -- whole episodes ----------------------------------------------------------------------
@pytest.mark.parametrize("map_name, robots", [("tiny/box", 2), ("tiny/corridor", 3),
                                              ("train/l2_corridor", 2), ("train/l3_rooms", 3)])
@pytest.mark.parametrize("seed", range(3))
def test_a_team_explores_a_map_completely_without_any_collision(map_name, robots, seed):
    env = ExplorationEnv(map_name, 12, num_robots=robots, seed=seed, success_threshold=1.0,
                         max_steps=400)
    rollout = env.rollout(400, TeamFrontierPolicy(), break_when_any_done=False,
                          break_when_all_done=True)
    lengths = episode_lengths(rollout["next", "done"].squeeze(-1).numpy())
    final = rollout["next", "explore_rate"].numpy()[np.arange(12), lengths - 1]
    assert (final == 1.0).all()
    assert not rollout["next", "agents", "collision"].any()


def _steps_to_95(robots: int, seed: int) -> float:
    env = ExplorationEnv("test/t2_warehouse", 6, num_robots=robots, seed=seed,
                         success_threshold=1.0)
    policy = TeamFrontierPolicy() if robots > 1 else FrontierPolicy()
    rollout = env.rollout(300, policy, break_when_any_done=False, break_when_all_done=True)
    rates = rollout["next", "explore_rate"].numpy()
    lengths = episode_lengths(rollout["next", "done"].squeeze(-1).numpy())
    steps = steps_to_reach(rollout["explore_rate"][:, 0].numpy(), rates, lengths, 0.95)
    assert not np.isnan(steps).any()
    return float(steps.mean())


@pytest.mark.parametrize("seed", range(3))
def test_two_robots_reach_095_in_fewer_steps_than_one(seed):
    assert _steps_to_95(2, seed) < _steps_to_95(1, seed)
