"""A team of robots per copy (``ExplorationEnv(num_robots=R)``): TorchRL's multi-agent keys,
distinct starts, simultaneous moves and their collisions, one shared known map, the same
rollouts on both backends. One robot per copy is checked against saved rollouts in
``tests/test_saved_rollouts.py``."""

import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from ccrl.env.actions import FORWARD, TURN_LEFT, TURN_RIGHT
from ccrl.env.episodes import EpisodeGenerator, EpisodeStart
from ccrl.env.frontier import FrontierPolicy
from ccrl.env.maps import FREE, UNKNOWN, MapError, explored_box
from ccrl.env.rendering import AGENT_COLOUR
from ccrl.env.rewards import step_reward
from ccrl.env.simulator import ExplorationEnv
from ccrl.env.transforms import SizeAdaptiveState

BACKENDS = ["numba", "torch"]
#: Free cells of tiny/box's 8 x 8 room: rows and columns 13 to 20.
ROOM = range(13, 21)


class FixedStarts(EpisodeGenerator):
    """No obstacles; every episode of every copy starts its robots on ``position`` long
    [2] or [R, 2] with headings ``orientation`` long [] or [R]."""

    def __init__(self, position, orientation):
        self.position, self.orientation = torch.tensor(position), torch.tensor(orientation)

    def check(self, grid_map, num_robots=1):
        pass

    def draw(self, env, copies, generator):
        count = copies.numel()
        truth = env.maps.base_grid[env.map_index[copies]].clone()
        position = self.position.expand(count, *self.position.shape).clone()
        orientation = self.orientation.expand(count, *self.orientation.shape).clone()
        return EpisodeStart(truth, position, orientation)


def team_actions(steps, num_envs, num_robots, seed=0):
    """long [steps, N, R]: forward every other step on average, turns otherwise."""
    generator = torch.Generator().manual_seed(seed)
    turn = torch.randint(0, 2, (steps, num_envs, num_robots), generator=generator) * 2
    forward = torch.rand(steps, num_envs, num_robots, generator=generator) < 0.5
    return torch.where(forward, FORWARD, turn)


def team_rollout(env, actions):
    """The stacked step outputs of ``env`` (auto-resetting) under ``actions`` [T, N, R]."""
    td = env.reset()
    outputs = []
    for action in actions:
        td["agents", "action"] = action
        output, td = env.step_and_maybe_reset(td)
        outputs.append(output)
    return torch.stack(outputs, dim=1)


def assert_identical(first, second):
    keys = set(first.keys(True, True))
    assert keys == set(second.keys(True, True))
    different = sorted(str(key) for key in keys if not torch.equal(first[key], second[key]))
    assert not different, f"entries differ: {different}"


def step_team(env, td, *actions):
    td["agents", "action"] = torch.tensor([actions])
    return env.step(td)["next"]


# -- keys and specs ---------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_team_follows_torchrl_s_multi_agent_keys(backend):
    env = ExplorationEnv("train/l1_loop", 3, num_robots=2, backend=backend, seed=0)
    td = env.reset()
    assert td["agents"].batch_size == (3, 2)
    assert td["agents", "position"].shape == (3, 2, 2)
    assert td["agents", "lidar"].shape == (3, 2, 31)
    assert td["known_map"].shape == (3, *env.maps.shape) and td["done"].shape == (3, 1)
    assert "position" not in td.keys() and "collision" not in td.keys()
    assert env.action_keys == [("agents", "action")] and env.reward_keys == [("agents", "reward")]
    assert env.done_keys == ["done", "terminated", "truncated"]
    check_env_specs(env)


