"""Behaviour of ccrl.env.maps.formats: each file format read (text, PNG/PGM with and without a
ROS yaml, yaml, npy), the text writer, and the one-line errors of a malformed file."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from test_maps import assert_one_line_error, room, unpadded, write

from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN, load_map, map_to_text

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


def test_map_to_text_loads_back_to_the_same_map(tmp_path):
    original = load_map("test/t5_irregular")
    copy = load_map(write(tmp_path, "copy.txt", map_to_text(original.grid)))
    np.testing.assert_array_equal(copy.grid, original.grid)


# ---- bad inputs: one-line MapError naming the file (and the cell where it applies) ----------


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


def test_yaml_naming_another_image(tmp_path):
    Image.fromarray(ros_image(room(8, 8), negate=0)).save(tmp_path / "floor.png")
    write(tmp_path, "floor.yaml", ros_yaml("other.png", 0))
    assert_one_line_error(tmp_path / "floor.png", "names image 'other.png'")


def test_yaml_with_missing_thresholds(tmp_path):
    Image.fromarray(ros_image(room(8, 8), negate=0)).save(tmp_path / "floor.png")
    write(tmp_path, "floor.yaml", "image: floor.png\nnegate: 0\n")
    assert_one_line_error(tmp_path / "floor.png", "missing occupied_thresh, free_thresh")


def test_a_decompression_bomb_is_a_one_line_error(tmp_path, monkeypatch):
    from PIL import Image

    Image.fromarray(room(8, 8)).save(tmp_path / "room.png")
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 10)  # PIL's own limit, as a 20000 x 20000 image meets it
    assert_one_line_error(tmp_path / "room.png", "cannot read image: .*decompression bomb")
