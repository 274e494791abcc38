"""``ccrl-demo``: a random walker explores a map through the env builder and saves a picture."""

import pytest
from PIL import Image

from ccrl.cli.demo import main


def test_the_demo_explores_and_saves_the_final_picture(tmp_path, capsys):
    out = tmp_path / "demo.png"
    assert main(["--map", "tiny/box", "--num-envs", "2", "--steps", "40", "--out", str(out)]) == 0
    assert Image.open(out).size[0] > 0
    assert "final exploration rates" in capsys.readouterr().out


def test_a_bad_map_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("###\n#x#\n###\n")
    with pytest.raises(SystemExit) as exit_:
        main(["--map", str(bad), "--out", str(tmp_path / "x.png")])
    assert exit_.value.code == 1
    error = capsys.readouterr().err.strip()
    assert "bad.txt" in error and "\n" not in error