def test_one_robot_keeps_the_keys_and_specs_without_an_agent_group():
    env = ExplorationEnv("tiny/box", 2, seed=0, num_robots=1)
    specs = env.full_observation_spec
    assert "agents" not in specs.keys() and "agents" not in env.reset().keys()
    assert specs["position"].shape == (2, 2) and specs["lidar"].shape == (2, 31)
    assert specs["orientation"].shape == (2,) and specs["collision"].shape == (2, 1)
    assert env.action_keys == ["action"] and env.action_spec.shape == (2,)
    assert env.reward_keys == ["reward"] and env.reward_spec.shape == (2, 1)
    assert env.position.shape == (2, 2) and env.trail.shape == (2, 301, 2)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_team_on_a_pool_of_map_sizes_passes_torchrl_s_checks(backend):
    check_env_specs(ExplorationEnv(["tiny/box", "tiny/corridor"], 4, num_robots=3,
                                   backend=backend, seed=1))


# -- starts ---------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_start_cells_are_distinct_free_cells(backend):
    env = ExplorationEnv("tiny/box", 64, num_robots=4, backend=backend, seed=0)
    rows = torch.arange(64)[:, None]
    for _ in range(3):
        td = env.reset()
        position = td["agents", "position"]
        assert (env.ground_truth[rows, position[..., 0], position[..., 1]] == FREE).all()
        same = (position[:, :, None] == position[:, None]).all(-1)
        assert torch.equal(same, torch.eye(4, dtype=torch.bool).expand(64, 4, 4))


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_team_as_large_as_the_room_fills_every_free_cell(backend, tmp_path):
    room = tmp_path / "room.txt"
    room.write_text("#######\n#.....#\n#######\n")
    env = ExplorationEnv(str(room), 16, num_robots=5, num_obstacles=0, backend=backend, seed=0)
    cells = env.reset()["agents", "position"].tolist()
    free = sorted(map(list, np.argwhere(env.base_grid.numpy() == FREE).tolist()))
    assert all(sorted(robots) == free for robots in cells)


def test_both_backends_start_a_team_on_the_same_cells():
    starts = [ExplorationEnv("train/l3_rooms", 32, num_robots=3, backend=backend,
                             seed=4).reset() for backend in BACKENDS]
    assert_identical(*starts)


# -- moves and collisions ---------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_robot_moving_into_its_teammate_s_cell_collides(backend):
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend, seed=0,
                         episodes=FixedStarts([[15, 15], [15, 16]], [0, 1]))
    out = step_team(env, env.reset(), FORWARD, TURN_LEFT)
    assert out["agents", "collision"].squeeze(-1).tolist() == [[True, False]]
    assert out["terminated"].item() and out["done"].item()
    assert out["agents", "reward"].flatten().tolist() == [-1.0, -1.0]  # the team's, to both
    assert out["agents", "position"].tolist() == [[[15, 15], [15, 16]]]
    assert out["agents", "orientation"].tolist() == [[0, 0]]


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_robots_moving_into_one_cell_both_collide(backend):
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend, seed=0,
                         episodes=FixedStarts([[15, 14], [15, 16]], [0, 2]))
    out = step_team(env, env.reset(), FORWARD, FORWARD)
    assert out["agents", "collision"].all() and out["terminated"].item()
    assert out["agents", "position"].tolist() == [[[15, 14], [15, 16]]]


@pytest.mark.parametrize("backend", BACKENDS)
def test_moves_are_decided_from_the_poses_before_the_step(backend):
    # Robot 0 follows robot 1: robot 1's cell is taken when the moves are decided.
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend, seed=0,
                         episodes=FixedStarts([[15, 14], [15, 15]], [0, 0]))
    out = step_team(env, env.reset(), FORWARD, FORWARD)
    assert out["agents", "collision"].squeeze(-1).tolist() == [[True, False]]
    assert out["agents", "position"].tolist() == [[[15, 14], [15, 16]]]


@pytest.mark.parametrize("backend", BACKENDS)
def test_robots_apart_move_without_colliding(backend):
    env = ExplorationEnv("tiny/box", 1, num_robots=2, backend=backend, seed=0,
                         episodes=FixedStarts([[14, 14], [18, 18]], [0, 2]))
    td = env.reset()
    out = step_team(env, td, FORWARD, FORWARD)
    assert not out["agents", "collision"].any() and not out["done"].any()
    assert out["agents", "position"].tolist() == [[[14, 15], [18, 17]]]
    assert env.trail[0, :, :2].tolist() == [[[14, 14], [14, 15]], [[18, 18], [18, 17]]]


