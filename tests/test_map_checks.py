"""Behaviour of ccrl.env.maps.checks: the checks every map goes through (closed, connected,
room for the obstacles, the size limit), with their one-line errors, and the crop and
padding of a map that passes them."""

from __future__ import annotations

import numpy as np
import pytest
from test_maps import assert_one_line_error, room, unpadded, write

from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN, MapError, check_room, load_map, map_from_array


# ---- good inputs ---------------------------------------------------------------------------


def test_padding_surrounds_the_cropped_building_with_unknown(tmp_path):
    array = np.full((20, 20), UNKNOWN, dtype=np.uint8)
    array[3:13, 5:15] = room(8, 8)
    grid_map = map_from_array(array, padding=5)
    assert grid_map.shape == (20, 20)  # 10x10 building + 5 on each side
    assert grid_map.padding == 5
    ring = np.ones(grid_map.shape, bool)
    ring[5:-5, 5:-5] = False
    assert (grid_map.grid[ring] == UNKNOWN).all()
    np.testing.assert_array_equal(unpadded(grid_map), room(8, 8))


def test_grid_is_a_read_only_c_contiguous_uint8_array():
    grid = load_map("tiny/box").grid
    assert grid.dtype == np.uint8 and grid.ndim == 2
    assert grid.flags.c_contiguous
    assert not grid.flags.writeable
    with pytest.raises(ValueError):
        grid[0, 0] = FREE


def test_walls_that_no_beam_can_reach_become_unknown():
    cells = room(8, 10)
    cells[3:8, 3:8] = OCCUPIED  # a solid 5x5 block: its 3x3 core touches no free cell
    grid_map = map_from_array(cells, num_obstacles=0)
    core = unpadded(grid_map)[4:7, 4:7]
    assert (core == UNKNOWN).all()
    assert grid_map.num_cells == cells.size - 9


# ---- obstacle room -------------------------------------------------------------------------


@pytest.mark.parametrize(("length", "fits"), [(30, True), (29, False)])
def test_four_obstacles_need_28_candidates(length, fits):
    corridor = room(3, length)  # candidates: the middle row less its two ends, length - 2
    if fits:
        check_room(corridor, 4, "corridor")
    else:
        with pytest.raises(MapError, match="corridor: too small for 4 random obstacles.*27.*need 28"):
            check_room(corridor, 4, "corridor")


def test_no_obstacles_need_only_a_free_cell_for_the_agent():
    check_room(room(1, 1), 0, "cell")
    with pytest.raises(MapError, match="too small"):
        check_room(room(1, 1), 1, "cell")


# ---- bad inputs: one-line MapError naming the file (and the cell where it applies) ----------


def test_no_free_cell(tmp_path):
    assert_one_line_error(write(tmp_path, "solid.txt", "###\n###\n"), "solid.txt: no free cell")


def test_free_cell_touching_outside(tmp_path):
    text = "#####\n#...#\n#.. #\n#...#\n#####\n"
    message = assert_one_line_error(write(tmp_path, "hole.txt", text), "touches the outside", num_obstacles=0)
    assert "hole.txt" in message
    assert "free cell at row 2, column 4 (1-based) touches the outside cell at row 3, column 4" in message


def test_free_cell_on_the_array_border(tmp_path):
    cells = room(8, 8)
    cells[5, 0] = FREE
    np.save(tmp_path / "door.npy", cells)
    message = assert_one_line_error(tmp_path / "door.npy", "touches the map edge")
    assert "door.npy" in message and "row 6, column 1" in message


def test_free_cells_in_two_separate_areas(tmp_path):
    cells = np.hstack([room(8, 8), room(8, 8)])
    np.save(tmp_path / "twins.npy", cells)
    message = assert_one_line_error(tmp_path / "twins.npy", "cannot be reached")
    assert "twins.npy" in message and "row 2, column 12" in message


def test_too_small_for_the_obstacles(tmp_path):
    path = write(tmp_path, "closet.txt", "#####\n#...#\n#...#\n#...#\n#####\n")
    assert_one_line_error(path, "closet.txt: too small for 4 random obstacles")
    assert load_map(path, num_obstacles=0).num_cells == 25


def test_arrays_of_the_wrong_shape_or_type():
    with pytest.raises(MapError, match="2-D"):
        map_from_array(np.zeros((2, 3, 3), np.uint8))
    with pytest.raises(MapError, match="dtype float64"):
        map_from_array(room(8, 8).astype(float))


def test_a_large_map_with_a_cut_off_room_is_refused_naming_a_cell_of_it(tmp_path):
    # A 600x600 floor with a walled-in room far from the first free cell.
    cells = np.full((600, 600), OCCUPIED, dtype=np.uint8)
    cells[1:-1, 1:-1] = FREE
    cells[500:520, 500:520] = OCCUPIED
    cells[505:515, 505:515] = FREE
    np.save(tmp_path / "floor.npy", cells)
    with pytest.raises(MapError, match=r"floor\.npy: the free cell at .* cannot be reached"):
        load_map(tmp_path / "floor.npy")
    cells[505:515, 505:515] = OCCUPIED
    np.save(tmp_path / "floor.npy", cells)
    # Filled in, it loads; the block's inner walls, seen from nowhere, do not count.
    assert load_map(tmp_path / "floor.npy").num_cells == 600 * 600 - 18 * 18


# ---- size limit: read from the file's header -----------------------------------------------


def test_a_huge_npy_is_refused_from_its_header(tmp_path):
    path = tmp_path / "huge.npy"
    with path.open("wb") as file:  # the header of a 5.96 GiB array, none of its data
        np.lib.format.write_array_header_1_0(
            file, {"descr": "|u1", "fortran_order": False, "shape": (80_000, 80_000)})
    message = assert_one_line_error(path, "an array of 80000 x 80000 is larger than a map may be")
    assert "huge.npy" in message


def test_a_huge_png_is_refused_before_it_is_decoded(tmp_path):
    import struct
    import zlib

    side = 8193  # one past 8192 x 8192: the smallest image refused

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))

    packer = zlib.compressobj()
    row = bytes(side + 1)  # filter byte, then black (free) pixels
    data = b"".join(packer.compress(row) for _ in range(side)) + packer.flush()
    path = tmp_path / "huge.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", data) + chunk(b"IEND", b""))
    assert_one_line_error(path, f"an image of {side} x {side} is larger than a map may be")
