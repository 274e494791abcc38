"""The building generator: seeded, each feature where asked, valid and solvable maps."""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np
import pytest
import torch

from ccrl.cli.generator_bench import rollout_check
from ccrl.cli.map import main
from ccrl.env import buildings
from ccrl.env.builders import make_env
from ccrl.env.buildings import (
    FEATURES,
    BuildingSpec,
    GenerationError,
    draw_free_cells,
    generate_building,
    generate_buildings,
    render,
)
from ccrl.env.frontier import FrontierPolicy
from ccrl.env.maps import (
    FREE,
    OCCUPIED,
    check_room,
    inner_shape,
    load_map,
    map_from_array,
    map_to_text,
)

COMBINATIONS = [combo for n in range(len(FEATURES) + 1)
                for combo in itertools.combinations(FEATURES, n)]
SEEDS = range(12)


def drawings(features, difficulty=0.5, seeds=SEEDS, **fields):
    """Cells of the first successful drawing per seed (no solvability check: fast)."""
    spec = BuildingSpec(features=features, difficulty=difficulty, **fields)
    grids = []
    for seed in seeds:
        for draw in range(spec.max_draws):
            free = draw_free_cells(spec, np.random.default_rng([seed, 0, draw]))
            if free is not None:
                grids.append(render(free))
                break
    return grids


# -- detectors, written from the definitions in docs/GENERATOR.md --------------------------
def components(mask: np.ndarray, diagonal: bool) -> list[set]:
    """Connected sets of True cells (4- or 8-connected), by breadth-first search."""
    steps = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if diagonal:
        steps += [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    seen, found = np.zeros_like(mask), []
    for start in zip(*np.nonzero(mask)):
        if seen[start]:
            continue
        seen[start] = True
        part, queue = {start}, deque([start])
        while queue:
            r, c = queue.popleft()
            for dr, dc in steps:
                n = (r + dr, c + dc)
                inside = 0 <= n[0] < mask.shape[0] and 0 <= n[1] < mask.shape[1]
                if inside and mask[n] and not seen[n]:
                    seen[n] = True
                    part.add(n)
                    queue.append(n)
        found.append(part)
    return found


def holes(grid: np.ndarray) -> int:
    """Groups of non-free cells that the free area surrounds (8-connected, not reaching the
    outside beyond the map): each is a way round, a loop."""
    solid = np.pad(grid != FREE, 1, constant_values=True)
    return sum((0, 0) not in part for part in components(solid, diagonal=True))


def doors(grid: np.ndarray, width: int) -> list[list[tuple[int, int]]]:
    """Openings in straight walls: runs of 1..width free cells along a row or column with a
    wall cell just beyond each end."""
    found = []
    for cells, to_cell in ((grid, lambda i, j: (i, j)), (grid.T, lambda i, j: (j, i))):
        for i, line in enumerate(cells):
            j = 0
            while j < len(line):
                if line[j] != FREE:
                    j += 1
                    continue
                end = j
                while end < len(line) and line[end] == FREE:
                    end += 1
                if end - j <= width and j > 0 and end < len(line) \
                        and line[j - 1] == OCCUPIED and line[end] == OCCUPIED:
                    found.append([to_cell(i, k) for k in range(j, end)])
                j = end
    return found


def rooms(grid: np.ndarray, door_width: int) -> int:
    """Areas of 9 or more free cells left when every door is walled up."""
    closed = grid == FREE
    for door in doors(grid, door_width):
        for cell in door:
            closed[cell] = False
    return sum(len(part) >= 9 for part in components(closed, diagonal=False))


def passages(grid: np.ndarray, width: int, length: int, blind: bool) -> int:
    """Straight passages exactly ``width`` free cells wide between two walls, at least
    ``length`` cells long; ``blind``: only those that end in a wall (dead ends)."""
    found = 0
    for cells in (grid, grid.T, grid[::-1], grid.T[::-1]):
        free, wall = cells == FREE, cells == OCCUPIED
        for col in range(1, cells.shape[1] - width):
            fits = free[:, col:col + width].all(1) & wall[:, col - 1] & wall[:, col + width]
            run = 0
            for row in range(cells.shape[0]):
                run = run + 1 if fits[row] else 0
                if run < length:
                    continue
                if not blind:
                    found += run == length
                elif row + 1 < cells.shape[0] and wall[row + 1, col:col + width].all():
                    found += 1
    return found


def wall_tips(grid: np.ndarray) -> int:
    """Wall cells with free cells on three sides: the end of a wall standing in free space."""
    padded = np.pad(grid, 1)
    neighbours = [padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]]
    free_sides = sum((n == FREE).astype(int) for n in neighbours)
    return int(((grid == OCCUPIED) & (free_sides == 3)).sum())