# -- the shared map ------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_the_shared_map_is_the_union_of_the_robots_scans(backend):
    grid = ExplorationEnv("train/l1_loop", 1).base_grid
    free = np.argwhere(grid.numpy() == FREE)
    starts, headings = [free[0].tolist(), free[-1].tolist()], [1, 3]
    team = ExplorationEnv("train/l1_loop", 1, num_robots=2, backend=backend,
                          episodes=FixedStarts(starts, headings))
    alone = [ExplorationEnv("train/l1_loop", 1, backend=backend,
                            episodes=FixedStarts(start, heading))
             for start, heading in zip(starts, headings)]
    td, solo = team.reset(), [env.reset() for env in alone]
    for step in range(5):
        maps = [out["known_map"][0] for out in solo]
        union = torch.where(maps[0] != UNKNOWN, maps[0], maps[1])
        assert torch.equal(td["known_map"][0], union)
        assert td["explore_rate"].item() == pytest.approx(
            (union != UNKNOWN).sum().item() / team.num_cells)
        assert torch.equal(td["explored_box"][0], explored_box(union))
        for robot, out in enumerate(solo):
            assert torch.equal(td["agents", "lidar"][0, robot], out["lidar"][0])
        td = step_team(team, td, TURN_LEFT, TURN_RIGHT)
        solo = [env.step(out.set("action", torch.tensor([action])))["next"]
                for env, out, action in zip(alone, solo, (TURN_LEFT, TURN_RIGHT))]
    known = [(out["known_map"] != UNKNOWN).sum() for out in solo]
    assert (td["known_map"] != UNKNOWN).sum() > max(known)  # each robot added cells


# -- rollouts ------------------------------------------------------------------------------------
@pytest.mark.parametrize("map_spec, lidar, num_robots", [
    ("train/l1_loop", {}, 2),
    (["tiny/box", "tiny/corridor"], {"model": "sampled"}, 3),
])
def test_both_backends_give_identical_team_rollouts(map_spec, lidar, num_robots):
    actions = team_actions(60, 4, num_robots, seed=1)
    numba_run, torch_run = (team_rollout(ExplorationEnv(map_spec, 4, num_robots=num_robots,
                                                        seed=2, backend=backend, lidar=lidar,
                                                        max_steps=20), actions)
                            for backend in BACKENDS)
    assert_identical(numba_run, torch_run)
    done = numba_run["next", "done"]
    assert numba_run["next", "agents", "collision"].any() and done.sum() > done.shape[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_team_s_native_auto_reset_matches_the_masked_reset(backend):
    actions = team_actions(50, 3, 2, seed=3)
    masked, native = (team_rollout(ExplorationEnv("tiny/corridor", 3, num_robots=2, seed=5,
                                                  backend=backend, max_steps=15,
                                                  native_autoreset=flag), actions)
                      for flag in (False, True))
    assert_identical(masked, native)
    assert masked["next", "done"].sum() > 3


def test_every_robot_gets_the_team_s_reward_on_the_shared_rate():
    actions = team_actions(60, 4, 2, seed=6)
    run = team_rollout(ExplorationEnv("train/l2_corridor", 4, num_robots=2, seed=0,
                                      max_steps=20), actions)
    reward = run["next", "agents", "reward"].squeeze(-1)  # [N, T, R]
    assert torch.equal(reward[..., 0], reward[..., 1])
    collision = run["next", "agents", "collision"].squeeze(-1).any(-1)
    expected, success = step_reward(run["explore_rate"].double(),
                                    run["next", "explore_rate"].double(), collision, 0.99)
    assert torch.allclose(reward[..., 0], expected.float(), atol=1e-5)
    assert torch.equal(run["next", "terminated"].squeeze(-1), collision | success)
    assert collision.any()


# -- one robot: the planner and the picture ----------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_the_frontier_planner_explores_a_one_robot_env(backend):
    env = ExplorationEnv("tiny/box", 3, num_robots=1, backend=backend, seed=3,
                         success_threshold=1.0)
    rollout = env.rollout(200, FrontierPolicy(), break_when_any_done=False,
                          break_when_all_done=True)
    assert (rollout["next", "explore_rate"][:, -1] == 1.0).all()
    assert not rollout["next", "collision"].any()


def _agent_pixel(env, row, col, scale):
    """The top-left pixel inside a robot's square on cell (row, col) of ``render(0)``."""
    rows, cols = np.nonzero(env.maps.base_grid[0].numpy() != UNKNOWN)
    top, left = max(rows.min() - 1, 0), max(cols.min() - 1, 0)
    margin = max(scale // 5, 0)
    return (row - top) * scale + margin, (col - left) * scale + margin


@pytest.mark.parametrize("num_robots", [1, 3])
def test_the_picture_shows_every_robot(num_robots):
    env = ExplorationEnv("tiny/box", 1, num_robots=num_robots, seed=0)
    env.reset()
    image = env.render(scale=8)
    for row, col in env.position.reshape(-1, 2).tolist():
        assert tuple(image[_agent_pixel(env, row, col, 8)]) == AGENT_COLOUR
    robot_pixels = (image == AGENT_COLOUR).all(-1).sum()
    assert robot_pixels > (num_robots - 1) * 30  # a square of up to 36 pixels each


# -- bad input -------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, message", [
    ({"num_robots": 0}, "env.num_robots must be an integer >= 1, got 0"),
    ({"num_robots": 1.5}, "env.num_robots must be an integer >= 1, got 1.5"),
    ({"num_robots": 2, "odometry_slip": 0.1}, "odometry_slip=0.1 models one robot's odometry"),
])
def test_bad_team_arguments_are_one_line_errors_naming_them(kwargs, message):
    with pytest.raises(ValueError) as error:
        ExplorationEnv("tiny/box", **kwargs)
    assert str(error.value).startswith(message) and "\n" not in str(error.value)


