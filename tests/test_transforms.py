"""The size-adaptive state: LEM, GEM, auxiliary vector and the rotation augmentation."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from ccrl.env.builders import make_env, make_parallel_env
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN
from ccrl.env.simulator import ExplorationEnv
from ccrl.env.transforms import (
    RandomRotation,
    SizeAdaptiveState,
    _size_adaptive_state_numba,
    auxiliary_vector,
    explored_box,
    global_exploration_map,
    local_egocentric_map,
    rotate_state,
)

U, F, O = UNKNOWN, FREE, OCCUPIED


def test_lem_is_the_crop_around_the_agent_with_unknown_outside():
    known = torch.tensor([[[O, O, O], [O, F, F], [O, F, U]]], dtype=torch.uint8)
    lem = local_egocentric_map(known, torch.tensor([[1, 1]]), size=(4, 4))
    expected = [[U, U, U, U], [U, O, O, O], [U, O, F, F], [U, O, F, U]]
    assert lem.tolist() == [expected]


def test_gem_resizes_the_explored_box_and_marks_the_agent():
    known = torch.full((1, 5, 6), U, dtype=torch.uint8)
    known[0, 1:4, 2:4] = torch.tensor([[O, O], [F, U], [F, F]])  # box rows 1-3, cols 2-3
    gem = global_exploration_map(known, torch.tensor([[2, 2]]), size=(6, 4), mark=1)
    # Source rows floor(i*3/6) = 0,0,1,1,2,2 and columns floor(j*2/4) = 0,0,1,1. The agent,
    # cell (1, 0) of the box, is marked at the output cell under its centre: row 2 (the
    # middle of three source rows falls on the boundary of output rows 2 and 3; the
    # mirror-symmetric rule takes 6 - 1 - 3 = 2) and column (2*0 + 1) * 4 // 4 = 1.
    X, Z, A = 255, 0, 128
    expected = [[X, X, X, X], [X, X, X, X], [X, A, Z, Z], [X, X, Z, Z], [X, X, X, X],
                [X, X, X, X]]
    assert gem.tolist() == [expected]


def test_gem_mark_is_cut_at_the_edges():
    known = torch.full((1, 5, 5), U, dtype=torch.uint8)
    known[0, 1:4, 1:4] = F  # a 3x3 box; the agent in its top-left cell maps to (0, 0)
    gem = global_exploration_map(known, torch.tensor([[1, 1]]), size=(4, 4), mark=3)
    marked = (gem[0] == 128).nonzero().tolist()
    assert marked == [[0, 0], [0, 1], [1, 0], [1, 1]]  # 2x2 of the 3x3 block remains


def test_gem_of_a_one_cell_wide_box_is_well_defined():
    known = torch.full((1, 6, 5), U, dtype=torch.uint8)
    known[0, 1:5, 2] = F  # explored box 4 tall, 1 wide
    gem = global_exploration_map(known, torch.tensor([[1, 2]]), size=(4, 4), mark=1)
    # Every column reads the single source column; the agent (row 0 of 4, the only
    # column) maps to output row 0 and the column under the box centre, 4 - 1 - 2 = 1.
    expected = [[255, 128, 255, 255]] + [[255] * 4] * 3
    assert gem.tolist() == [expected]
    one_cell = torch.full((1, 3, 3), U, dtype=torch.uint8)
    one_cell[0, 1, 1] = F
    gem = global_exploration_map(one_cell, torch.tensor([[1, 1]]), size=(24, 24))
    assert (gem != 0).all() and (gem == 128).sum() == 9


def test_aux_vector_is_lidar_then_quarter_orientation():
    aux = auxiliary_vector(torch.full((2, 31), 0.5), torch.tensor([0, 3]))
    assert aux.shape == (2, 32) and aux.dtype == torch.float32
    assert aux[:, :31].eq(0.5).all() and aux[:, 31].tolist() == [0.0, 0.75]


def test_explored_box_matches_the_known_cells():
    known = torch.full((2, 5, 5), U, dtype=torch.uint8)
    known[0, 1, 3] = known[0, 3, 1] = F
    known[1, 2, 2] = O
    assert explored_box(known).tolist() == [[1, 1, 3, 3], [2, 2, 2, 2]]


def test_numba_and_torch_state_agree_on_a_rollout():
    env = ExplorationEnv("train/l5_combination", 6, seed=0)
    td = env.reset()
    for _ in range(40):
        td["action"] = env.action_spec.rand()
        _, td = env.step_and_maybe_reset(td)
        known, pos, box = td["known_map"], td["position"], td["explored_box"]
        for resize in ("floor", "centred"):
            for agent_mark in ("centre", "paper"):
                fast = _size_adaptive_state_numba(known, pos, box, (24, 24), 3, resize,
                                                  agent_mark)
                slow = torch.stack([global_exploration_map(known, pos, resize=resize,
                                                           agent_mark=agent_mark),
                                    local_egocentric_map(known, pos)], dim=-3)
                assert torch.equal(fast, slow)


def test_paper_agent_mark_follows_the_authors_formula():
    # Box rows 2..11 (bottom - top = 9) and columns 3..7 (right - left = 4).
    known = torch.full((1, 14, 10), U, dtype=torch.uint8)
    known[0, 2:12, 3:8] = F
    for row, col in ((2, 3), (6, 5), (11, 7), (9, 4)):
        gem = global_exploration_map(known, torch.tensor([[row, col]]), agent_mark="paper")
        p0, p1 = int((row - 2) * 24 / 9), int((col - 3) * 24 / 4)
        expected = torch.zeros(24, 24, dtype=torch.bool)
        expected[max(p0 - 1, 0):p0 + 2, max(p1 - 1, 0):p1 + 2] = True
        assert torch.equal(gem[0] == 128, expected), (row, col)
    # At the bottom-right corner the authors' cell is (24, 24): one mark cell remains.
    gem = global_exploration_map(known, torch.tensor([[11, 7]]), agent_mark="paper")
    assert (gem[0] == 128).nonzero().tolist() == [[23, 23]]


def test_paper_agent_mark_falls_back_to_the_centre_rule_on_a_one_cell_box():
    known = torch.full((1, 6, 5), U, dtype=torch.uint8)
    known[0, 1:5, 2] = F  # 4 tall, 1 wide: the authors would divide by zero for columns
    paper = global_exploration_map(known, torch.tensor([[3, 2]]), agent_mark="paper")
    centre = global_exploration_map(known, torch.tensor([[3, 2]]))
    rows_paper = (paper[0] == 128).any(-1).nonzero().flatten().tolist()
    assert rows_paper == [15, 16, 17]  # int(2 * 24 / 3) = 16, the authors' row
    assert torch.equal((paper[0] == 128).any(-2), (centre[0] == 128).any(-2))


# -- rotation -------------------------------------------------------------------------
def _state_of(known, position, orientation, lidar, size=(25, 25)):
    td = TensorDict({"known_map": known, "position": position, "orientation": orientation,
                     "lidar": lidar}, batch_size=[len(known)])
    return SizeAdaptiveState(size, 3, "centred")(td)


@pytest.mark.parametrize("seed", range(4))
def test_rotating_the_world_equals_rotating_the_state(seed):
    rng = np.random.default_rng(seed)
    # A building with odd side lengths, so a centre cell exists and nearest-neighbour
    # sampling has no ties: the setting in which the state commutes exactly with rotation.
    height, width = 2 * rng.integers(4, 9) + 1, 2 * rng.integers(4, 9) + 1
    truth = np.full((height + 24, width + 24), U, dtype=np.uint8)
    building = np.where(rng.random((height, width)) < 0.2, O, F)
    building[[0, -1], :] = building[:, [0, -1]] = O
    truth[12 : 12 + height, 12 : 12 + width] = building
    known = truth.copy()
    inner = np.argwhere(building[1:-1, 1:-1] == F) + 13
    hidden = inner[rng.random(len(inner)) < 0.4]
    known[hidden[:, 0], hidden[:, 1]] = U  # partly explored, border known
    row, col = inner[rng.integers(len(inner))]
    heading = int(rng.integers(4))
    lidar = torch.rand(1, 31)

    state = _state_of(torch.tensor(known)[None], torch.tensor([[row, col]]),
                      torch.tensor([heading]), lidar)
    turned_known = np.rot90(known, k=-1).copy()  # clockwise on screen
    turned_pos = [col, known.shape[0] - 1 - row]
    turned = _state_of(torch.tensor(turned_known)[None], torch.tensor([turned_pos]),
                       torch.tensor([(heading + 1) % 4]), lidar)

    maps, aux = rotate_state(state["map_obs"], state["aux_obs"], 1)
    assert torch.equal(maps, turned["map_obs"])
    assert torch.allclose(aux, turned["aux_obs"])


def test_four_quarter_turns_are_the_identity():
    maps = torch.randint(0, 256, (5, 2, 24, 24), dtype=torch.uint8)
    aux = torch.rand(5, 32)
    turned_maps, turned_aux = maps, aux
    for _ in range(4):
        turned_maps, turned_aux = rotate_state(turned_maps, turned_aux, 1)
    assert torch.equal(turned_maps, maps)
    assert torch.allclose(turned_aux, aux, atol=1e-6)


def test_per_sample_k_rotates_each_sample_by_its_own_k():
    maps = torch.randint(0, 256, (4, 3, 2, 6, 6), dtype=torch.uint8)  # any batch shape
    aux = torch.zeros(4, 3, 32)
    k = torch.arange(12).reshape(4, 3) % 4
    rotated, rotated_aux = rotate_state(maps, aux, k)
    for i in range(4):
        for j in range(3):
            expected, _ = rotate_state(maps[i, j], aux[i, j], int(k[i, j]))
            assert torch.equal(rotated[i, j], expected)
            assert rotated_aux[i, j, -1].item() == pytest.approx(int(k[i, j]) / 4)


def test_random_rotation_draws_per_sample_or_per_batch():
    td = TensorDict({"map_obs": torch.zeros(64, 2, 4, 4, dtype=torch.uint8),
                     "aux_obs": torch.zeros(64, 32)}, batch_size=[64])
    per_sample = RandomRotation(per="sample", seed=0)(td.clone())["aux_obs"][:, -1]
    per_batch = RandomRotation(per="batch", seed=0)(td.clone())["aux_obs"][:, -1]
    assert per_sample.unique().numel() > 1
    assert per_batch.unique().numel() == 1


def test_random_rotation_works_on_replay_buffer_samples():
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    buffer = ReplayBuffer(storage=LazyTensorStorage(32), batch_size=16)
    buffer.append_transform(RandomRotation(seed=1))
    buffer.extend(TensorDict({"map_obs": torch.zeros(32, 2, 4, 4, dtype=torch.uint8),
                              "aux_obs": torch.zeros(32, 32)}, batch_size=[32]))
    assert buffer.sample()["aux_obs"][:, -1].unique().numel() > 1


# -- on environments ------------------------------------------------------------------
@pytest.mark.parametrize("num_envs", [1, 3])
@pytest.mark.parametrize("rotation", [False, True])
def test_transformed_env_passes_spec_checks(num_envs, rotation):
    env = make_env("train/l2_corridor", num_envs, seed=0, rotation=rotation)
    check_env_specs(env)
    td = env.reset()
    assert td["map_obs"].shape == (num_envs, 2, 24, 24) and td["map_obs"].dtype == torch.uint8
    assert td["aux_obs"].shape == (num_envs, 32)
    assert "known_map" not in td.keys()


@pytest.mark.slow
def test_parallel_workers_with_maps_of_different_sizes_stack():
    env = make_parallel_env(["tiny/box", "test/t4_large_hall"], 2, num_workers=2, seed=0)
    try:
        rollout = env.rollout(20, break_when_any_done=False)
    finally:
        env.close()
    assert rollout["map_obs"].shape == (2, 2, 20, 2, 24, 24)
    assert rollout["next", "aux_obs"].shape == (2, 2, 20, 32)
    # Different maps: the two workers see different worlds.
    assert not torch.equal(rollout["map_obs"][0], rollout["map_obs"][1])


@pytest.mark.parametrize("env_backend, option, kernel_runs", [
    ("numba", "auto", True), ("torch", "auto", False), ("numba", "torch", False),
    ("torch", "numba", True),
])
def test_state_transform_follows_the_env_backend_unless_told(monkeypatch, env_backend, option,
                                                              kernel_runs):
    import ccrl.env.transforms as transforms

    calls = []
    kernel = transforms._size_adaptive_state_numba
    monkeypatch.setattr(transforms, "_size_adaptive_state_numba",
                        lambda *args: calls.append(1) or kernel(*args))
    env = TransformedEnv(ExplorationEnv("train/l3_rooms", 3, backend=env_backend, seed=1),
                         SizeAdaptiveState(backend=option))
    torch.manual_seed(0)  # rollout's random actions
    maps = env.rollout(5, break_when_any_done=False)["map_obs"]
    assert bool(calls) == kernel_runs
    reference = TransformedEnv(ExplorationEnv("train/l3_rooms", 3, backend="numba", seed=1),
                               SizeAdaptiveState())
    torch.manual_seed(0)
    assert torch.equal(maps, reference.rollout(5, break_when_any_done=False)["map_obs"])


def test_state_transform_rejects_an_unknown_backend():
    with pytest.raises(ValueError, match="backend"):
        SizeAdaptiveState(backend="cuda")


def test_the_state_names_a_missing_simulator_key():
    from tensordict import TensorDict

    td = TensorDict({"known_map": torch.zeros(1, 30, 30, dtype=torch.uint8),
                     "position": torch.zeros(1, 2, dtype=torch.long),
                     "lidar": torch.zeros(1, 31)}, batch_size=[1])
    with pytest.raises(KeyError, match="needs the simulator's 'orientation'"):
        SizeAdaptiveState().build(td)


# -- bad inputs ----------------------------------------------------------------------------
def _raw(**changes) -> TensorDict:
    raw = {"known_map": torch.zeros(2, 30, 30, dtype=torch.uint8),
           "position": torch.tensor([[5, 5], [6, 6]]), "orientation": torch.tensor([0, 1]),
           "lidar": torch.zeros(2, 31)}
    return TensorDict({**raw, **changes}, batch_size=[])


@pytest.mark.parametrize("size", [0, (24, 0), (24,), (24.5, 24)])
def test_a_state_size_that_is_not_two_positive_ints_is_a_one_line_error(size):
    with pytest.raises(ValueError, match=r"SizeAdaptiveState size must be \(height, width\)"):
        SizeAdaptiveState(size=size)


@pytest.mark.parametrize("changes, message", [
    ({"known_map": torch.zeros(3, 30, 30, dtype=torch.uint8)},
     r"position must have shape \[3, 2\] to fit known_map of shape \[3, 30, 30\]"),
    ({"known_map": torch.zeros(2, 30, 30)}, "known_map must be uint8"),
    ({"position": torch.tensor([[5, 5], [40, 6]])},
     r"position \[40, 6\] lies off the known_map of 30 x 30 cells"),
    ({"position": torch.tensor([[5, -1], [6, 6]])}, r"position \[5, -1\] lies off"),
    ({"orientation": torch.tensor([0, 7])}, "orientation must be in 0..3 .*, got 7"),
    ({"lidar": torch.zeros(3, 31)}, r"lidar must have shape \[2, 31\]"),
])
@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_simulator_keys_that_do_not_fit_are_one_line_errors(changes, message, backend):
    with pytest.raises(ValueError, match=message):
        SizeAdaptiveState(backend=backend).build(_raw(**changes))


def test_rotate_state_refuses_non_square_maps_it_would_turn():
    maps, aux = torch.zeros(2, 2, 24, 20, dtype=torch.uint8), torch.zeros(2, 32)
    for k in (1, torch.tensor([0, 2])):
        with pytest.raises(ValueError, match=r"map_obs must be square .* got shape \[2, 2, 24, 20\]"):
            rotate_state(maps, aux, k)
    assert rotate_state(maps, aux, 2)[0].shape == maps.shape  # a half turn keeps the shape
