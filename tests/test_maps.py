"""Behaviour of ccrl.env.maps: formats, validation errors, padding and the bundled maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ccrl.env.buildings import BuildingSpec, generate_building
from ccrl.env.maps import (
    DEFAULT_PADDING,
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    MapError,
    bundled_map_names,
    check_room,
    inner_shape,
    load_map,
    load_maps,
    map_from_array,
    map_to_text,
    obstacle_candidates,
)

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


OPEN_ROOM_TEXT = "#" * 10 + "\n" + ("#" + "." * 8 + "#\n") * 8 + "#" * 10 + "\n"


# ---- good inputs ---------------------------------------------------------------------------


def test_text_map_reads_walls_free_and_outside_and_skips_comments(tmp_path):
    text = "; a comment\n" + "   ?\n" + OPEN_ROOM_TEXT + "\n\n"
    grid_map = load_map(write(tmp_path, "office.txt", text))
    assert grid_map.name == "office"
    assert grid_map.source.endswith("office.txt")
    np.testing.assert_array_equal(unpadded(grid_map), room(8, 8))


def test_text_rows_shortened_by_dropped_trailing_spaces_are_completed_as_outside(tmp_path):
    # The top row ends early where the rest is outside: allowed, nothing leaks.
    text = "####\n#..#####\n#......#\n#......#\n########\n"
    cells = unpadded(load_map(write(tmp_path, "notch.txt", text), num_obstacles=0))
    assert cells[0].tolist() == [OCCUPIED] * 4 + [UNKNOWN] * 4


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


@pytest.mark.parametrize("name", TRAIN + TEST + TINY)
def test_every_free_cell_has_a_full_24x24_crop_inside_the_padded_grid(name):
    grid = load_map(name).grid
    height, width = grid.shape
    rows, cols = np.nonzero(grid == FREE)
    assert rows.min() - 12 >= 0 and rows.max() + 12 <= height
    assert cols.min() - 12 >= 0 and cols.max() + 12 <= width


def test_grid_is_a_read_only_c_contiguous_uint8_array():
    grid = load_map("tiny/box").grid
    assert grid.dtype == np.uint8 and grid.ndim == 2
    assert grid.flags.c_contiguous
    assert not grid.flags.writeable
    with pytest.raises(ValueError):
        grid[0, 0] = FREE


def test_npy_round_trip_gives_the_same_grid(tmp_path):
    original = load_map("train/l3_rooms")
    np.save(tmp_path / "rooms.npy", original.grid)
    loaded = load_map(tmp_path / "rooms.npy")
    np.testing.assert_array_equal(loaded.grid, original.grid)
    assert loaded.num_cells == original.num_cells


def test_png_without_yaml_uses_the_cell_values_directly(tmp_path):
    cells = room(8, 8)
    cells[4, 4] = OCCUPIED
    Image.fromarray(cells).save(tmp_path / "plain.png")
    np.testing.assert_array_equal(unpadded(load_map(tmp_path / "plain.png", num_obstacles=0)), cells)


def test_pgm_without_yaml_loads(tmp_path):
    Image.fromarray(room(8, 8)).save(tmp_path / "plain.pgm")
    np.testing.assert_array_equal(unpadded(load_map(tmp_path / "plain.pgm")), room(8, 8))


def ros_image(expected: np.ndarray, *, negate: int) -> np.ndarray:
    """Pixels as a ROS map_server image would hold them (white free, black occupied, 205 unknown)."""
    pixels = np.select([expected == FREE, expected == OCCUPIED], [254, 0], default=205).astype(np.uint8)
    return 255 - pixels if negate else pixels


def ros_yaml(image: str | None, negate: int) -> str:
    image_line = f"image: {image}\n" if image else ""
    return image_line + f"resolution: 0.05\norigin: [0, 0, 0]\nnegate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


@pytest.mark.parametrize("negate", [0, 1])
def test_png_with_a_ros_yaml_beside_it_is_classified_by_its_thresholds(tmp_path, negate):
    expected = np.full((12, 12), UNKNOWN, dtype=np.uint8)
    expected[1:11, 1:11] = room(8, 8)
    Image.fromarray(ros_image(expected, negate=negate)).save(tmp_path / "ros.png")
    write(tmp_path, "ros.yaml", ros_yaml("ros.png", negate))
    np.testing.assert_array_equal(unpadded(load_map(tmp_path / "ros.png")), room(8, 8))


def test_a_yaml_spec_loads_the_image_it_names_relative_to_itself(tmp_path):
    (tmp_path / "maps").mkdir()
    Image.fromarray(ros_image(room(8, 8), negate=0)).save(tmp_path / "maps" / "floor.png")
    yaml_file = write(tmp_path / "maps", "floor_plan.yaml", ros_yaml("floor.png", 0))
    grid_map = load_map(yaml_file)
    assert grid_map.name == "floor_plan"
    np.testing.assert_array_equal(unpadded(grid_map), room(8, 8))


def test_an_explicit_yaml_path_overrides_the_plain_pixel_convention(tmp_path):
    Image.fromarray(ros_image(room(8, 8), negate=1)).save(tmp_path / "floor.png")
    yaml_file = write(tmp_path, "settings.yaml", ros_yaml(None, 1))
    np.testing.assert_array_equal(unpadded(load_map(tmp_path / "floor.png", yaml_path=yaml_file)), room(8, 8))


def test_walls_that_no_beam_can_reach_become_unknown():
    cells = room(8, 10)
    cells[3:8, 3:8] = OCCUPIED  # a solid 5x5 block: its 3x3 core touches no free cell
    grid_map = map_from_array(cells, num_obstacles=0)
    core = unpadded(grid_map)[4:7, 4:7]
    assert (core == UNKNOWN).all()
    assert grid_map.num_cells == cells.size - 9


def test_map_to_text_loads_back_to_the_same_map(tmp_path):
    original = load_map("test/t5_irregular")
    copy = load_map(write(tmp_path, "copy.txt", map_to_text(original.grid)))
    np.testing.assert_array_equal(copy.grid, original.grid)


def test_a_grid_map_spec_is_returned_unchanged():
    grid_map = load_map("tiny/box")
    assert load_map(grid_map) is grid_map
    assert load_maps([grid_map, "tiny/corridor"])[0] is grid_map


def test_load_maps_refuses_a_lone_string():
    with pytest.raises(TypeError, match="load_map"):
        load_maps("tiny/box")


# ---- obstacle room -------------------------------------------------------------------------


def test_obstacle_candidates_are_free_cells_with_an_all_free_3x3():
    cells = room(4, 5)  # free rows 1-4, columns 1-5: candidates rows 2-3, columns 2-4 ...
    cells[2, 4] = OCCUPIED  # ... less those within one cell of this wall
    assert {tuple(cell) for cell in np.argwhere(obstacle_candidates(cells))} == {(2, 2), (3, 2)}


def test_obstacle_candidates_do_not_change_with_padding():
    cells = room(6, 7)
    padded = np.pad(cells, 12, constant_values=UNKNOWN)
    np.testing.assert_array_equal(obstacle_candidates(padded)[12:-12, 12:-12], obstacle_candidates(cells))
    assert np.count_nonzero(obstacle_candidates(padded)) == 4 * 5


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


# ---- bundled maps --------------------------------------------------------------------------


def test_bundled_names_list_the_train_test_tiny_paper_and_heldout_maps():
    assert bundled_map_names() == sorted(TEST + TINY + TRAIN + PAPER + HELDOUT)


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


# ---- bad inputs: one-line MapError naming the file (and the cell where it applies) ----------


def assert_one_line_error(spec, match: str, **kwargs) -> str:
    with pytest.raises(MapError, match=match) as caught:
        load_map(spec, **kwargs)
    message = str(caught.value)
    assert "\n" not in message
    return message


def test_missing_file(tmp_path):
    message = assert_one_line_error(tmp_path / "absent.txt", "no such map file")
    assert "absent.txt" in message


def test_unknown_name_lists_the_bundled_maps():
    assert_one_line_error("train/l9_nowhere", "no such map file or bundled map.*train/l1_loop")


def test_an_unknown_name_with_a_dot_in_it_is_no_such_map_not_a_file_suffix():
    message = assert_one_line_error("heldout/corridors-d0.8-s7-9999",
                                    "no such map file or bundled map.*heldout/corridors-d0.8")
    assert "suffix" not in message


def test_unknown_character_names_the_file_line_and_column(tmp_path):
    text = "; comment\n#####\n#...#\n#.x.#\n#...#\n#####\n"
    message = assert_one_line_error(write(tmp_path, "typo.txt", text), "unknown character 'x'")
    assert "typo.txt" in message and "row 4, column 3" in message


def test_unknown_pixel_value_names_the_pixel(tmp_path):
    cells = room(8, 8)
    cells[1, 2] = 7
    Image.fromarray(cells).save(tmp_path / "noisy.png")
    message = assert_one_line_error(tmp_path / "noisy.png", "pixel value 7")
    assert "noisy.png" in message and "row 2, column 3" in message


def test_ragged_row_that_opens_the_building(tmp_path):
    text = "######\n#....#\n#...\n#....#\n######\n"
    message = assert_one_line_error(write(tmp_path, "ragged.txt", text), "ragged rows", num_obstacles=0)
    assert "ragged.txt" in message and "row 3 has 4 characters" in message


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


def test_unsupported_suffix(tmp_path):
    path = write(tmp_path, "plan.bmp", "")
    message = assert_one_line_error(path, r"unsupported map file suffix '\.bmp'")
    assert ".txt" in message and ".png" in message and ".npy" in message


def test_yaml_naming_another_image(tmp_path):
    Image.fromarray(ros_image(room(8, 8), negate=0)).save(tmp_path / "floor.png")
    write(tmp_path, "floor.yaml", ros_yaml("other.png", 0))
    assert_one_line_error(tmp_path / "floor.png", "names image 'other.png'")


def test_yaml_with_missing_thresholds(tmp_path):
    Image.fromarray(ros_image(room(8, 8), negate=0)).save(tmp_path / "floor.png")
    write(tmp_path, "floor.yaml", "image: floor.png\nnegate: 0\n")
    assert_one_line_error(tmp_path / "floor.png", "missing occupied_thresh, free_thresh")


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


def test_a_decompression_bomb_is_a_one_line_error(tmp_path, monkeypatch):
    from PIL import Image

    Image.fromarray(room(8, 8)).save(tmp_path / "room.png")
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 10)  # PIL's own limit, as a 20000 x 20000 image meets it
    assert_one_line_error(tmp_path / "room.png", "cannot read image: .*decompression bomb")
