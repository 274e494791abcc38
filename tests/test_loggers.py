"""The lab loggers (logger=wandb, logger=mlflow) receive a run's scalars and its
configuration, need no network, and a resumed run continues the same tracked run."""

import csv
import io
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from ccrl.env.video import gif_frames
from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import ConfigError, load_config
from ccrl.training.loggers import flat_config
from ccrl.training.loop import train

TINY = [
    "env.num_envs_per_map=1", "train.rollout_steps=8", "eval.every=8", "eval.episodes=1",
    "env.max_episode_steps=10", "algorithm.learner.epochs=1",
    "algorithm.learner.minibatches=1", "algorithm.learner.compile=false",
    "progress=false", "maps.train=[tiny/box]",
]


def _train(run_dir, *overrides):
    return train(load_config([*TINY, *overrides]), run_dir)


def _explore_rates(run_dir):
    with open(run_dir / "metrics.csv", newline="") as file:
        return [(int(row["vector_step"]), float(row["explore_rate"]))
                for row in csv.DictReader(file)]


def test_the_configuration_is_flattened_to_dotted_keys():
    flat = flat_config({"optim": {"lr": 3e-4}, "maps": {"train": ["a", "b"]}, "seed": 1})
    assert flat == {"optim.lr": 3e-4, "maps.train": "['a', 'b']", "seed": 1}


