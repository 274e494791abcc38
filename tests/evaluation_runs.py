"""A training run directory as ``ccrl-train`` leaves it and a small evaluation config,
shared by the tests of ``ccrl-evaluate``'s modules."""

import sys

import pytest
import yaml

from ccrl.agent.models import make_agent
from ccrl.cli.evaluate import main
from ccrl.experiments.evaluation_config import (
    EpisodesConfig,
    EvalMapsConfig,
    EvaluateConfig,
)
from ccrl.training.checkpoint import save_checkpoint

TINY = EpisodesConfig(episodes=4, max_steps=25)


def make_run(root, algorithm="ccppo", seed=1, agent=None, model=None, env=None):
    """A training run directory as ccrl-train leaves it, with an untrained agent."""
    run_dir = root / f"{algorithm}_seed{seed}"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "config.yaml").write_text(
        yaml.safe_dump({"algorithm": {"name": algorithm}, "seed": seed}))
    (run_dir / "metrics.csv").write_text("vector_step,stage,level,level_transitions,explore_rate\n")
    config = {"algorithm": {"name": algorithm}, "seed": seed}
    if model:
        config["model"] = model
    if env:
        config["env"] = env
    save_checkpoint(run_dir / "checkpoints" / "last.pt",
                    {"agent": (agent or make_agent()).state_dict(), "config": config})
    return run_dir


def config(**overrides) -> EvaluateConfig:
    """A small evaluation on ``tiny/box`` (:data:`TINY` episodes), ``overrides`` set."""
    base = EvaluateConfig(maps=EvalMapsConfig(test=["tiny/box"]), eval=TINY)
    for key, value in overrides.items():
        setattr(base, key, value)
    return base


def one_line(error) -> str:
    """The message of a ``pytest.raises`` error, which must be one line."""
    message = str(error.value)
    assert "\n" not in message
    return message


def refused_command(tmp_path, monkeypatch, capsys, checkpoint) -> str:
    """The error text of ``ccrl-evaluate checkpoint=...``, which must exit 2."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["ccrl-evaluate", f"checkpoint={checkpoint}",
                                      f"hydra.run.dir={tmp_path / 'run'}"])
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code == 2
    return capsys.readouterr().err
