"""Behaviour of ccrl.env.maps.resampling: real maps at a chosen cell size, ROS images resampled.

Every map here is drawn in the test as pixels (0 free, 128 unknown, 255 occupied), saved as
a ROS map_server image (white free, black occupied, 205 unknown) with a yaml at 0.05 m per
pixel, and loaded back at a coarser cell size.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from test_maps import grown_area, one_connected_area, unpadded

from ccrl.cli.map import main
from ccrl.env.maps import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    MapError,
    load_map,
    close_building,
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


def free_areas(cells: np.ndarray) -> list:
    """The 4-connected free areas of ``cells``, by the test oracle's growth."""
    areas, left = [], cells == FREE
    while left.any():
        areas.append(grown_area(left))
        left &= ~areas[-1]
    return areas


# ---- the rule ------------------------------------------------------------------------------


def test_a_cell_is_free_where_a_robot_one_cell_wide_fits_and_a_wall_where_it_does_not():
    # A 4x4-pixel room in a one-pixel ring, at 2 pixels a cell: the robot (2x2 pixels) fits
    # with its centre at pixel coordinates 2..4, which fall in cells 1 and 2.
    pixels = np.pad(np.full((4, 4), FREE, np.uint8), 1, constant_values=OCCUPIED)
    np.testing.assert_array_equal(resample_occupancy(pixels, 2),
                                  [[OCCUPIED] * 3, [OCCUPIED, FREE, FREE], [OCCUPIED, FREE, FREE]])


def test_a_cell_that_covers_only_unknown_pixels_stays_unknown():
    pixels = np.pad(np.pad(np.full((4, 4), FREE, np.uint8), 1, constant_values=OCCUPIED), [(0, 0), (0, 4)],
                    constant_values=UNKNOWN)
    assert (resample_occupancy(pixels, 2)[:, -2:] == UNKNOWN).all()


def test_at_one_pixel_a_cell_the_map_is_unchanged():
    pixels = two_rooms(20, door=slice(10, 11))
    np.testing.assert_array_equal(resample_occupancy(pixels, 1), pixels)


@pytest.mark.parametrize(("pixels", "factor", "cells"), [(500, 10, 50), (500, 6, 84), (10, 2.5, 4), (7, 1, 7), (3, 4, 1)])
def test_a_partial_last_block_still_makes_a_cell(pixels, factor, cells):
    assert resample_occupancy(np.zeros((pixels, 1), np.uint8), factor).shape == (cells, 1)


def test_a_factor_below_one_is_refused():
    with pytest.raises(ValueError, match="factor must be >= 1"):
        resample_occupancy(np.zeros((4, 4), np.uint8), 0.5)


# ---- (a) thin walls stay closed -------------------------------------------------------------


@pytest.mark.parametrize("offset", range(K))
def test_a_one_pixel_wall_keeps_two_rooms_apart_at_every_alignment(offset):
    assert len(free_areas(resample_occupancy(two_rooms(20 + offset, door=None), K))) == 2


@pytest.mark.parametrize("vertical", [False, True])
@pytest.mark.parametrize("offset", range(K))
def test_a_gap_narrower_than_a_cell_is_a_wall_at_every_alignment(offset, vertical):
    pixels = two_rooms(20 + offset, door=slice(17 + offset, 17 + offset + K - 1))
    assert len(free_areas(resample_occupancy(pixels.T if vertical else pixels, K))) == 2


def test_a_diagonal_one_pixel_wall_stays_closed():
    pixels = building(50, 50)
    pixels[np.arange(50), np.arange(50)] = OCCUPIED  # 8-connected staircase, corner to corner
    assert not one_connected_area(resample_occupancy(pixels, K) == FREE)


# ---- (b) doors at least one cell wide stay open ---------------------------------------------


@pytest.mark.parametrize("width", [K, K + 2, 2 * K - 1])
@pytest.mark.parametrize("vertical", [False, True])
@pytest.mark.parametrize("offset", range(K))
def test_a_door_at_least_one_cell_wide_stays_open_at_every_alignment(tmp_path, offset, vertical, width):
    pixels = two_rooms(20 + offset, door=slice(17 + offset, 17 + offset + width))
    grid_map = load_map(save_ros_map(tmp_path, pixels.T if vertical else pixels), cell_size=CELL, num_obstacles=0)
    cells = unpadded(grid_map)
    assert one_connected_area(cells == FREE)
    # Both rooms are there, each about 4 cells deep on its side of the wall.
    axis = 0 if not vertical else 1
    free_lines = np.flatnonzero((cells == FREE).any(axis=1 - axis))
    assert len(free_lines) >= 8


@pytest.mark.parametrize("offset", range(5))
def test_a_door_one_cell_wide_stays_open_at_a_non_integer_factor_and_a_narrower_one_closes(offset):
    pixels = building(40, 40)
    pixels[20, :] = OCCUPIED
    door = pixels.copy()
    door[20, 10 + offset : 13 + offset] = FREE  # 3 pixels, at least 2.5
    gap = pixels.copy()
    gap[20, 10 + offset : 12 + offset] = FREE  # 2 pixels, narrower than a cell
    assert one_connected_area(resample_occupancy(door, 2.5) == FREE)
    assert len(free_areas(resample_occupancy(gap, 2.5))) == 2


