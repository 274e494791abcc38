"""The batched exploration simulator: dynamics, reward, episodes, seeding, specs."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp

from ccrl.env.actions import FORWARD, TURN_LEFT, TURN_RIGHT
from ccrl.env.lidar import LidarConfig
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN, load_map, obstacle_candidates
from ccrl.env.rewards import step_reward
from ccrl.env.simulator import ExplorationEnv

BACKENDS = ["numba", "torch"]


def place(env, copy, row, col, orientation):
    """Put the agent of one copy at a pose (and rescan), for hand-made situations."""
    env.position[copy] = torch.tensor([row, col])
    env.orientation[copy] = orientation
    env.dynamics.scan(torch.tensor([copy]))

def free_cell_facing_wall(env):
    grid = env.ground_truth[0].numpy()
    for row, col in np.argwhere(grid == FREE):
        if grid[row, col + 1] == OCCUPIED:
            return int(row), int(col)
    raise AssertionError("no free cell next to a wall")


# -- reward ---------------------------------------------------------------------------
def test_reward_grows_with_the_square_of_the_rate():
    reward, success = step_reward(torch.tensor([0.5]), torch.tensor([0.52]),
                                  torch.tensor([False]), 0.99)
    assert reward.item() == pytest.approx(10 * (0.52**2 - 0.25), rel=1e-5)
    assert not success.item()


def test_reward_is_clipped_to_one():
    reward, _ = step_reward(torch.tensor([0.1]), torch.tensor([0.9]), torch.tensor([False]), 0.99)
    assert reward.item() == pytest.approx(1.0)


def test_no_new_cells_costs_a_small_penalty():
    reward, _ = step_reward(torch.tensor([0.4]), torch.tensor([0.4]), torch.tensor([False]), 0.99)
    assert reward.item() == pytest.approx(-0.005)


def test_collision_costs_one_and_is_never_a_success():
    reward, success = step_reward(torch.tensor([0.98]), torch.tensor([0.995]),
                                  torch.tensor([True]), 0.99)
    assert reward.item() == pytest.approx(-1.0)
    assert not success.item()


def test_success_adds_one():
    reward, success = step_reward(torch.tensor([0.985]), torch.tensor([0.99]),
                                  torch.tensor([False]), 0.99)
    assert success.item()
    assert reward.item() == pytest.approx(10 * (0.99**2 - 0.985**2) + 1.0, rel=1e-5)


# -- actions, termination and truncation ----------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_turns_change_only_the_heading(backend):
    env = ExplorationEnv("train/l1_loop", 1, backend=backend, seed=0)
    td = env.reset()
    start, heading = td["position"].clone(), int(td["orientation"])
    for action, expected in ((TURN_RIGHT, (heading + 1) % 4), (TURN_LEFT, heading)):
        td["action"] = torch.tensor([action])
        td = env.step(td)["next"]
        assert int(td["orientation"]) == expected
        assert torch.equal(td["position"], start)


@pytest.mark.parametrize("backend", BACKENDS)
def test_moving_into_a_wall_terminates_with_minus_one(backend):
    env = ExplorationEnv("train/l1_loop", 1, backend=backend, seed=0, num_obstacles=0)
    td = env.reset()
    row, col = free_cell_facing_wall(env)
    place(env, 0, row, col, 0)  # heading +col, towards the wall
    td["action"] = torch.tensor([FORWARD])
    out = env.step(td)["next"]
    assert out["terminated"].item() and out["done"].item() and not out["truncated"].item()
    assert out["collision"].item()
    assert out["reward"].item() == pytest.approx(-1.0)
    assert out["position"].tolist() == [[row, col]]


@pytest.mark.parametrize("backend", BACKENDS)
def test_step_limit_truncates_without_terminating(backend):
    env = ExplorationEnv("train/l3_rooms", 2, backend=backend, seed=0, max_steps=5)
    td = env.reset()
    for step in range(5):
        td["action"] = torch.full((2,), TURN_LEFT)
        td = env.step(td)
        assert td["next", "truncated"].any().item() == (step == 4)
        td = step_mdp(td)
    assert td["truncated"].all() and td["done"].all() and not td["terminated"].any()


def test_reaching_the_threshold_terminates_with_success():
    env = ExplorationEnv("tiny/box", 1, seed=0, success_threshold=0.05)
    td = env.reset()
    td["action"] = torch.tensor([TURN_LEFT])
    out = env.step(td)["next"]
    assert out["terminated"].item() and not out["collision"].item()
    assert out["reward"].item() > 0.99


# -- episodes -------------------------------------------------------------------------
def test_obstacles_follow_the_placement_rule():
    env = ExplorationEnv("train/l2_corridor", 64, seed=3)
    base = env.grid_map.grid
    candidates = obstacle_candidates(base)
    env.reset()
    for n in range(env.num_envs):
        added = np.argwhere(env.ground_truth[n].numpy() != base)
        assert len(added) == 4
        assert all(candidates[r, c] for r, c in added)
        for i in range(4):
            for j in range(i + 1, 4):
                assert np.abs(added[i] - added[j]).max() >= 2  # each 3x3 stays free
        row, col = env.position[n].tolist()
        assert env.ground_truth[n, row, col] == FREE


def test_start_poses_differ_between_copies():
    env = ExplorationEnv("train/l3_rooms", 16, seed=0)
    td = env.reset()
    assert len({tuple(p) for p in td["position"].tolist()}) > 8
    assert len(set(td["orientation"].tolist())) > 1


def test_the_agent_cell_and_first_scan_are_known_at_reset():
    env = ExplorationEnv("train/l1_loop", 4, seed=0)
    td = env.reset()
    for n in range(4):
        row, col = td["position"][n].tolist()
        assert td["known_map"][n, row, col] == FREE
    known = (td["known_map"] != UNKNOWN).flatten(1).sum(-1)
    assert torch.allclose(td["explore_rate"], known.float() / env.num_cells)
    assert (td["explore_rate"] > 0).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_partial_reset_touches_only_the_masked_copies(backend):
    env = ExplorationEnv("train/l3_rooms", 4, backend=backend, seed=0)
    td = env.reset()
    for _ in range(5):
        td["action"] = torch.full((4,), TURN_RIGHT)
        td = step_mdp(env.step(td))
    before = {k: td[k].clone() for k in ("known_map", "position", "orientation")}
    mask = torch.tensor([[False], [True], [False], [False]])
    td.set("_reset", mask)
    after = env.reset(td)
    for key, old in before.items():
        assert torch.equal(after[key][[0, 2, 3]], old[[0, 2, 3]])
    assert env.step_count.tolist() == [5, 0, 5, 5]
    assert not torch.equal(after["known_map"][1], before["known_map"][1])


def test_auto_resetting_rollout_never_stands_in_an_occupied_cell():
    env = ExplorationEnv("train/l5_combination", 8, seed=1)
    td = env.reset()
    rows = torch.arange(8)
    dones = 0
    for _ in range(1000):
        td["action"] = env.action_spec.rand()
        out, td = env.step_and_maybe_reset(td)
        dones += int(out["next", "done"].sum())
        position = env.position
        assert (env.ground_truth[rows, position[:, 0], position[:, 1]] == FREE).all()
    assert dones > 8  # episodes did end and restart along the way


# -- seeding, backends, specs ---------------------------------------------------------
def _rollout(env, steps=200, seed=0):
    generator = torch.Generator().manual_seed(seed)
    td = env.reset()
    outs = []
    for _ in range(steps):
        td["action"] = torch.randint(0, 3, (env.num_envs,), generator=generator)
        out, td = env.step_and_maybe_reset(td)
        outs.append(out)
    return torch.stack(outs)


def test_same_seed_gives_identical_rollouts_and_other_seeds_differ():
    first = _rollout(ExplorationEnv("train/l4_corner", 4, seed=7))
    again = _rollout(ExplorationEnv("train/l4_corner", 4, seed=7))
    other = _rollout(ExplorationEnv("train/l4_corner", 4, seed=8))
    assert (first == again).all()
    assert not torch.equal(first["next", "known_map"], other["next", "known_map"])


def test_set_seed_restarts_the_episode_stream():
    env = ExplorationEnv("train/l4_corner", 4)
    env.set_seed(5)
    first = _rollout(env, 50)
    env.set_seed(5)
    assert (first == _rollout(env, 50)).all()


@pytest.mark.parametrize("map_name, lidar", [
    ("train/l2_corridor", LidarConfig()),
    ("paper/l5_combination", LidarConfig(model="sampled")),
    ("test/t5_irregular", LidarConfig(model="sampled")),
])
@pytest.mark.slow
def test_numba_and_torch_backends_agree_bit_for_bit(map_name, lidar):
    numba_run = _rollout(ExplorationEnv(map_name, 6, backend="numba", seed=2, lidar=lidar), 300)
    torch_run = _rollout(ExplorationEnv(map_name, 6, backend="torch", seed=2, lidar=lidar), 300)
    assert (numba_run == torch_run).all()
    assert numba_run["next", "done"].any()


@pytest.mark.parametrize("num_envs", [1, 5])
@pytest.mark.parametrize("backend", BACKENDS)
def test_specs_pass_torchrl_checks(num_envs, backend):
    check_env_specs(ExplorationEnv("train/l1_loop", num_envs, backend=backend, seed=0))


def test_bad_arguments_name_the_argument():
    for kwargs, name in (({"num_envs": 0}, "num_envs"), ({"success_threshold": 1.5},
                         "success_threshold"), ({"max_steps": 0}, "max_steps"),
                         ({"backend": "cuda"}, "backend")):
        with pytest.raises(ValueError, match=name):
            ExplorationEnv("tiny/box", **kwargs)


def test_render_shows_the_building_in_rgb():
    env = ExplorationEnv("tiny/box", 1, seed=0)
    env.reset()
    image = env.render(scale=4)
    inner = np.argwhere(load_map("tiny/box").grid != UNKNOWN)
    rows, cols = inner.max(0) - inner.min(0) + 3
    assert image.shape == (rows * 4, cols * 4, 3) and image.dtype == np.uint8
    assert (image == (230, 60, 60)).all(-1).any() or (image == (140, 0, 0)).all(-1).any()


@pytest.mark.parametrize("backend", ["numba", "torch"])
@pytest.mark.parametrize("action", [torch.tensor([3, 1]), torch.tensor([1, -1]),
                                    torch.tensor([7, 7]), torch.tensor([1.0, 1.7]),
                                    torch.tensor([True, False])])
def test_an_invalid_action_is_a_one_line_error_on_both_backends(backend, action):
    env = ExplorationEnv("tiny/box", 2, backend=backend, seed=0)
    td = env.reset()
    before = env.position.clone(), env.orientation.clone()
    with pytest.raises(ValueError, match=r"action must hold integers in 0\.\.2") as error:
        env.step(td.set("action", action))
    assert "\n" not in str(error.value)
    assert torch.equal(env.position, before[0]) and torch.equal(env.orientation, before[1])


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_no_obstacles_need_no_room_for_them(backend, tmp_path):
    # A one-cell corridor has no cell with a free 3x3 neighbourhood: room for 0 obstacles.
    room = tmp_path / "room.txt"
    room.write_text("#######\n#.....#\n#######\n")
    env = ExplorationEnv(str(room), 2, num_obstacles=0, backend=backend, seed=0)
    assert env.rollout(5, break_when_any_done=False)["next", "explore_rate"].shape == (2, 5)
    with pytest.raises(Exception, match="room"):
        ExplorationEnv(str(room), 2, num_obstacles=1, backend=backend)


# -- bad arguments -------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, message", [
    ({"num_envs": 2.5}, "num_envs must be an integer >= 1, got 2.5"),
    ({"num_envs": 0}, "num_envs must be an integer >= 1, got 0"),
    ({"max_steps": 1.5}, "max_steps must be an integer >= 1, got 1.5"),
    ({"device": "banana"}, "device: "),
])
def test_bad_constructor_arguments_are_one_line_errors_naming_them(kwargs, message):
    with pytest.raises(ValueError) as error:
        ExplorationEnv("tiny/box", **kwargs)
    assert str(error.value).startswith(message) and "\n" not in str(error.value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_a_cuda_device_on_a_machine_without_one_is_a_one_line_error():
    with pytest.raises(ValueError, match="^device=cuda: this machine has no cuda$"):
        ExplorationEnv("tiny/box", device="cuda")


def test_a_one_hot_action_is_a_one_line_error_naming_the_shape():
    env = ExplorationEnv("tiny/box", num_envs=2)
    td = env.reset()
    td["action"] = torch.nn.functional.one_hot(torch.tensor([0, 1]), 3)
    with pytest.raises(ValueError, match=r"shape \[2\]\), got shape \[2, 3\] \(one-hot\?"):
        env.step(td)


def test_a_reset_mask_of_the_wrong_shape_is_a_one_line_error():
    env = ExplorationEnv("tiny/box", num_envs=2)
    td = env.reset()
    td["_reset"] = torch.ones(2, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"_reset must hold one flag per env copy .* got "
                                         r"shape \[2, 2\]"):
        env.reset(td)


def test_a_closed_env_neither_steps_nor_resets():
    env = ExplorationEnv("tiny/box", num_envs=2)
    td = env.reset()
    td["action"] = torch.tensor([FORWARD, FORWARD])
    env.step(td)
    env.close()
    with pytest.raises(RuntimeError, match="step\\(\\) on a closed ExplorationEnv"):
        env.step(td)
    with pytest.raises(RuntimeError, match="reset\\(\\) on a closed ExplorationEnv"):
        env.reset()
