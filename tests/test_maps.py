"""Behaviour of ccrl.env.maps.loading (map specs: bundled names, files, GridMaps) and of the
bundled maps; the helpers here serve every map test (test_map_formats, test_map_checks, ...)."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
import pytest

from ccrl.env.buildings import BuildingSpec, generate_building
from ccrl.env.maps import (
    DEFAULT_PADDING,
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    MapError,
    bundled_map_names,
    inner_shape,
    load_map,
    load_maps,
    map_to_text,
)
from ccrl.env.maps import loading

TRAIN = ["train/l1_loop", "train/l2_corridor", "train/l3_rooms", "train/l4_corner", "train/l5_combination"]
TEST = ["test/t1_small_office", "test/t2_warehouse", "test/t3_maze", "test/t4_large_hall", "test/t5_irregular"]
TINY = ["tiny/box", "tiny/corridor"]
PAPER = [f"paper/{name}" for name in ("l1_loop", "l2_corridor", "l3_rooms", "l4_corner",
                                      "l5_combination", "t1", "t2", "t3", "t4", "t5")]
# The held-out set (maps/heldout/README.md): the generator's spec and seed of each series.
HELDOUT_SEED = 7
HELDOUT_SPECS = {
    "corridors": BuildingSpec(features=("corridors",), difficulty=0.8, rows=(35, 45), cols=(60, 75)),
    "rooms": BuildingSpec(features=("rooms",), difficulty=0.8, rows=(35, 45), cols=(45, 60)),
}
HELDOUT = [f"heldout/{feature}-d0.8-s{HELDOUT_SEED}-{index:04d}"
           for feature in HELDOUT_SPECS for index in range(5)]


def room(rows: int, cols: int) -> np.ndarray:
    """A closed rectangular room: ``rows`` x ``cols`` free cells inside one ring of wall."""
    cells = np.full((rows + 2, cols + 2), OCCUPIED, dtype=np.uint8)
    cells[1:-1, 1:-1] = FREE
    return cells


def write(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text(text)
    return path


def unpadded(grid_map: GridMap) -> np.ndarray:
    p = grid_map.padding
    return grid_map.grid[p:-p, p:-p] if p else grid_map.grid


def grown_area(free: np.ndarray) -> np.ndarray:
    """Test oracle, independent of the loader's search: the cells of ``free`` reached from
    its first one by repeated 4-neighbour dilation."""
    reached = np.zeros_like(free)
    reached[tuple(np.argwhere(free)[0])] = True
    while True:
        grown = reached.copy()
        grown[1:] |= reached[:-1]
        grown[:-1] |= reached[1:]
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown &= free
        if (grown == reached).all():
            return reached
        reached = grown


def one_connected_area(free: np.ndarray) -> bool:
    return bool((grown_area(free) == free).all())


def assert_one_line_error(spec, match: str, **kwargs) -> str:
    with pytest.raises(MapError, match=match) as caught:
        load_map(spec, **kwargs)
    message = str(caught.value)
    assert "\n" not in message
    return message


# ---- map specs -----------------------------------------------------------------------------


def test_a_grid_map_spec_is_returned_unchanged():
    grid_map = load_map("tiny/box")
    assert load_map(grid_map) is grid_map
    assert load_maps([grid_map, "tiny/corridor"])[0] is grid_map


def test_load_maps_refuses_a_lone_string():
    with pytest.raises(TypeError, match="load_map"):
        load_maps("tiny/box")


def test_without_the_installed_package_data_the_bundled_maps_come_from_the_checkout(monkeypatch):
    installed = bundled_map_names()

    def not_installed(package):
        raise ModuleNotFoundError(f"No module named {package!r}")

    monkeypatch.setattr(importlib.resources, "files", not_installed)
    loading._bundled_dir.cache_clear()
    loading._bundled_paths.cache_clear()
    try:
        assert bundled_map_names() == installed
        checkout = Path(__file__).resolve().parent.parent / "maps"
        assert load_map("tiny/box").source == str(checkout / "tiny" / "box.txt")
    finally:
        loading._bundled_dir.cache_clear()
        loading._bundled_paths.cache_clear()


# ---- bundled maps --------------------------------------------------------------------------


def test_bundled_names_list_the_train_test_tiny_paper_and_heldout_maps():
    assert bundled_map_names() == sorted(TEST + TINY + TRAIN + PAPER + HELDOUT)


@pytest.mark.parametrize("name", TRAIN + TEST + TINY)
def test_every_free_cell_has_a_full_24x24_crop_inside_the_padded_grid(name):
    grid = load_map(name).grid
    height, width = grid.shape
    rows, cols = np.nonzero(grid == FREE)
    assert rows.min() - 12 >= 0 and rows.max() + 12 <= height
    assert cols.min() - 12 >= 0 and cols.max() + 12 <= width


def test_paper_maps_have_the_papers_inside_sizes_and_its_licence_beside_them():
    sizes = [inner_shape(load_map(name).grid) for name in PAPER]
    expected = [(18, 18), (23, 18), (23, 23), (23, 28), (28, 28)]
    assert sizes == expected * 2  # the test maps share the training maps' sizes
    licence = Path(__file__).resolve().parent.parent / "maps" / "paper" / "LICENSE"
    assert "MIT License" in licence.read_text()


def test_paper_corridor_level_is_two_rooms_joined_by_a_three_cell_corridor():
    grid = load_map("paper/l2_corridor").grid
    free_per_row = (grid == FREE).sum(axis=1)
    corridor_rows = free_per_row[(free_per_row > 0) & (free_per_row < free_per_row.max())]
    assert len(corridor_rows) >= 10 and (corridor_rows == 3).all()


@pytest.mark.parametrize("name", TRAIN + TEST + TINY + PAPER + HELDOUT)
def test_bundled_map_loads_with_defaults_as_one_connected_area(name):
    grid_map = load_map(name)
    assert grid_map.name == name
    assert grid_map.padding == DEFAULT_PADDING
    assert one_connected_area(grid_map.grid == FREE)


def test_training_levels_are_20_to_30_cells_wide_inside_and_not_all_one_size():
    sizes = [inner_shape(load_map(name).grid) for name in TRAIN]
    assert all(20 <= rows <= 30 and 20 <= cols <= 30 for rows, cols in sizes)
    assert len(set(sizes)) >= 2


def test_test_maps_have_sizes_of_their_own():
    train_sizes = {inner_shape(load_map(name).grid) for name in TRAIN}
    test_sizes = [inner_shape(load_map(name).grid) for name in TEST]
    assert not train_sizes & set(test_sizes)
    assert all(15 <= min(size) and max(size) <= 40 for size in test_sizes)


def test_heldout_maps_are_larger_than_every_training_level():
    training = [inner_shape(load_map(name).grid) for name in TRAIN + PAPER[:5]]
    largest_side = max(max(size) for size in training)
    for name in HELDOUT:
        rows, cols = inner_shape(load_map(name).grid)
        assert max(rows, cols) > max(30, largest_side), name
        assert min(rows, cols) > 30, name


def _heldout_text(name: str) -> tuple[str, str]:
    """(first comment line, map text) of a held-out map file."""
    path = Path(__file__).resolve().parent.parent / "maps" / f"{name}.txt"
    header, _, text = path.read_text(encoding="utf-8").partition("\n")
    return header, text


@pytest.mark.parametrize("name", HELDOUT)
def test_heldout_map_names_the_spec_seed_and_index_of_its_series(name):
    feature, index = name.removeprefix("heldout/").split("-")[0], int(name[-4:])
    header, _ = _heldout_text(name)
    expected = f"generated:{HELDOUT_SPECS[feature].label()},seed={HELDOUT_SEED},index={index}"
    assert header.startswith(f"; {expected}:")


def test_a_heldout_map_is_what_the_generator_draws_from_its_seed():
    # One building redrawn (with its solvability check, the slow part); the headers tie
    # the others to the same spec and seed.
    name = "heldout/corridors-d0.8-s7-0000"
    building = generate_building(HELDOUT_SPECS["corridors"], HELDOUT_SEED, index=0)
    assert map_to_text(building.grid) == _heldout_text(name)[1]


def test_irregular_test_map_has_outside_cells_within_its_outline():
    cells = unpadded(load_map("test/t5_irregular"))
    assert cells[0, 0] == UNKNOWN and cells[-1, -1] == UNKNOWN


# ---- bad specs: one-line MapError naming the spec ------------------------------------------


def test_missing_file(tmp_path):
    message = assert_one_line_error(tmp_path / "absent.txt", "no such map file")
    assert "absent.txt" in message


def test_unknown_name_lists_the_bundled_maps():
    assert_one_line_error("train/l9_nowhere", "no such map file or bundled map.*train/l1_loop")


def test_an_unknown_name_with_a_dot_in_it_is_no_such_map_not_a_file_suffix():
    message = assert_one_line_error("heldout/corridors-d0.8-s7-9999",
                                    "no such map file or bundled map.*heldout/corridors-d0.8")
    assert "suffix" not in message


def test_unsupported_suffix(tmp_path):
    path = write(tmp_path, "plan.bmp", "")
    message = assert_one_line_error(path, r"unsupported map file suffix '\.bmp'")
    assert ".txt" in message and ".png" in message and ".npy" in message