# -- seeds -------------------------------------------------------------------------------
def test_the_same_seed_gives_the_same_building_and_other_seeds_differ():
    spec = BuildingSpec(difficulty=0.2)
    first = generate_buildings(spec, 2, seed=5)
    again = generate_buildings(spec, 2, seed=5)
    other = generate_buildings(spec, 2, seed=6)
    assert [b.grid.tobytes() for b in first] == [b.grid.tobytes() for b in again]
    assert [b.source for b in first] == [b.source for b in again]
    grids = {b.grid.tobytes() for b in first + other}
    assert len(grids) == 4  # every index of every seed is a building of its own


def test_the_source_names_everything_needed_to_draw_it_again():
    spec = BuildingSpec(features=("rooms", "loops"), difficulty=0.25, door_width=1)
    building = generate_building(spec, seed=7, index=1)
    assert building.source == "generated:loops+rooms,d=0.25,door_width=1,seed=7,index=1"
    assert generate_buildings(spec, 2, seed=7)[1].grid.tobytes() == building.grid.tobytes()


def test_a_building_that_fails_the_check_is_drawn_again_from_the_next_seed(monkeypatch):
    spec = BuildingSpec(features=("rooms",))
    valid = []  # the drawings of seed 0 that pass the map checks, in order
    for draw in range(spec.max_draws):
        free = draw_free_cells(spec, np.random.default_rng([0, 0, draw]))
        if free is not None:
            valid.append(map_from_array(render(free)).grid.tobytes())
        if len(valid) == 2:
            break
    checked = []

    def fail_the_first(building, spec, seed):
        checked.append(building.grid.tobytes())
        return np.array([0.0 if len(checked) == 1 else 1.0])

    monkeypatch.setattr(buildings, "frontier_explore_rates", fail_the_first)
    assert generate_building(spec, seed=0).grid.tobytes() == valid[1]
    assert checked == valid


@pytest.mark.parametrize("difficulty", [0.0, 1.0])
def test_the_check_plays_the_episodes_a_torchrl_rollout_of_the_planner_plays(difficulty):
    # The check steps the bare simulator; its rates must be the rollout's, episode for
    # episode, or the buildings a seed gives would change.
    spec = BuildingSpec(difficulty=difficulty)
    for index, seed in itertools.product(range(2), (1, 2)):
        building = generate_building(spec, seed=5, index=index)
        assert np.array_equal(buildings.frontier_explore_rates(building, spec, seed),
                              rollout_check(building, spec, seed))


def test_when_no_drawing_passes_generation_fails_with_one_line():
    spec = BuildingSpec(features=("rooms",), max_steps=3, max_draws=2)  # 3 steps explore nothing
    with pytest.raises(GenerationError, match=r"no building passed the checks in 2 draws") as caught:
        generate_building(spec, seed=0)
    assert "\n" not in str(caught.value)


# -- features ----------------------------------------------------------------------------
@pytest.mark.parametrize("features", COMBINATIONS, ids=lambda f: "+".join(f) or "hall")
def test_loops_make_a_way_round_and_nothing_else_does(features):
    for grid in drawings(features):
        assert (holes(grid) >= 1) == ("loops" in features)


@pytest.mark.parametrize("features", COMBINATIONS, ids=lambda f: "+".join(f) or "hall")
def test_rooms_have_doors_and_without_rooms_there_is_no_door(features):
    for grid in drawings(features):
        if "rooms" in features:
            assert rooms(grid, door_width=2) >= 2
        else:
            assert doors(grid, 2) == []


@pytest.mark.parametrize("width", [2, 3, 4])
def test_corridors_have_the_width_asked_for(width):
    for grid in drawings(("corridors",), corridor_width=width):
        assert passages(grid, width, length=4, blind=False) >= 1


@pytest.mark.parametrize("features", COMBINATIONS, ids=lambda f: "+".join(f) or "hall")
def test_corners_give_dead_ends_and_nothing_else_does(features):
    for grid in drawings(features):
        assert (passages(grid, 3, length=3, blind=True) >= 1) == ("corners" in features)


def test_corners_in_a_hall_add_standing_walls():
    assert all(wall_tips(grid) >= 1 for grid in drawings(("corners",)))
    assert all(wall_tips(grid) == 0 for grid in drawings(()))


