import importlib.util
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_module
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from ccrl.cli.train import check_command_line
from ccrl.env.settings import AgentMark
from ccrl.training.config import (
    MAX_JOB_SUFFIX,
    TRAIN_MAPS,
    ConfigError,
    Logger,
    config_keys,
    job_suffix,
    load_config,
    register_configs,
)
from ccrl.training.curriculum import Cumulative, NoCurriculum, Sequential, make_schedule


def test_defaults_are_the_papers():
    config = load_config()
    assert config.algorithm.name == "ccppo"
    assert make_schedule(config.algorithm.schedule) == Cumulative()
    assert config.maps.train == TRAIN_MAPS
    assert config.env.num_envs_per_map == 4
    assert (config.train.max_steps, config.train.rollout_steps) == (300_000, 256)
    assert (config.eval.every, config.eval.episodes) == (1000, 3)
    assert config.eval.success_threshold == 1.0
    assert (config.curriculum.window, config.curriculum.threshold) == (10, 0.95)
    learner = config.algorithm.learner
    assert learner["_target_"] == "ccrl.agent.ppo.PPODrAC"
    assert [learner[key] for key in ("epochs", "minibatches", "gamma", "lmbda", "clip_epsilon")
            ] == [10, 8, 0.995, 0.95, 0.2]
    assert [learner[key] for key in ("entropy_coeff", "critic_coeff", "max_grad_norm",
                                     "drac_coeff")] == [0.01, 1.0, 0.5, 0.1]
    assert (config.optim.lr, config.optim.eps, config.optim.weight_decay) == (3e-4, 1e-5, 1e-3)
    assert config.logger is Logger.csv
    assert config.model.channels == [8, 16] and config.model.hidden_size == 32


def test_paper_preset_selects_the_papers_maps_lidar_and_agent_mark():
    default, paper = load_config(), load_config(["preset=paper"])
    assert (default.env.lidar.model, default.env.agent_mark) == ("exact",
                                                               AgentMark.centre)
    assert (paper.env.lidar.model, paper.env.agent_mark) == ("sampled",
                                                           AgentMark.paper)
    assert paper.maps.train == [f"paper/{name}" for name in (
        "l1_loop", "l2_corridor", "l3_rooms", "l4_corner", "l5_combination")]
    # Everything else stays at the (paper's) defaults; the command line still wins.
    assert paper.algorithm.learner == default.algorithm.learner
    assert paper.train == default.train
    assert load_config(["preset=paper", "env.lidar.model=exact"]).env.lidar.model == "exact"
    assert paper.env.settings().lidar.model == "sampled"


@pytest.mark.parametrize("name, schedule", [
    ("ccppo", Cumulative()), ("cppo", Sequential()), ("ppo", NoCurriculum()),
])
def test_each_algorithm_file_selects_its_schedule(name, schedule):
    config = load_config([f"algorithm={name}"])
    assert config.algorithm.name == name and make_schedule(config.algorithm.schedule) == schedule
    # It sets nothing else: the variants differ by their schedule alone.
    assert config.algorithm.learner == load_config().algorithm.learner
    assert config.train == load_config().train


def test_a_schedule_is_chosen_by_its_target_on_the_command_line():
    config = load_config(["algorithm.schedule._target_=ccrl.training.curriculum.Sequential"])
    assert config.algorithm.name == "ccppo" and make_schedule(config.algorithm.schedule) == (
        Sequential())


def test_documented_keys_accept_overrides():
    config = load_config([
        "seed=11", "device=cpu", "maps.train=[tiny/box,tiny/corridor]",
        "env.num_envs_per_map=2", "train.max_steps=100", "train.rollout_steps=16",
        "eval.every=32", "eval.episodes=1", "curriculum.window=3", "curriculum.threshold=0.5",
        "logger=none",
    ])
    assert config.seed == 11 and config.maps.train == ["tiny/box", "tiny/corridor"]
    assert config.logger is Logger.none and config.curriculum.window == 3


