"""Behaviour of the ccrl-map command line: check, show, list."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from ccrl.cli.map import main
from ccrl.env.maps import bundled_map_names

BOX_TEXT = "#" * 10 + "\n" + ("#" + "." * 8 + "#\n") * 8 + "#" * 10 + "\n"


def test_check_reports_each_good_map_and_exits_0(capsys):
    assert main(["check", "train/l1_loop", "tiny/box"]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines() == ["ok train/l1_loop (20x20 inside, 384 cells)", "ok tiny/box (8x8 inside, 100 cells)"]
    assert err == ""


def test_check_reports_every_bad_map_on_one_stderr_line_and_exits_1(tmp_path, capsys):
    (tmp_path / "typo.txt").write_text("#####\n#.x.#\n#####\n")
    (tmp_path / "plan.bmp").write_text("")
    assert main(["check", str(tmp_path / "typo.txt"), "tiny/box", str(tmp_path / "plan.bmp")]) == 1
    out, err = capsys.readouterr()
    assert out.splitlines() == ["ok tiny/box (8x8 inside, 100 cells)"]
    lines = err.splitlines()
    assert len(lines) == 2
    assert "typo.txt" in lines[0] and "row 2, column 3" in lines[0]
    assert "plan.bmp" in lines[1] and "unsupported" in lines[1]


def test_check_obstacles_option_sets_the_room_needed(capsys):
    assert main(["check", "tiny/corridor", "--obstacles", "5"]) == 1
    assert "too small for 5 random obstacles" in capsys.readouterr().err
    assert main(["check", "tiny/corridor", "--obstacles", "0"]) == 0


def test_check_with_a_yaml_for_the_image(tmp_path, capsys):
    pixels = np.full((10, 10), 0, dtype=np.uint8)  # ROS: black occupied ...
    pixels[1:-1, 1:-1] = 254  # ... white free
    Image.fromarray(pixels).save(tmp_path / "scan.png")
    (tmp_path / "thresholds.yaml").write_text("negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    assert main(["check", str(tmp_path / "scan.png"), "--yaml", str(tmp_path / "thresholds.yaml")]) == 0
    assert "(8x8 inside, 100 cells)" in capsys.readouterr().out


def test_yaml_with_several_maps_is_a_usage_error():
    with pytest.raises(SystemExit) as caught:
        main(["check", "tiny/box", "tiny/corridor", "--yaml", "a.yaml"])
    assert caught.value.code == 2


@pytest.mark.slow
def test_a_bad_map_from_the_shell_prints_no_traceback(tmp_path):
    (tmp_path / "open.txt").write_text("#####\n#...\n#####\n")
    result = subprocess.run(
        [sys.executable, "-m", "ccrl.cli.map", "check", str(tmp_path / "open.txt")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    assert len(result.stderr.splitlines()) == 1 and "open.txt" in result.stderr


def test_show_prints_the_map_as_text(tmp_path, capsys):
    (tmp_path / "box.txt").write_text("; a comment\n" + BOX_TEXT)
    assert main(["show", str(tmp_path / "box.txt")]) == 0
    assert capsys.readouterr().out == BOX_TEXT


def test_show_writes_a_png_in_the_papers_gray_levels(tmp_path):
    out = tmp_path / "box.png"
    assert main(["show", "tiny/box", "--png", str(out), "--scale", "3"]) == 0
    with Image.open(out) as image:
        pixels = np.asarray(image.convert("L"))
    assert pixels.shape == (30, 30)  # 10x10 cells (walls included, padding left out), 3 px each
    assert (pixels[:3, :3] == 0).all()  # wall: black
    assert (pixels[3:27, 3:27] == 255).all()  # free: white


def test_show_marks_outside_cells_gray(tmp_path):
    out = tmp_path / "irregular.png"
    assert main(["show", "test/t5_irregular", "--png", str(out), "--scale", "1"]) == 0
    with Image.open(out) as image:
        assert image.getpixel((0, 0)) == 128


def test_show_of_a_bad_map_exits_1(tmp_path, capsys):
    assert main(["show", str(tmp_path / "absent.txt")]) == 1
    assert "no such map file" in capsys.readouterr().err


def test_list_prints_the_bundled_names(capsys):
    assert main(["list"]) == 0
    assert capsys.readouterr().out.splitlines() == bundled_map_names()
