"""The noise study (``ccrl.experiments.noise`` and ``python -m ccrl.cli.noise``): lidar
range noise, dropout and odometry slip, one at a time."""

import csv

import pytest

from ccrl.cli.noise import main
from ccrl.env.lidar import LidarConfig
from ccrl.experiments.evaluation_config import EpisodesConfig, PolicyKind
from ccrl.experiments.noise import (
    NoiseSetting,
    noise_study,
    one_at_a_time,
    with_noise,
    write_study,
)
from ccrl.experiments.subjects import baseline

TINY = EpisodesConfig(episodes=3, max_steps=40)


def test_settings_vary_one_kind_of_noise_at_a_time_from_the_noiseless_sensor():
    assert one_at_a_time((0.0, 0.1), (0.0, 0.2, 0.5), (0.0, 0.05)) == [
        NoiseSetting(), NoiseSetting(range_noise=0.1), NoiseSetting(dropout=0.2),
        NoiseSetting(dropout=0.5), NoiseSetting(odometry_slip=0.05)]
    with pytest.raises(ValueError, match=r"^lidar dropout must be a probability"):
        NoiseSetting(dropout=2.0)
    with pytest.raises(ValueError, match=r"^odometry_slip must be in \[0, 1\]"):
        NoiseSetting(odometry_slip=-0.5)


def test_a_subject_keeps_its_own_lidar_and_takes_only_the_noise():
    subject = baseline(PolicyKind.random)
    subject.sensing = subject.sensing.replace(lidar=LidarConfig("sampled"), agent_mark="paper")
    noisy = with_noise(subject, NoiseSetting(range_noise=0.05, dropout=0.1))
    assert noisy.sensing.lidar == LidarConfig("sampled", range_noise=0.05, dropout=0.1)
    assert noisy.sensing.agent_mark == "paper" and subject.sensing.lidar.range_noise == 0.0
    slipping = with_noise(subject, NoiseSetting(odometry_slip=0.1))
    assert slipping.sensing.odometry_slip == 0.1 and slipping.sensing.lidar.range_noise == 0.0


def test_the_frontier_control_is_untouched_by_noise_and_the_files_are_written(tmp_path):
    settings = [NoiseSetting(), NoiseSetting(range_noise=0.2), NoiseSetting(dropout=0.5)]
    rows = noise_study([baseline(PolicyKind.frontier), baseline(PolicyKind.random)],
                       ["tiny/box"], settings, TINY, seed=0)
    assert len(rows) == 6
    frontier = [row for row in rows if row["policy"] == "frontier"]
    # The frontier explorer plans on the known map, which the noise leaves alone.
    assert len({(row["explore_rate_mean"], row["path_length_mean"]) for row in frontier}) == 1
    csv_path, png_path = write_study(rows, tmp_path)
    written = list(csv.DictReader(csv_path.open()))
    assert [(row["policy"], float(row["range_noise"]), float(row["dropout"]))
            for row in written][:3] == [("frontier", 0.0, 0.0), ("frontier", 0.2, 0.0),
                                        ("frontier", 0.0, 0.5)]
    assert png_path.stat().st_size > 10_000


def test_odometry_slip_misleads_even_the_frontier_control():
    # Slip corrupts the map the planner reads: it collides where it believes a cell free.
    settings = [NoiseSetting(), NoiseSetting(odometry_slip=0.3)]
    rows = noise_study([baseline(PolicyKind.frontier)], ["paper/t3"], settings,
                       EpisodesConfig(episodes=8, max_steps=300), seed=0)
    exact, slipping = rows
    assert exact["odometry_slip"] == 0.0 and slipping["odometry_slip"] == 0.3
    assert exact["collision_rate"] == 0.0 and exact["explore_rate_mean"] > 0.95
    assert slipping["collision_rate"] > 0.5 and slipping["explore_rate_mean"] < 0.8


def test_the_command_writes_its_files_and_refuses_bad_levels_in_one_line(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["--frontier", "--maps", "tiny/box", "--range-noise", "0", "0.1", "--dropout",
                 "0", "--slip", "0", "0.1", "--episodes", "2", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "noise.csv").open()))
    assert [float(row["odometry_slip"]) for row in rows] == [0.0, 0.0, 0.1]
    assert {path.name for path in out.iterdir()} == {"noise.csv", "noise.png", "command.txt"}
    assert "--range-noise 0 0.1" in (out / "command.txt").read_text()
    assert main(["--frontier", "--dropout", "1.5", "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert error == "ccrl noise: error: lidar dropout must be a probability in [0, 1], got 1.5"
    assert main(["--out", str(out)]) == 2
