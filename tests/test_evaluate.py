"""``ccrl-evaluate``: a run's and a sweep's checkpoints evaluated into their directories
and ``out_dir``, the files, videos and the errors that stop the command before any episode."""

import csv
import json
import sys

import pytest
import torch
from evaluation_runs import TINY, config, make_run, one_line, refused_command

from ccrl.agent.models import make_agent
from ccrl.cli.evaluate import main
from ccrl.env.maps import MapError
from ccrl.env.video import gif_frames
from ccrl.experiments.evaluate import run
from ccrl.experiments.evaluation_config import (
    EpisodesConfig,
    EvalEnvConfig,
    EvalMapsConfig,
    PolicyKind,
    SensorOverrides,
)
from ccrl.training.checkpoint import CheckpointError
from ccrl.training.config import ConfigError


def test_evaluating_a_training_run_writes_into_the_run_directory(tmp_path, capsys):
    run_dir = make_run(tmp_path / "sweep")
    out = tmp_path / "hydra_out"
    results = run(config(checkpoint=str(run_dir)), out)
    assert [row["policy"] for row in results] == ["ccppo seed=1"]
    for directory in (run_dir, out):
        with (directory / "evaluation.csv").open() as file:
            rows = list(csv.DictReader(file))
        assert len(rows) == 1 and rows[0]["map"] == "tiny/box"
        for column in ("policy", "map", "explore_rate_mean", "explore_rate_std",
                       "steps_95_mean", "steps_95_std", "reached_95"):
            assert column in rows[0]
        summary = json.loads((directory / "evaluation.json").read_text())
        assert summary[0]["episodes"] == TINY.episodes
        with (directory / "evaluation_episodes.csv").open() as file:
            assert len(list(csv.DictReader(file))) == TINY.episodes
    assert "ccppo seed=1" in capsys.readouterr().out


def test_a_sweep_directory_evaluates_every_run(tmp_path):
    sweep = tmp_path / "sweep"
    for algorithm in ("ccppo", "ppo"):
        make_run(sweep, algorithm)
    results = run(config(checkpoint=str(sweep)), tmp_path / "out")
    assert sorted(row["policy"] for row in results) == ["ccppo seed=1", "ppo seed=1"]
    assert (sweep / "ppo_seed1" / "evaluation.csv").is_file()


def _files(directory):
    return {name: (directory / name).read_bytes()
            for name in ("evaluation.csv", "evaluation.json", "evaluation_episodes.csv")}


def test_a_run_keeps_its_evaluation_when_another_test_is_run_on_it(tmp_path, caplog):
    run_dir = make_run(tmp_path / "sweep")
    run(config(checkpoint=str(run_dir)), tmp_path / "first")
    kept = _files(run_dir)
    # Another episode seed is another test set: its rows go to its out_dir only.
    run(config(checkpoint=str(run_dir), seed=1), tmp_path / "second")
    assert _files(run_dir) == kept
    assert "left as it was" in caplog.text and str(run_dir) in caplog.text
    with (tmp_path / "second" / "evaluation.csv").open() as file:
        assert [row["eval_seed"] for row in csv.DictReader(file)] == ["1"]
    # The same test again replaces its own rows, as before.
    run(config(checkpoint=str(run_dir)), tmp_path / "third")
    with (run_dir / "evaluation_episodes.csv").open() as file:
        assert len(list(csv.DictReader(file))) == TINY.episodes


def test_an_out_dir_that_cannot_be_written_is_a_one_line_error_before_any_episode(tmp_path):
    (tmp_path / "taken").write_text("a file where the directory belongs\n")
    with pytest.raises(ConfigError) as error:
        run(config(policy=PolicyKind.frontier), tmp_path / "taken" / "out")
    assert one_line(error).startswith(f"out_dir: cannot write in {tmp_path / 'taken' / 'out'}")


def test_an_out_dir_holding_another_test_is_a_one_line_error_before_any_episode(tmp_path):
    out = tmp_path / "out"
    run(config(policy=PolicyKind.frontier), out)
    kept = _files(out)
    for other in ({"eval": EpisodesConfig(episodes=2, max_steps=25)},
                  {"env": EvalEnvConfig(lidar=SensorOverrides(range_noise=0.05))}):
        with pytest.raises(ConfigError, match="another test") as error:
            run(config(policy=PolicyKind.frontier, **other), out)
        message = str(error.value)
        assert "\n" not in message and message.startswith("out_dir:")
        assert str(out / "evaluation.csv") in message
        assert _files(out) == kept