def test_a_corridor_one_cell_wide_stays_open_along_its_length():
    for offset in range(K):
        pixels = building(60, 60)
        pixels[1:-1, 1:-1] = OCCUPIED
        pixels[5:-5, 20 + offset : 20 + offset + K] = FREE  # a vertical corridor, K pixels wide
        pixels[5:10, 5:-5] = FREE  # rooms at its two ends
        pixels[-10:-5, 5:-5] = FREE
        assert one_connected_area(resample_occupancy(pixels, K) == FREE)


# ---- (c) closing the building ---------------------------------------------------------------


def test_closing_keeps_the_largest_area_and_walls_free_space_off_from_the_unknown():
    cells = np.full((6, 9), UNKNOWN, np.uint8)
    cells[1:5, 1:5] = FREE  # an open room: no walls at all
    cells[2, 7] = FREE  # a speck outside it
    closed = close_building(cells)
    assert (closed.dropped_areas, closed.dropped_cells) == (1, 1)
    assert closed.walls_added == 16  # the ring around the 4x4 room
    assert closed.cells[2, 7] == UNKNOWN
    assert "dropped 1 smaller free area(s) (1 cells)" in closed.summary()
    assert "closed the building with 16 wall cell(s)" in closed.summary()


def test_closing_adds_a_wall_beyond_free_cells_on_the_edge():
    closed = close_building(np.full((3, 3), FREE, np.uint8))
    assert closed.cells.shape == (5, 5) and closed.walls_added == 12  # 4-neighbours: no corners
    assert (closed.cells[1:-1, 1:-1] == FREE).all() and (closed.cells[1:-1, [0, -1]] == OCCUPIED).all()


def test_an_open_ros_map_loads_as_a_closed_building_at_a_cell_size(tmp_path):
    pixels = building(50, 50, margin=3)
    pixels[3, 10:40] = FREE  # a hole in the outer wall, open to the unknown
    pixels[0, 0] = FREE  # a free pixel outside the building
    yaml_path = save_ros_map(tmp_path, pixels)
    with pytest.raises(MapError, match="touches"):
        load_map(yaml_path, num_obstacles=0)  # one cell per pixel: no closing
    cells = unpadded(load_map(yaml_path, cell_size=CELL, num_obstacles=0))
    assert one_connected_area(cells == FREE)


def test_free_unknown_and_wall_pixels_in_one_block_make_a_valid_map(tmp_path):
    grid_map = load_map(save_ros_map(tmp_path, building(40, 40, margin=3)), cell_size=CELL, num_obstacles=0)
    cells = unpadded(grid_map)
    assert (cells[0] == OCCUPIED).all() and (cells[:, 0] == OCCUPIED).all()
    assert (cells[1:-1, 1:-1] == FREE).all()


# ---- (c) sizes ------------------------------------------------------------------------------


@pytest.mark.parametrize(("cell_size", "free_across"), [(None, [498]), (0.05, [498]), (0.15, [166]),
                                                     (0.25, [99, 100]), (0.5, [49, 50])])
def test_a_room_keeps_its_width_to_within_a_cell(tmp_path, cell_size, free_across):
    # 498 free pixels of 5 cm inside a one-pixel wall: 24.9 m.
    grid_map = load_map(save_ros_map(tmp_path, building(500, 500), suffix=".pgm"), cell_size=cell_size)
    cells = unpadded(grid_map)
    assert np.count_nonzero(cells[cells.shape[0] // 2] == FREE) in free_across
    assert (cells[[0, -1], 1:-1] == OCCUPIED).all()  # the thin wall became a wall cell outside


# ---- (d) the command line -------------------------------------------------------------------


def test_convert_writes_a_text_map_that_loads_as_the_resampled_grid(tmp_path, capsys):
    yaml_path = save_ros_map(tmp_path, building(50, 50))
    out = tmp_path / "floor.txt"
    assert main(["convert", yaml_path, "--cell-size", "0.25", "-o", str(out)]) == 0
    assert capsys.readouterr().out == (
        f"{yaml_path}: 50x50 pixels of 0.05 m -> 12x12 cells of 0.25 m (10x10 inside), written to {out}\n"
        f"{yaml_path}: kept the largest free area (100 cells); closed the building with 40 wall "
        "cell(s) where free space met unknown space\n"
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
    yaml_path = save_ros_map(tmp_path, building(12, 12))  # 2 x 2 free cells at 0.25 m
    assert f"{yaml_path} at 0.25 m cells: " in one_line_map_error(yaml_path, "too small", cell_size=CELL)


def test_convert_reports_the_area_it_dropped(tmp_path, capsys):
    yaml_path = save_ros_map(tmp_path, two_rooms(15, door=None))  # rooms of 14 and 34 pixels
    assert main(["convert", yaml_path, "--cell-size", "0.25", "-o", str(tmp_path / "out.txt")]) == 0
    assert "dropped 1 smaller free area(s)" in capsys.readouterr().out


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
