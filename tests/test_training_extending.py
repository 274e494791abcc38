"""Extending training without editing ccrl: a schedule in a file of one's own, named by
its ``_target_``, and an algorithm file of one's own that sets more than its schedule."""

import csv
import os
import subprocess
import sys
import textwrap

import pytest

from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import ConfigError, load_config
from ccrl.training.curriculum import Cumulative, make_schedule
from ccrl.training.loop import train

TOY_SCHEDULE = '''
from ccrl.training.curriculum import Stage


class ReverseSchedule:
    """Hardest level first, one level per stage; each stage evaluates the levels met."""

    def __call__(self, num_levels, copies):
        order = list(reversed(range(num_levels)))
        return tuple(Stage((level,), copies, (level,), tuple(order[:i + 1]))
                     for i, level in enumerate(order))


def out_of_range(num_levels, copies):
    return (Stage((num_levels,), copies, (num_levels,), (num_levels,)),)
'''

#: A variant: PPO without DrAC and with another learning rate, in one file.
VARIANT = '''
# @package _global_
algorithm:
  name: ppo_no_drac
  schedule:
    _target_: ccrl.training.curriculum.NoCurriculum
  learner:
    drac_coeff: 0.0
optim:
  lr: 0.001
'''

#: As in tests/test_train.py: a few seconds per run on three tiny levels.
TINY = [
    "maps.train=[tiny/box,tiny/corridor,tiny/box]", "env.num_envs_per_map=1",
    "train.rollout_steps=8", "eval.every=8", "eval.episodes=1", "env.max_episode_steps=10",
    "algorithm.learner.epochs=1", "algorithm.learner.minibatches=1",
    "algorithm.learner.compile=false", "progress=false",
    "logger=none", "train.max_steps=24", "curriculum.threshold=0",
]


@pytest.fixture
def toy_module(tmp_path, monkeypatch):
    """``toy_schedule``, importable from ``tmp_path`` for this test only."""
    (tmp_path / "toy_schedule.py").write_text(TOY_SCHEDULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "toy_schedule", raising=False)
    return tmp_path


@pytest.fixture
def conf_dir(tmp_path):
    """A config directory of one's own with the algorithm file ``ppo_no_drac``."""
    (tmp_path / "conf" / "algorithm").mkdir(parents=True)
    (tmp_path / "conf" / "algorithm" / "ppo_no_drac.yaml").write_text(textwrap.dedent(VARIANT))
    return tmp_path / "conf"


def _trained_levels(run_dir):
    """Per stage (1-based), the levels (1-based) whose transition counters grew in it."""
    with open(run_dir / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    trained, before = {}, {}
    for row in rows:
        level, count = int(row["level"]), int(row["level_transitions"])
        if count > before.get(level, 0):
            trained.setdefault(int(row["stage"]), []).append(level)
        before[level] = count
    return trained


def test_a_schedule_in_a_new_file_is_named_by_its_target(toy_module):
    config = load_config(["algorithm.schedule._target_=toy_schedule.ReverseSchedule"])
    assert type(make_schedule(config.algorithm.schedule)).__name__ == "ReverseSchedule"


def test_a_schedule_whose_stages_cannot_run_fails_before_any_work(toy_module):
    with pytest.raises(ConfigError, match="algorithm.schedule: stage 1 of .* levels in 0..4"):
        load_config(["algorithm.schedule._target_=toy_schedule.out_of_range",
                     "+algorithm.schedule._partial_=true"])


@pytest.mark.slow
def test_training_follows_a_schedule_from_a_new_file(toy_module, tmp_path):
    summary = train(load_config([
        *TINY, "algorithm.name=reverse",
        "algorithm.schedule._target_=toy_schedule.ReverseSchedule",
    ]), tmp_path / "run")
    # Stage 1 trains level 3 alone, stage 2 level 2, stage 3 level 1.
    assert _trained_levels(tmp_path / "run") == {1: [3], 2: [2], 3: [1]}
    assert summary["stage"] == 3 and summary["level_transitions"] == [8, 8, 8]


def test_an_algorithm_file_may_set_any_key_and_the_command_line_wins(conf_dir):
    searchpath = f"hydra.searchpath=[file://{conf_dir}]"
    config = load_config([searchpath, "algorithm=ppo_no_drac"])
    assert config.algorithm.name == "ppo_no_drac"
    assert (config.algorithm.learner["drac_coeff"], config.optim.lr) == (0.0, 0.001)
    # the rest as before
    assert config.algorithm.learner["gamma"] == load_config().algorithm.learner["gamma"]
    config = load_config([searchpath, "algorithm=ppo_no_drac", "algorithm.learner.drac_coeff=0.2",
                          "preset=paper"])
    assert config.algorithm.learner["drac_coeff"] == 0.2
    assert config.env.agent_mark.name == "paper"
    assert make_schedule(load_config([searchpath]).algorithm.schedule) == Cumulative()


def _ccrl_train(*args, cwd, pythonpath=None):
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join([str(pythonpath), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "ccrl.cli.train", *args],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


@pytest.mark.slow
def test_cfg_job_shows_what_an_algorithm_file_sets(conf_dir, tmp_path):
    result = _ccrl_train(f"hydra.searchpath=[file://{conf_dir}]", "algorithm=ppo_no_drac",
                         "--cfg", "job", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "  name: ppo_no_drac\n" in result.stdout and "  drac_coeff: 0.0\n" in result.stdout


@pytest.mark.slow
def test_ccrl_train_runs_a_schedule_from_a_new_file_on_pythonpath(toy_module, tmp_path):
    run_dir = tmp_path / "cli_run"
    result = _ccrl_train(*TINY, "algorithm.schedule._target_=toy_schedule.ReverseSchedule",
                         f"hydra.run.dir={run_dir}", cwd=tmp_path, pythonpath=toy_module)
    assert result.returncode == 0, result.stderr[-2000:]
    assert _trained_levels(run_dir) == {1: [3], 2: [2], 3: [1]}


#: A sensor of one's own: the exact lidar that reads every beam 10 % short, counting scans.
SHORT_LIDAR = '''
from ccrl.env.lidar import ExactLidar

SCANS = []


class ShortLidar(ExactLidar):
    def observe(self, readings, generator):
        SCANS.append(readings.shape[0])
        return readings * 0.9
'''


@pytest.mark.slow
def test_training_senses_with_a_lidar_from_a_new_file_named_in_the_config(tmp_path, monkeypatch):
    (tmp_path / "short_lidar.py").write_text(SHORT_LIDAR)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "short_lidar", raising=False)
    config = load_config([*TINY, "env.lidar.model=short_lidar:ShortLidar",
                          "env.lidar.num_beams=9"])
    run_dir = tmp_path / "run"
    train(config, run_dir)
    import short_lidar

    assert short_lidar.SCANS  # every scan of training and evaluation went through it
    state = load_checkpoint(run_dir)
    assert state["config"]["env"]["lidar"]["model"] == "short_lidar:ShortLidar"
    # The network was sized from the env: 9 beams + heading.
    assert state["agent"]["module.0.module.sensor_encoder.net.0.weight"].shape[-1] == 10


def test_a_lidar_model_that_cannot_be_imported_is_a_config_error_naming_the_key():
    with pytest.raises(ConfigError, match=r"env\.lidar\.model: .*no_such_module") as error:
        load_config([*TINY, "env.lidar.model=no_such_module:Lidar"])
    assert "\n" not in str(error.value)