@pytest.mark.parametrize("override, message", [
    ("model.map_encoder=nope", "model.map_encoder: unknown encoder 'nope'"),
    ("model.sensor_encoder=no_such_module:Encoder", "model.sensor_encoder: "),
    ("device=cuda:9", "device=cuda:9: this machine has"),
    ("device=banana", "device: "),
])
def test_values_that_cannot_work_here_are_one_line_errors(override, message):
    with pytest.raises(ConfigError) as error:
        load_config([override])
    assert str(error.value).startswith(message) and "\n" not in str(error.value)


def test_the_tensorboard_logger_needs_its_package():
    if importlib.util.find_spec("tensorboard") is not None:
        assert load_config(["logger=tensorboard"]).logger is Logger.tensorboard
        return
    with pytest.raises(ConfigError, match=r"logger=tensorboard needs .*ccrl\[tensorboard\]"):
        load_config(["logger=tensorboard"])


@pytest.mark.parametrize("override, key", [
    ("foo=1", "foo"),
    ("train.max_stepz=5", "train.max_stepz"),
    ("train.max_steps=abc", "train.max_steps"),
    ("logger=comet", "logger"),
    ("maps.test=[tiny/box]", "maps.test"),  # ccrl-evaluate's key: training never reads it
    ("algorithm=sac", "algorithm"),
])
def test_unknown_keys_and_wrong_types_fail_naming_the_key(override, key):
    with pytest.raises((HydraException, OmegaConfBaseException), match=key.replace(".", r"\.")):
        load_config([override])


