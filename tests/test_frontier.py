"""The nearest-frontier planner: frontiers, shortest safe paths, actions, whole episodes."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from ccrl.env.actions import FORWARD, HEADINGS, TURN_LEFT, TURN_RIGHT
from ccrl.env.builders import make_env
from ccrl.env.frontier import (
    FrontierPolicy,
    _mark_frontiers,
    corner_frontier_cells,
    frontier_actions,
    frontier_cells,
    nearest_frontier_path,
)
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN

CELLS = {".": FREE, "#": OCCUPIED, "?": UNKNOWN}


def grid(text: str) -> np.ndarray:
    """A known map from rows of '.', '#', '?' (free, occupied, unknown)."""
    rows = [line.strip() for line in text.strip().splitlines()]
    return np.array([[CELLS[c] for c in row] for row in rows], dtype=np.uint8)


def distance_to_nearest(known: np.ndarray, start, targets: np.ndarray) -> int | None:
    """Steps from ``start`` to the nearest target over known free cells, by growing the
    reached set one 4-neighbourhood at a time (independent of the planner's BFS)."""
    passable = known == FREE
    reached = np.zeros_like(passable)
    reached[tuple(start)] = True
    for steps in range(known.size):
        if (reached & targets).any():
            return steps
        grown = reached.copy()
        grown[1:] |= reached[:-1]
        grown[:-1] |= reached[1:]
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown &= passable
        if (grown == reached).all():
            return None
        reached = grown
    return None


# -- frontiers ---------------------------------------------------------------------------
def test_frontier_cells_are_known_free_cells_next_to_unknown_ones():
    known = grid("""
        #####
        #..?#
        #.#.#
        #####
    """)
    expected = np.zeros_like(known, dtype=bool)
    expected[1, 2] = expected[2, 3] = True  # the free 4-neighbours of the unknown cell
    assert (frontier_cells(known) == expected).all()


def test_a_corner_frontier_sees_an_unknown_cell_only_diagonally():
    known = grid("""
        ?###
        #...
        #...
    """)
    corners = corner_frontier_cells(known)
    assert corners[1, 1] and corners.sum() == 1
    assert not frontier_cells(known).any()


# -- paths -------------------------------------------------------------------------------
def test_the_path_goes_around_unknown_and_occupied_cells():
    # The frontier (row 1, col 5) is 4 cells away straight along row 1, but that row is
    # blocked by a wall and an unknown cell; the only known free way is the lower corridor.
    known = grid("""
        #########
        #.#?.?###
        #.#.#.###
        #.....###
        #########
    """)
    path = nearest_frontier_path(known, (1, 1), orientation=0)
    assert tuple(path[0]) == (1, 1)
    assert frontier_cells(known)[tuple(path[-1])]
    assert all(known[r, c] == FREE for r, c in path)
    assert len(path) - 1 == distance_to_nearest(known, (1, 1), frontier_cells(known)) == 5


@pytest.mark.parametrize("seed", range(20))
def test_paths_on_random_maps_are_shortest_and_use_known_free_cells_only(seed):
    rng = np.random.default_rng(seed)
    known = rng.choice([FREE, OCCUPIED, UNKNOWN], size=(12, 12), p=[0.6, 0.2, 0.2])
    known = known.astype(np.uint8)
    start = tuple(np.argwhere(known == FREE)[0])
    path = nearest_frontier_path(known, start, orientation=int(rng.integers(4)))
    frontier = frontier_cells(known)
    expected = distance_to_nearest(known, start, frontier)
    if expected is None:  # no ordinary frontier: the planner falls back to corners
        corners = corner_frontier_cells(known)
        corners[start] = False
        expected = distance_to_nearest(known, start, corners)
        frontier = corners
    if expected is None:
        assert len(path) == 0
        return
    assert len(path) - 1 == expected
    assert tuple(path[0]) == start and frontier[tuple(path[-1])]
    assert all(known[r, c] == FREE for r, c in path)
    steps = np.abs(np.diff(path, axis=0)).sum(1)
    assert (steps == 1).all()  # 4-connected, one cell at a time


def test_no_reachable_frontier_gives_an_empty_path():
    known = grid("""
        #####
        #...#
        #####
    """)
    assert nearest_frontier_path(known, (1, 1)).shape == (0, 2)


# -- actions -----------------------------------------------------------------------------
# Agent at the centre of a known 3x3 room; a single opening to the unknown on the left.
ROOM = """
    #######
    #.....#
    #.....#
    ?.....#
    #.....#
    #.....#
    #######
"""


@pytest.mark.parametrize("orientation, action", [
    (2, FORWARD),      # facing -col: the frontier is ahead
    (3, TURN_LEFT),    # facing -row: it is to the left
    (1, TURN_RIGHT),   # facing +row: it is to the right
    (0, TURN_RIGHT),   # facing +col: it is behind, turn right (twice)
])
def test_the_first_move_of_the_path_becomes_the_action(orientation, action):
    known = grid(ROOM)
    actions = frontier_actions(known[None], np.array([[3, 3]]), np.array([orientation]))
    assert actions.tolist() == [action]


def test_standing_on_the_frontier_turns_towards_the_unknown_cell_behind():
    known = grid(ROOM)
    # At (3, 1), facing +col: the unknown neighbour (3, 0) is behind.
    assert frontier_actions(known[None], np.array([[3, 1]]), np.array([0])).tolist() == [TURN_RIGHT]


def test_without_a_reachable_frontier_the_planner_turns_in_place():
    known = grid("""
        #####
        #...#
        #####
    """)
    assert frontier_actions(known[None], np.array([[1, 2]]), np.array([0])).tolist() == [TURN_RIGHT]


def test_the_policy_writes_one_action_per_copy_for_any_batch_shape():
    known = np.stack([grid(ROOM)] * 6).reshape(2, 3, 7, 7)
    td = TensorDict({
        "known_map": torch.from_numpy(known),
        "position": torch.tensor([3, 3]).expand(2, 3, 2),
        "orientation": torch.tensor([2, 3, 1, 0, 2, 2]).reshape(2, 3),
    }, batch_size=[2, 3])
    actions = FrontierPolicy()(td)["action"]
    assert actions.shape == (2, 3)
    assert actions.flatten().tolist() == [FORWARD, TURN_LEFT, TURN_RIGHT, TURN_RIGHT, FORWARD,
                                          FORWARD]


# -- whole episodes ----------------------------------------------------------------------
@pytest.mark.parametrize("map_name", ["tiny/box", "tiny/corridor"])
def test_the_planner_explores_a_tiny_map_completely_and_only_moves_into_known_free_cells(map_name):
    env = make_env(map_name, 6, seed=3, keep_raw=True, success_threshold=1.0, max_steps=200)
    rollout = env.rollout(200, FrontierPolicy(), break_when_any_done=False,
                          break_when_all_done=True)
    done = rollout["next", "done"].squeeze(-1)
    assert done[:, -1].all()
    # Every copy reaches full exploration (success ends the episode) without a collision.
    assert (rollout["next", "explore_rate"][:, -1] == 1.0).all()
    assert not rollout["next", "collision"].any()
    # Each forward move went into a cell the agent already knew to be free.
    heading = torch.tensor(HEADINGS)[rollout["orientation"]]
    ahead = rollout["position"] + heading
    copies, steps = torch.meshgrid(torch.arange(6), torch.arange(rollout.shape[1]), indexing="ij")
    cell_ahead = rollout["known_map"][copies, steps, ahead[..., 0], ahead[..., 1]]
    forward = rollout["action"] == FORWARD
    assert (cell_ahead[forward] == FREE).all()


def test_the_planner_s_one_pass_masks_are_the_frontier_definitions():
    # frontier_actions marks both kinds of frontier in one compiled pass; it must mark
    # exactly the cells the two numpy definitions name.
    rng = np.random.default_rng(0)
    for _ in range(200):
        shape = (3, int(rng.integers(1, 12)), int(rng.integers(1, 12)))
        known = rng.choice(np.array([FREE, UNKNOWN, OCCUPIED], dtype=np.uint8), size=shape,
                           p=[0.5, 0.3, 0.2])
        frontier, corners = np.empty(shape, dtype=bool), np.empty(shape, dtype=bool)
        _mark_frontiers(known, frontier, corners)
        assert np.array_equal(frontier, frontier_cells(known))
        assert np.array_equal(corners, corner_frontier_cells(known))