def test_a_room_too_small_for_the_team_is_a_one_line_map_error(tmp_path):
    room = tmp_path / "room.txt"
    room.write_text("#####\n#...#\n#####\n")
    with pytest.raises(MapError, match=r"room\.txt: too small: 3 free cells .* 4 robots"):
        ExplorationEnv(str(room), num_robots=4, num_obstacles=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_one_robot_episode_generator_on_a_team_is_a_one_line_error(backend):
    env = ExplorationEnv("tiny/box", 2, num_robots=2, backend=backend,
                         episodes=FixedStarts([15, 15], 0))
    with pytest.raises(ValueError, match=r"FixedStarts gave start position of shape \[2, 2\]; "
                                         r"an env of 2 robot\(s\) per copy needs \[2, 2, 2\]"):
        env.reset()


def test_a_team_started_on_one_cell_is_a_one_line_error():
    env = ExplorationEnv("tiny/box", 2, num_robots=2,
                         episodes=FixedStarts([[15, 15], [15, 15]], [0, 1]))
    with pytest.raises(ValueError, match="started two robots of a copy on one cell"):
        env.reset()


def test_a_team_s_action_of_the_wrong_shape_is_a_one_line_error():
    env = ExplorationEnv("tiny/box", 2, num_robots=2)
    td = env.reset()
    td["agents", "action"] = torch.ones(2, 2, 3, dtype=torch.long)
    with pytest.raises(ValueError, match=r"per robot of every env copy \(shape \[2, 2\]\), got "
                                         r"shape \[2, 2, 3\] \(one-hot\?"):
        env.step(td)


def test_the_one_robot_state_refuses_a_team():
    env = TransformedEnv(ExplorationEnv("tiny/box", 2, num_robots=2), SizeAdaptiveState())
    with pytest.raises(ValueError, match="SizeAdaptiveState builds one robot's state"):
        env.reset()
