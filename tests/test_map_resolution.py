"""Behaviour of real maps at a chosen cell size: ROS images resampled by ccrl.env.maps.

Every map here is drawn in the test as pixels (0 free, 128 unknown, 255 occupied), saved as
a ROS map_server image (white free, black occupied, 205 unknown) with a yaml at 0.05 m per
pixel, and loaded back at a coarser cell size.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from test_maps import one_connected_area, unpadded

from ccrl.cli.map import main
from ccrl.env.maps import (
    DEFAULT_PADDING,
    FREE,
    OCCUPIED,
    UNKNOWN,
    MapError,
    load_map,
    resample_occupancy,
)

RESOLUTION = 0.05
CELL = 0.25  # 5 pixels a side
K = 5


def building(rows: int, cols: int, margin: int = 0) -> np.ndarray:
    """Free pixels inside a one-pixel ring of wall, with ``margin`` unknown pixels around it."""
    pixels = np.full((rows, cols), OCCUPIED, dtype=np.uint8)
    pixels[1:-1, 1:-1] = FREE
    return np.pad(pixels, margin, constant_values=UNKNOWN)


def save_ros_map(tmp_path, pixels: np.ndarray, *, name: str = "floor", suffix: str = ".png",
                 resolution: str | None = f"{RESOLUTION}") -> str:
    """Write ``pixels`` as a ROS image plus yaml; return the yaml's path."""
    image = np.select([pixels == FREE, pixels == OCCUPIED], [254, 0], default=205).astype(np.uint8)
    Image.fromarray(image).save(tmp_path / f"{name}{suffix}")
    resolution_line = f"resolution: {resolution}\n" if resolution is not None else ""
    (tmp_path / f"{name}.yaml").write_text(
        f"image: {name}{suffix}\n{resolution_line}origin: [0.0, 0.0, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return str(tmp_path / f"{name}.yaml")


def two_rooms(wall_row: int, door: slice | None, margin: int = 3) -> np.ndarray:
    """A 50x50-pixel building split by a one-pixel-thin wall at ``wall_row``, with a door."""
    pixels = building(50, 50)
    pixels[wall_row, :] = OCCUPIED
    if door is not None:
        pixels[wall_row, door] = FREE
    return np.pad(pixels, margin, constant_values=UNKNOWN)


# ---- the rule ------------------------------------------------------------------------------


def test_a_block_is_occupied_if_any_pixel_is_else_free_if_any_is_else_unknown():
    pixels = np.array(
        [[FREE, FREE, FREE, UNKNOWN, UNKNOWN, UNKNOWN],
         [FREE, OCCUPIED, UNKNOWN, FREE, UNKNOWN, UNKNOWN]],
        dtype=np.uint8,
    )
    np.testing.assert_array_equal(resample_occupancy(pixels, 2), [[OCCUPIED, FREE, UNKNOWN]])


def test_a_non_integer_factor_gives_each_cell_the_pixels_whose_centres_fall_inside_it():
    # At 2.5 pixels a cell, centres 0.5, 1.5 | 2.5, 3.5, 4.5 | 5.5, 6.5 | 7.5, 8.5, 9.5.
    for wall in range(10):
        pixels = np.full((1, 10), FREE, dtype=np.uint8)
        pixels[0, wall] = OCCUPIED
        expected_cell = [0, 0, 1, 1, 1, 2, 2, 3, 3, 3][wall]
        assert np.flatnonzero(resample_occupancy(pixels, 2.5)[0] == OCCUPIED).tolist() == [expected_cell]


@pytest.mark.parametrize(("pixels", "factor", "cells"), [(500, 10, 50), (500, 6, 84), (10, 2.5, 4), (7, 1, 7), (3, 4, 1)])
def test_a_partial_last_block_still_makes_a_cell(pixels, factor, cells):
    assert resample_occupancy(np.zeros((pixels, 1), np.uint8), factor).shape == (cells, 1)


def test_a_factor_below_one_is_refused():
    with pytest.raises(ValueError, match="factor must be >= 1"):
        resample_occupancy(np.zeros((4, 4), np.uint8), 0.5)


# ---- (a) thin walls stay closed -------------------------------------------------------------


@pytest.mark.parametrize("offset", range(K))
def test_a_one_pixel_wall_keeps_two_rooms_apart_at_every_alignment(tmp_path, offset):
    yaml_path = save_ros_map(tmp_path, two_rooms(20 + offset, door=None))
    with pytest.raises(MapError, match="cannot be reached"):
        load_map(yaml_path, cell_size=CELL, num_obstacles=0)
    cells = resample_occupancy(two_rooms(20 + offset, door=None), K)
    assert not one_connected_area(cells == FREE)


def test_a_diagonal_one_pixel_wall_stays_closed():
    pixels = building(50, 50)
    pixels[np.arange(50), np.arange(50)] = OCCUPIED  # 8-connected staircase, corner to corner
    assert not one_connected_area(resample_occupancy(pixels, K) == FREE)


# ---- (b) doors stay open --------------------------------------------------------------------


@pytest.mark.parametrize("offset", range(K))
def test_a_door_of_2k_minus_1_pixels_stays_open_at_every_alignment(tmp_path, offset):
    door = slice(20 + offset, 20 + offset + 2 * K - 1)  # 0.45 m: the narrowest door always open
    grid_map = load_map(save_ros_map(tmp_path, two_rooms(22, door)), cell_size=CELL, num_obstacles=0)
    assert one_connected_area(unpadded(grid_map) == FREE)


@pytest.mark.parametrize("offset", range(K))
def test_a_door_exactly_one_cell_wide_stays_open_only_when_it_lines_up_with_the_grid(tmp_path, offset):
    # The building starts 3 pixels in, so the cell grid's columns begin at pixels 0, 5, 10, ...
    door = slice(17 + offset, 17 + offset + K)  # pixel columns of the padded image: 20 + offset
    yaml_path = save_ros_map(tmp_path, two_rooms(22, door))
    if (20 + offset) % K == 0:
        assert one_connected_area(unpadded(load_map(yaml_path, cell_size=CELL, num_obstacles=0)) == FREE)
    else:
        with pytest.raises(MapError, match="cannot be reached"):
            load_map(yaml_path, cell_size=CELL, num_obstacles=0)


def test_a_door_one_pixel_narrower_than_2k_minus_1_closes_at_some_alignment():
    def door_open(offset: int) -> bool:
        pixels = two_rooms(22, slice(17 + offset, 17 + offset + 2 * K - 2))
        return one_connected_area(resample_occupancy(pixels, K) == FREE)

    assert not all(door_open(offset) for offset in range(K))


@pytest.mark.parametrize("offset", range(5))
def test_a_door_of_2k_minus_1_pixels_stays_open_at_a_non_integer_factor(offset):
    pixels = building(40, 40)
    pixels[20, :] = OCCUPIED
    pixels[20, 10 + offset : 14 + offset] = FREE  # 4 pixels = 2 * 2.5 - 1
    assert one_connected_area(resample_occupancy(pixels, 2.5) == FREE)


def test_free_unknown_and_wall_pixels_in_one_block_make_a_wall_cell_and_a_valid_map(tmp_path):
    grid_map = load_map(save_ros_map(tmp_path, building(40, 40, margin=3)), cell_size=CELL, num_obstacles=0)
    cells = unpadded(grid_map)
    assert cells.shape == (9, 9)  # 46 pixels make 10 cells; the 10th, pixel 45 alone, is unknown
    assert (cells[0] == OCCUPIED).all() and (cells[1:-1, 1:-1] == FREE).all()


# ---- (c) sizes ------------------------------------------------------------------------------


@pytest.mark.parametrize(("cell_size", "cells"), [(None, 500), (0.05, 500), (0.15, 167), (0.5, 50)])
def test_a_500_pixel_map_at_5_cm_has_500_times_5_cm_over_the_cell_size_cells(tmp_path, cell_size, cells):
    grid_map = load_map(save_ros_map(tmp_path, building(500, 500), suffix=".pgm"), cell_size=cell_size)
    assert unpadded(grid_map).shape == (cells, cells)
    assert grid_map.grid.shape == (cells + 2 * DEFAULT_PADDING, cells + 2 * DEFAULT_PADDING)


# ---- (d) the command line -------------------------------------------------------------------


def test_convert_writes_a_text_map_that_loads_as_the_resampled_grid(tmp_path, capsys):
    yaml_path = save_ros_map(tmp_path, building(50, 50))
    out = tmp_path / "floor.txt"
    assert main(["convert", yaml_path, "--cell-size", "0.25", "-o", str(out)]) == 0
    assert capsys.readouterr().out == (
        f"{yaml_path}: 50x50 pixels of 0.05 m -> 10x10 cells of 0.25 m (8x8 inside), written to {out}\n"
    )
    np.testing.assert_array_equal(load_map(out).grid, load_map(yaml_path, cell_size=0.25).grid)


# ---- (e) errors -----------------------------------------------------------------------------


def one_line_map_error(spec, match: str, **kwargs) -> str:
    with pytest.raises(MapError, match=match) as caught:
        load_map(spec, **kwargs)
    assert "\n" not in str(caught.value)
    return str(caught.value)


def test_a_cell_finer_than_the_pixels_is_refused_naming_the_yaml(tmp_path):
    yaml_path = save_ros_map(tmp_path, building(20, 20))
    assert one_line_map_error(yaml_path, "finer than the map's resolution", cell_size=0.04).startswith(yaml_path)


def test_a_yaml_without_a_resolution_cannot_give_a_cell_size(tmp_path):
    yaml_path = save_ros_map(tmp_path, building(20, 20), resolution=None)
    assert one_line_map_error(yaml_path, "no 'resolution'", cell_size=0.25).startswith(yaml_path)
    save_ros_map(tmp_path, building(20, 20), name="odd", resolution="fine")
    one_line_map_error(tmp_path / "odd.png", "resolution must be a positive number", cell_size=0.25)


def test_a_map_without_a_yaml_cannot_give_a_cell_size(tmp_path):
    (tmp_path / "box.txt").write_text("#####\n#...#\n#...#\n#...#\n#####\n")
    one_line_map_error(tmp_path / "box.txt", "box.txt: a cell size needs a ROS yaml", cell_size=0.25)


@pytest.mark.parametrize("cell_size", [0, -0.5])
def test_a_non_positive_cell_size_is_refused(tmp_path, cell_size):
    with pytest.raises(ValueError, match="cell_size must be > 0"):
        load_map(save_ros_map(tmp_path, building(20, 20)), cell_size=cell_size)


def test_errors_of_a_resampled_map_name_its_cell_size(tmp_path):
    yaml_path = save_ros_map(tmp_path, two_rooms(22, door=None))
    assert f"{yaml_path} at 0.25 m cells: " in one_line_map_error(yaml_path, "cannot be reached", cell_size=CELL)


@pytest.mark.parametrize(("cell_size", "message"), [("0.01", "finer than"), ("0.25", "no 'resolution'")])
def test_convert_reports_a_bad_map_on_one_line_and_exits_1(tmp_path, capsys, cell_size, message):
    yaml_path = save_ros_map(tmp_path, building(20, 20), resolution="0.05" if message == "finer than" else None)
    assert main(["convert", yaml_path, "--cell-size", cell_size, "-o", str(tmp_path / "out.txt")]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and message in err and yaml_path in err
    assert not (tmp_path / "out.txt").exists()


@pytest.mark.parametrize("args", [["--cell-size", "0"], ["--cell-size", "-1"], ["--cell-size", "half"],
                                  ["--cell-size", "0.5", "-o", "out.png"]])
def test_convert_usage_errors_exit_2(tmp_path, capsys, args):
    if "-o" not in args:
        args = [*args, "-o", str(tmp_path / "out.txt")]
    with pytest.raises(SystemExit) as caught:
        main(["convert", save_ros_map(tmp_path, building(20, 20)), *args])
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert "--cell-size" in err or "out.png" in err