@pytest.mark.parametrize("override, message", [
    ("train.max_steps=0", "train.max_steps must be >= 1, got 0"),
    ("env.num_envs_per_map=0", "env.num_envs_per_map must be >= 1"),
    ("eval.every=0", "eval.every must be >= 1"),
    ("eval.episodes=0", "eval.episodes must be >= 1"),
    ("curriculum.threshold=1.5", "curriculum.threshold must be <= 1.0"),
    ("curriculum.window=0", "curriculum.window must be >= 1"),
    ("algorithm.learner.clip_epsilon=0", "algorithm.learner.clip_epsilon must be > 0.0"),
    ("algorithm.learner.gamma=1.1", "algorithm.learner.gamma must be <= 1.0"),
    ("optim.lr=-1", "optim.lr must be > 0.0"),
    ("seed=-3", "seed must be >= 0"),
    ("maps.train=[]", "maps.train must name at least one map"),
    ("model.channels=[8]", "model.channels must be two positive widths"),
    ("algorithm.learner.minibatches=7", r"algorithm.learner.minibatches \(7\) must divide"),
    ("device=quantum", "device: "),
    ("algorithm.schedule=reverse", "algorithm.schedule: must be {_target_"),
    ("algorithm.schedule._target_=nowhere.Schedule",
     "algorithm.schedule: cannot build nowhere.Schedule: No module named 'nowhere'"),
])
def test_out_of_range_values_fail_naming_the_key(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config([override])


@pytest.mark.parametrize("override, message", [
    ("env.lidar.step_deg=0", "env.lidar.step_deg must be > 0.0, got 0.0"),
    ("env.lidar.step_deg=nan", "env.lidar.step_deg must be a finite number, got nan"),
    ("env.lidar.step_deg=400", "env.lidar.step_deg must be <= 360.0"),
    ("env.lidar.max_range=inf", "env.lidar.max_range must be a finite number, got inf"),
    ("env.lidar.max_range=1e6", "env.lidar.max_range must be <= 1000.0"),
    ("env.lidar.num_beams=1000000", "env.lidar.num_beams must be <= 360"),
    ("env.num_envs_per_map=100000", "env.num_envs_per_map must be <= 1024"),
    ("model.hidden_size=1000000000", "model.hidden_size must be <= 4096"),
    ("eval.episodes=1000000", "eval.episodes must be <= 1024"),
    ("seed=99999999999999999999", "seed must be <= 9223372036854775807"),
    ("maps.generator_seed=-1", "maps.generator_seed must be >= 0, got -1"),
    ("optim.lr=inf", "optim.lr must be a finite number, got inf"),
    ("algorithm.learner.max_grad_norm=nan",
     "algorithm.learner.max_grad_norm must be a finite number"),
])
def test_values_that_cannot_run_here_fail_naming_the_key(override, message):
    with pytest.raises(ConfigError) as error:
        load_config([override])
    assert str(error.value).startswith(message) and "\n" not in str(error.value)


@pytest.mark.parametrize("override, message", [
    ("foo=1", "foo: Key 'foo' not in 'Config'"),
    ("train.max_stepz=5", "train.max_stepz: Key 'max_stepz' not in 'TrainConfig'"),
    ("train.max_steps=abc", "train.max_steps: Value 'abc' of type 'str' could not be converted"),
    ("logger=comet", "logger: Invalid value 'comet', expected one of [csv, "),
    ("maps.buildings=bogus", "maps.buildings: Invalid value 'bogus', expected one of [pool, fresh]"),
    ("algorithm=sac", "algorithm: no option 'sac'; choose from ccppo, cppo, ppo"),
    ("preset=nope", "preset: no option 'nope'; choose from "),
])
def test_the_command_line_reports_a_bad_override_in_one_line_naming_the_key(
        tmp_path, override, message):
    with pytest.raises(ConfigError) as error:
        check_command_line([override, f"hydra.run.dir={tmp_path / 'run'}"])
    assert str(error.value).startswith(message) and "\n" not in str(error.value)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("sweep, message", [
    (["seed=1,2", "train.max_stepz=5"], "train.max_stepz: Key 'max_stepz' not in"),
    (["algorithm=ccppo,sac"], "algorithm: no option 'sac'; choose from ccppo, cppo, ppo"),
    (["seed=1,2", "logger=csv,comet"], "logger: Invalid value 'comet'"),
    (["seed=range(0,3)", "train.max_steps=5,0"], "train.max_steps must be >= 1, got 0"),
    (["algorithm=ppo,cppo", "seed=1,-2"], "seed must be >= 0, got -2"),
    (["maps.train=[tiny/box],[tiny/boxx]"], "maps.train: tiny/boxx: no such map"),
])
def test_a_sweep_that_one_job_could_not_start_is_refused_in_one_line(sweep, message):
    with pytest.raises(ConfigError) as error:
        check_command_line(["-m", "hydra/launcher=parallel", *sweep])
    assert str(error.value).startswith(message) and "\n" not in str(error.value)


def test_the_command_line_check_leaves_good_hydra_overrides_to_hydra(tmp_path):
    check_command_line(["hydra/launcher=parallel", "train.max_steps=5",
                        f"hydra.run.dir={tmp_path / 'run'}"])
    check_command_line(["hydra.run.dirr=x"])  # Hydra's own key: Hydra reports it in full
    check_command_line(["-m", "hydra/launcher=parallel", "seed=1,2", "algorithm=glob(*)",
                        "optim.lr=interval(0.0001,0.001)"])  # Hydra expands these
    check_command_line(["-m", "seed=1,11", "algorithm=ccppo,cppo,ppo", "preset=paper",
                        "resume=sweep/${algorithm.name}_seed${seed}"])
    check_command_line(["-m", "seed=1,2", "resume=${hydra:runtime.output_dir}"])


def test_resuming_a_run_directory_continues_in_it_unless_told_otherwise(tmp_path, monkeypatch):
    # Only where the run continues is asked here: the checkpoints are empty files, so the
    # protocol check that reads them is left out.
    monkeypatch.setattr("ccrl.cli.train.check_resume", lambda config, resume: None)
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").touch()
    assert f"hydra.run.dir='{run}'" in check_command_line([f"resume={run}"])
    assert f"hydra.run.dir='{run}'" in check_command_line([f"resume={run}/checkpoints/last.pt"])
    given = check_command_line([f"resume={run}", f"hydra.run.dir={tmp_path / 'copy'}"])
    assert [arg for arg in given if arg.startswith("hydra.run.dir=")] == [
        f"hydra.run.dir={tmp_path / 'copy'}"]
    (tmp_path / "loose.pt").touch()  # a checkpoint outside a run: a new run directory
    assert not any(arg.startswith("hydra.run.dir=")
                   for arg in check_command_line([f"resume={tmp_path / 'loose.pt'}"]))


def test_a_sweep_job_directory_names_its_swept_values_safely_and_briefly():
    basic = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"
    assert job_suffix("", basic) == ""  # a seed x algorithm sweep: ALGO_seedS
    suffix = job_suffix("maps.train=[tiny/box,tiny/corridor],optim.lr=0.001", basic)
    assert suffix == "_maps.train@tiny-box+tiny-corridor+optim.lr@0.001"
    # the directory is a value Hydra reads unquoted: checkpoint=SWEEP/JOB, resume=SWEEP/JOB
    parsed = OverridesParser.create().parse_override(f"checkpoint=SWEEP/ccppo_seed1{suffix}")
    assert parsed.value() == f"SWEEP/ccppo_seed1{suffix}"
    assert job_suffix("optim.lr=0.001", "hydra_plugins.hydra_optuna_sweeper.OptunaSweeper") == ""
    long_a, long_b = ("maps.train=[" + ",".join(["train/l1_loop"] * 9) + f"],seed={s}"
                      for s in "ab")
    assert len(job_suffix(long_a, basic)) <= MAX_JOB_SUFFIX + 1
    assert job_suffix(long_a, basic) != job_suffix(long_b, basic)


def _cli(*overrides, cwd):
    return subprocess.run(
        [sys.executable, "-m", "ccrl.cli.train", *overrides, "progress=false"],
        capture_output=True, text=True, cwd=cwd, timeout=120,
    )


@pytest.mark.slow
@pytest.mark.parametrize("override, line, absent", [
    ("train.max_steps=0", "train.max_steps must be >= 1, got 0", "run/metrics.csv"),
    ("train.max_stepz=5", "train.max_stepz: Key 'max_stepz' not in 'TrainConfig'", "run"),
])
def test_command_line_reports_a_bad_value_or_key_in_one_line_before_any_work(
        tmp_path, override, line, absent):
    result = _cli(override, f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [f"ccrl-train: error: {line}"]
    assert not (tmp_path / absent).exists()


@pytest.mark.slow
def test_command_line_reports_a_missing_checkpoint_naming_its_path(tmp_path):
    missing = tmp_path / "nowhere" / "last.pt"
    result = _cli(f"resume={missing}", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [f"ccrl-train: error: no checkpoint at {missing}"]


def test_every_key_has_a_one_line_description():
    keys = config_keys()
    assert len(keys) > 40 and len({key for key, _, _ in keys}) == len(keys)
    for key, text, _ in keys:
        assert text.strip() and "\n" not in text, f"{key} has no one-line description"
    assert ("algorithm.learner.gamma", "Discount factor", 0.995) in keys


def _help_keys(*overrides):
    """The key lines of ``--help`` (the resolved template of conf/ccrl_help.yaml)."""
    register_configs()
    with initialize_config_module("ccrl.conf", version_base=None):
        cfg = compose("config", overrides=list(overrides), return_hydra_config=True)
    return [line for line in cfg.hydra.help.template.splitlines() if line.startswith("  ")]


def test_help_lists_every_key_with_its_description_and_value():
    lines = _help_keys("algorithm=ppo", "algorithm.learner.gamma=0.9")
    keys = config_keys()
    assert len(lines) == len(keys)
    for line, (key, text, _) in zip(lines, keys):
        assert line.split()[0].startswith(f"{key}=") and line.endswith(text)
    assert "algorithm.learner.gamma=0.9" in lines[[key for key, _, _ in keys].index(
        "algorithm.learner.gamma")]
    assert any("algorithm.schedule={_target_:ccrl.training.curriculum.NoCurriculum}" in line
               for line in lines)


@pytest.mark.slow
def test_ccrl_train_help_shows_the_groups_and_the_keys(tmp_path):
    result = _cli("--help", "algorithm=ppo", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert "algorithm: ccppo, cppo, ppo" in lines
    assert any(line.split() == ["algorithm.learner.gamma=0.995", "Discount", "factor"]
               for line in lines)
    assert any(line.startswith("  progress=false ") for line in lines)


def test_every_log_line_names_its_run():
    # A parallel sweep's jobs write to one terminal: each line says which run it is.
    register_configs()
    # The command line as ccrl-train hands it to Hydra.
    overrides = check_command_line(["algorithm=ppo", "seed=7", "train.max_steps=9"])
    with initialize_config_module("ccrl.conf", version_base=None):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
    assert "[ppo_seed7]" in cfg.hydra.job_logging.formatters.simple.format