def _offline_wandb(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    for name, value in {"WANDB_MODE": "offline", "WANDB_SILENT": "true",
                        "WANDB_CONFIG_DIR": tmp_path / "config",
                        "WANDB_CACHE_DIR": tmp_path / "cache",
                        "WANDB_DATA_DIR": tmp_path / "data",
                        # A busy CI machine starts W&B's service slowly: wait, do not fail.
                        "WANDB_INIT_TIMEOUT": 600, "WANDB__SERVICE_WAIT": 600}.items():
        monkeypatch.setenv(name, str(value))


@pytest.mark.slow
def test_wandb_offline_logs_every_evaluation_and_a_resumed_run_keeps_its_wandb_id(
        tmp_path, monkeypatch):
    _offline_wandb(tmp_path, monkeypatch)
    run_dir = tmp_path / "run"
    _train(run_dir, "logger=wandb", "train.max_steps=16")
    _train(run_dir, "logger=wandb", "train.max_steps=24", f"resume={run_dir}")

    run_id = (run_dir / "logs" / "wandb_run_id").read_text().strip()
    segments = sorted((run_dir / "logs" / "wandb").glob("offline-run-*"))
    assert len(segments) == 2  # one per process, both the same W&B run
    # W&B names a segment by the second it started and the run's id, adding "-1" when the
    # resumed run starts within the same second as the first.
    assert all(re.fullmatch(rf"offline-run-\d{{8}}_\d{{6}}-{run_id}(-\d+)?", segment.name)
               for segment in segments), [segment.name for segment in segments]
    # W&B keeps no reader for offline runs; its records hold each value as JSON text.
    logged = b"".join((segment / f"run-{run_id}.wandb").read_bytes() for segment in segments)
    for _, rate in _explore_rates(run_dir):
        assert repr(float(np.float32(rate))).encode() in logged
    assert b"optim.lr" in logged  # the configuration, once


@pytest.mark.slow
def test_mlflow_logs_every_evaluation_into_one_local_run_across_a_resume(tmp_path, monkeypatch):
    mlflow = pytest.importorskip("mlflow")
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    run_dir = tmp_path / "run"
    _train(run_dir, "logger=mlflow", "train.max_steps=16", "optim.lr=0.0005")
    _train(run_dir, "logger=mlflow", "train.max_steps=24", f"resume={run_dir}")

    client = mlflow.MlflowClient(f"sqlite:///{run_dir / 'logs' / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("ccrl").experiment_id])
    assert [run.info.run_name for run in runs] == ["run"]  # resumed into the same run
    history = client.get_metric_history(runs[0].info.run_id, "eval/L1_explore_rate")
    logged = sorted((metric.step, metric.value) for metric in history)
    expected = _explore_rates(run_dir)
    assert [step for step, _ in logged] == [step for step, _ in expected] == [8, 16, 24]
    assert [rate for _, rate in logged] == pytest.approx([rate for _, rate in expected])
    assert float(runs[0].data.params["optim.lr"]) == 0.0005


def test_a_lab_logger_without_its_package_is_a_one_line_error(monkeypatch):
    import importlib.util

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *args: None if name == "wandb" else real_find_spec(name, *args))
    with pytest.raises(ConfigError, match=r"logger=wandb needs the wandb package: "
                                          r"pip install 'ccrl\[wandb\]'"):
        load_config(["logger=wandb"])


@pytest.mark.slow
def test_eval_video_writes_each_evaluations_episode_as_a_gif_and_changes_no_result(tmp_path):
    plain, filmed = tmp_path / "plain", tmp_path / "filmed"
    _train(plain, "train.max_steps=16")
    _train(filmed, "train.max_steps=16", "eval.video=true")
    assert (plain / "metrics.csv").read_text() == (filmed / "metrics.csv").read_text()
    weights = [load_checkpoint(run / "checkpoints" / "last.pt")["agent"] for run in (plain, filmed)]
    assert all(torch.equal(weights[0][name], weights[1][name]) for name in weights[0])
    assert not list((plain / "logs").glob("**/*.gif"))
    with open(filmed / "metrics.csv", newline="") as file:
        steps = {int(row["vector_step"]): float(row["episode_steps"])
                 for row in csv.DictReader(file)}
    gifs = sorted((filmed / "logs" / "videos").iterdir())
    assert [gif.name for gif in gifs] == ["eval_L1_16.gif", "eval_L1_8.gif"]
    for step, length in steps.items():  # eval.episodes=1: the mean is the filmed episode
        assert len(gif_frames(filmed / "logs" / "videos" / f"eval_L1_{step}.gif")) == length + 1


@pytest.mark.slow
def test_eval_video_goes_to_mlflow_as_artifacts(tmp_path, monkeypatch):
    mlflow = pytest.importorskip("mlflow")
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    run_dir = tmp_path / "run"
    _train(run_dir, "logger=mlflow", "train.max_steps=16", "eval.video=true")
    client = mlflow.MlflowClient(f"sqlite:///{run_dir / 'logs' / 'mlflow.db'}")
    run, = client.search_runs([client.get_experiment_by_name("ccrl").experiment_id])
    artifacts = client.list_artifacts(run.info.run_id, "videos")
    logged = sorted(Path(item.path).name for item in artifacts)
    assert logged == ["eval_L1_16.gif", "eval_L1_8.gif"]


@pytest.mark.slow
def test_eval_video_goes_to_wandb_as_videos(tmp_path, monkeypatch):
    _offline_wandb(tmp_path, monkeypatch)
    run_dir = tmp_path / "run"
    _train(run_dir, "logger=wandb", "train.max_steps=16", "eval.video=true")
    segment, = (run_dir / "logs" / "wandb").glob("offline-run-*")
    assert len(list((segment / "files" / "media" / "videos").glob("**/*.gif"))) == 2


@pytest.mark.slow  # W&B may start its service process
def test_wandb_without_an_api_key_is_a_one_line_error(tmp_path, monkeypatch):
    wandb = pytest.importorskip("wandb")
    from ccrl.training.config import Logger
    from ccrl.training.loggers import make_logger

    wandb.teardown()  # forget the settings an earlier run of this process set up (offline)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_MODE", "online")
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc, no wandb settings
    monkeypatch.setenv("WANDB_CONFIG_DIR", str(tmp_path / "wandb_config"))
    monkeypatch.setattr("sys.stdin", io.StringIO())  # no terminal to prompt on
    with pytest.raises(ConfigError) as error:
        make_logger(Logger.wandb, tmp_path / "run", {}, None)
    message = str(error.value)
    assert "\n" not in message and message.startswith("logger=wandb: ")
    assert "WANDB_MODE=offline" in message