def test_sizes_stay_in_the_range_either_way_round():
    for grid in drawings(FEATURES, rows=(20, 24), cols=(26, 30), seeds=range(20)):
        rows, cols = grid.shape
        assert 20 <= rows <= 24 and 26 <= cols <= 30
        building = map_from_array(grid, padding=0).grid  # the building's own bounding box
        assert building.shape[0] <= rows and building.shape[1] <= cols
        assert max(building.shape[0] / rows, building.shape[1] / cols) == 1  # wings span one way


def test_higher_difficulty_gives_larger_buildings_with_more_rooms():
    easy, hard = drawings(FEATURES, 0.1, seeds=range(20)), drawings(FEATURES, 0.9, seeds=range(20))
    def area(grids):
        return np.mean([np.prod(inner_shape(g)) for g in grids])
    def room_count(grids):
        return np.mean([rooms(g, 2) for g in grids])
    assert area(hard) > 1.2 * area(easy)
    assert room_count(hard) > room_count(easy) + 1


# -- the guarantee -----------------------------------------------------------------------
def fresh_frontier_rates(building, copies=8):
    """Final exploration rates of the frontier planner in episodes the check did not play."""
    env = make_env(building, copies, seed=123, keep_raw=True, max_steps=300, success_threshold=1.0)
    with torch.no_grad():
        rollout = env.rollout(300, FrontierPolicy(), break_when_any_done=False,
                              break_when_all_done=True)
    return rollout["next", "explore_rate"][:, -1]


def test_a_generated_building_is_valid_and_the_frontier_planner_explores_it():
    spec = BuildingSpec(difficulty=0.5)
    building = generate_building(spec, seed=2)
    check_room(building.grid, spec.num_obstacles, building.source)
    assert fresh_frontier_rates(building).mean() >= 0.95


@pytest.mark.slow
@pytest.mark.parametrize("difficulty", [0.0, 0.5, 1.0])
def test_every_generated_building_passes_the_map_checks_and_the_frontier_check(difficulty):
    for features in [("loops",), ("corridors",), ("rooms",), ("corners",), FEATURES]:
        spec = BuildingSpec(features=features, difficulty=difficulty)
        for building in generate_buildings(spec, 2, seed=11):
            check_room(building.grid, spec.num_obstacles, building.source)
            # Its own check passed; fresh episodes, 8 copies, do on average too.
            assert fresh_frontier_rates(building).mean() >= 0.95


def test_a_spec_with_unknown_features_or_values_is_refused():
    with pytest.raises(ValueError, match="unknown building feature.*'stairs'"):
        BuildingSpec(features=("rooms", "stairs"))
    with pytest.raises(ValueError, match="difficulty must be in"):
        BuildingSpec(difficulty=1.5)
    with pytest.raises(ValueError, match="rows must be"):
        BuildingSpec(rows=(30, 20))
    assert BuildingSpec(features=("rooms", "loops")).features == ("loops", "rooms")


# -- the command line --------------------------------------------------------------------
def test_the_command_writes_loadable_maps(tmp_path, capsys):
    out = tmp_path / "generated"
    assert main(["generate", "--features", "loops,rooms", "--difficulty", "0.3", "--seed", "3",
                 "--count", "2", "-o", str(out)]) == 0
    files = sorted(out.glob("*.txt"))
    assert [f.name for f in files] == ["loops+rooms-d0.3-s3-0000.txt", "loops+rooms-d0.3-s3-0001.txt"]
    assert len(capsys.readouterr().out.splitlines()) == 2
    expected = generate_buildings(BuildingSpec(features=("loops", "rooms"), difficulty=0.3), 2, 3)
    for path, building in zip(files, expected):
        assert load_map(path).grid.tobytes() == building.grid.tobytes()
        assert path.read_text().splitlines()[0].startswith(f"; {building.source}")
    assert main(["show", str(files[0])]) == 0
    assert capsys.readouterr().out == map_to_text(expected[0].grid)


@pytest.mark.parametrize("option, value, message", [
    ("--features", "loops,stairs", "--features: unknown feature 'stairs'"),
    ("--difficulty", "1.5", "argument --difficulty: must be in [0, 1], got 1.5"),
    ("--rows", "30-20", "argument --rows: need 12 <= LOW <= HIGH, got '30-20'"),
    ("--rows", "big", "argument --rows: expected LOW-HIGH in cells"),
    ("--count", "0", "argument --count: must be >= 1, got 0"),
])
def test_the_command_refuses_a_bad_option_with_one_line(tmp_path, capsys, option, value, message):
    with pytest.raises(SystemExit) as caught:
        main(["generate", option, value, "-o", str(tmp_path)])
    assert caught.value.code == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    assert len(errors) == 1 and message in errors[0]
    assert not list(tmp_path.iterdir())
