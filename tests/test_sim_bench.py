"""ccrl-bench sim: a team is timed beside the one-robot env of the same map and copies, and
its figures say so; a team size below one is refused before anything runs."""

import json

import pytest

from ccrl.cli.bench import main


def _last_json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("transforms", [[], ["--no-transforms"]])
def test_a_team_is_timed_against_the_one_robot_env(capsys, transforms):
    assert main(["sim", "--map", "tiny/box", "--num-envs", "4", "--steps", "20", "--rounds",
                 "2", "--num-robots", "2", "--baseline", "none", *transforms]) == 0
    result = _last_json(capsys)
    assert result["num_robots"] == 2
    assert result["robot_steps_per_s"] == pytest.approx(2 * result["env_steps_per_s"])
    ratio = result["robot_steps_per_s"] / result["one_robot_env_steps_per_s"]
    assert result["robot_steps_vs_one_robot"] == pytest.approx(ratio)


def test_one_robot_reports_no_team_figures(capsys):
    assert main(["sim", "--map", "tiny/box", "--num-envs", "4", "--steps", "20", "--rounds",
                 "2", "--baseline", "none"]) == 0
    result = _last_json(capsys)
    assert result["num_robots"] == 1
    assert "robot_steps_vs_one_robot" not in result


def test_a_team_size_below_one_is_refused(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["sim", "--num-robots", "0"])
    assert caught.value.code == 2
    assert "--num-robots must be >= 1" in capsys.readouterr().err