def test_the_command_runs_a_baseline_and_writes_its_files(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [
        "ccrl-evaluate", "policy=frontier", "maps.test=[tiny/box]", "eval.episodes=2",
        "eval.max_steps=30", f"hydra.run.dir={tmp_path / 'run'}"])
    main()
    assert (tmp_path / "run" / "evaluation.csv").is_file()
    assert "frontier" in capsys.readouterr().out


def test_video_writes_the_first_episodes_of_each_map_as_gifs_beside_unchanged_results(
        tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    common = ["ccrl-evaluate", "policy=random", "maps.test=[tiny/box,tiny/corridor]",
              "eval.episodes=3", "eval.max_steps=15"]
    for name, extra in (("plain", []), ("videos", ["video=2"])):
        monkeypatch.setattr(sys, "argv", [*common, *extra, f"hydra.run.dir={tmp_path / name}"])
        main()
    plain, videos = tmp_path / "plain", tmp_path / "videos"
    assert (plain / "evaluation_episodes.csv").read_text() == \
        (videos / "evaluation_episodes.csv").read_text()
    assert not (plain / "videos").exists()
    gifs = sorted(path.name for path in (videos / "videos").iterdir())
    assert gifs == [f"random__tiny_{name}__{episode}.gif"
                    for name in ("box", "corridor") for episode in (0, 1)]
    with (videos / "evaluation_episodes.csv").open() as file:
        for row in csv.DictReader(file):
            name = f"random__{row['map'].replace('/', '_')}__{row['episode']}.gif"
            path = videos / "videos" / name
            if int(row["episode"]) < 2:
                assert len(gif_frames(path)) == int(float(row["length"])) + 1


def test_the_command_reports_a_missing_checkpoint_in_one_line(tmp_path, monkeypatch, capsys):
    error = refused_command(tmp_path, monkeypatch, capsys, tmp_path / "x.pt")
    assert error.count("\n") == 1 and str(tmp_path / "x.pt") in error


def test_a_checkpoint_with_nan_weights_is_refused_with_one_line(tmp_path):
    agent = make_agent()
    with torch.no_grad():
        next(agent.parameters()).fill_(float("nan"))
    run_dir = make_run(tmp_path, agent=agent)
    for greedy in (False, True):
        with pytest.raises(CheckpointError, match="NaN or inf") as error:
            run(config(checkpoint=str(run_dir),
                       eval=EpisodesConfig(episodes=2, max_steps=5, greedy=greedy)), tmp_path)
        assert "\n" not in str(error.value)
    assert not (tmp_path / "evaluation.csv").exists()


def test_a_bad_map_anywhere_in_the_list_fails_before_any_evaluation(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("###\n#x#\n###\n")
    with pytest.raises(MapError, match="bad.txt"):
        run(config(policy=PolicyKind.random,
                   maps=EvalMapsConfig(test=["tiny/box", "tiny/corridor", str(bad)])), tmp_path)
    assert not (tmp_path / "evaluation.csv").exists()


def test_a_released_network_writes_rows_labelled_published_beside_a_run_of_the_same_seed(
        tmp_path, capsys):
    out = tmp_path / "out"
    tiny = EpisodesConfig(episodes=1, max_steps=25)
    run(config(checkpoint=str(make_run(tmp_path, "ccppo", seed=1)), eval=tiny), out)
    run(config(checkpoint="paper:ccppo:1", eval=tiny), out)
    with (out / "evaluation.csv").open() as file:
        rows = {row["algorithm"]: row for row in csv.DictReader(file)}
    assert set(rows) == {"ccppo", "CCPPO (published)"}
    published = rows["CCPPO (published)"]
    assert (published["policy"], published["seed"], published["checkpoint"], published["map"]) \
        == ("CCPPO (published) seed=1", "1", "paper:ccppo:1", "tiny/box")
    with (out / "evaluation_episodes.csv").open() as file:
        episodes = [row for row in csv.DictReader(file) if row["algorithm"] == "CCPPO (published)"]
    assert len(episodes) == 1 and episodes[0]["policy"] == "CCPPO (published) seed=1"
    assert "CCPPO (published) seed=1" in capsys.readouterr().out
