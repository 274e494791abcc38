"""The training configuration: typed dataclasses registered in Hydra's ConfigStore.

The defaults are the paper's (``docs/DESIGN.md``) and live here only, but for the env's
settings, which :mod:`ccrl.env.settings` declares (``env.*``), each key with a
one-line description (:func:`described`, :func:`bounded`) that ``ccrl-train --help`` lists
(:func:`describe_keys`); ``conf/`` holds the defaults list, the algorithm files, the
presets and Hydra's own settings. Hydra rejects unknown keys and values of the wrong type
while it composes the config, and the commands turn its report into one line naming the key
(:func:`override_error`); :func:`to_config` then checks ranges and
the rules that tie keys together, raising :class:`ConfigError` with a one-line message
naming the key.

Units: ``train.max_steps``, ``train.rollout_steps`` and ``eval.every`` count *vectorised
steps*: one step of every env copy of the current stage at once.

Example:
    >>> from omegaconf import OmegaConf
    >>> config = to_config(OmegaConf.structured(Config))
    >>> config.algorithm.learner["gamma"], config.curriculum.threshold
    (0.995, 0.95)
    >>> bad = OmegaConf.structured(Config); bad.train.max_steps = 0
    >>> to_config(bad)
    Traceback (most recent call last):
    ...
    ccrl.settings.ConfigError: train.max_steps must be >= 1, got 0
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.errors import MissingConfigException
from omegaconf import DictConfig, OmegaConf

from ccrl.agent.learner import (
    DEFAULT_TARGET,
    check_team_size,
    learner_node,
    learner_settings,
)
from ccrl.agent.models import MAP_ENCODERS, SENSOR_ENCODERS, resolve
from ccrl.env import simulator
from ccrl.env.buildings import is_generated_level, parse_level
from ccrl.env.lidar import lidar_model_class
from ccrl.env.settings import EnvKeys, EnvSettings
from ccrl.settings import (
    ConfigError,
    bounded,
    check_bounds,
    describe_keys,
    described,
    from_keys,
)
from ccrl.training.curriculum import SCHEDULE_NAMES, make_schedule, make_stages

TRAIN_MAPS = [
    "train/l1_loop", "train/l2_corridor", "train/l3_rooms", "train/l4_corner",
    "train/l5_combination",
]
TEST_MAPS = [
    "test/t1_small_office", "test/t2_warehouse", "test/t3_maze", "test/t4_large_hall",
    "test/t5_irregular",
]


#: The largest seed of every ``*seed`` key: torch's generators take 64-bit seeds, and a
#: signed one keeps every seed a valid int64 tensor value.
SEED_MAX = 2**63 - 1
#: The most env copies of one level (``env.num_envs_per_map``): CPPO's last stage runs this
#: many times the number of levels, and a rollout holds ``train.rollout_steps`` states of
#: each (about 1.2 kB of maps apiece), so 1024 copies of five levels already need gigabytes.
MAX_ENV_COPIES = 1024


def override_error(error: Exception) -> ConfigError:
    """Hydra's report of a bad command-line override (an unknown key, a value of the wrong
    type, a name that is not one of a key's choices, a config group option that does not
    exist) as a one-line :class:`ConfigError` naming the key and, for a group, its options.
    OmegaConf's message ends in ``full_key: ...`` lines and Hydra's adds the search path,
    but the first line says what is wrong."""
    cause = error.__cause__ if isinstance(error.__cause__, Exception) else error
    key = getattr(cause, "full_key", None)
    lines = str(cause).strip().splitlines()
    message = lines[0] if lines else repr(cause)
    moved = re.match(r"Could not override 'loss\.([\w.]+)'", str(error))
    if moved or (key or "").split(".")[0] == "loss":
        name = moved[1] if moved else (key or "loss").partition(".")[2] or "KEY"
        return ConfigError(f"loss.{name}: the loss keys belong to the learner now; use "
                           f"algorithm.learner.{name}")
    if isinstance(error, MissingConfigException) and error.options and error.missing_cfg_file:
        group, _, option = error.missing_cfg_file.rpartition("/")
        key, message = group.replace("/", "."), f"no option {option!r}; choose from {', '.join(error.options)}"
    return ConfigError(f"{key}: {message}" if key else message)


class Precision(Enum):
    """Map encoder compute precision (member names are the config values)."""

    float32 = "float32"
    bfloat16 = "bfloat16"


class Logger(Enum):
    """TorchRL logger beside ``metrics.csv`` (member names are the config values)."""

    csv = "csv"
    tensorboard = "tensorboard"
    wandb = "wandb"
    mlflow = "mlflow"
    none = "none"


class Buildings(Enum):
    """How a generated level's buildings meet the episodes (member names are the config values)."""

    #: ``maps.pool_size`` buildings of ``maps.generator_seed``, drawn once, the same for every seed.
    pool = "pool"
    #: A new building in every episode, from a stream that follows the env seeds
    #: (:class:`~ccrl.env.building_stream.FreshBuildings`).
    fresh = "fresh"


class Objective(Enum):
    """The ``summary.json`` number ``ccrl-train`` returns to a Hydra sweeper (``objective=``)."""

    #: The mean exploration rate of the run's last evaluation, over the levels it evaluated.
    explore_rate = "explore_rate"
    #: All transitions sampled (minimise it with a budget-free, converging run).
    transitions = "transitions"


#: The package each logger needs beyond ccrl's own, and the extra that installs it.
LOGGER_PACKAGES = {Logger.tensorboard: "tensorboard", Logger.wandb: "wandb",
                   Logger.mlflow: "mlflow"}


@dataclass
class AlgorithmConfig:
    """Which variant: a name for the run and the curriculum schedule it follows."""

    name: str = described("ccppo", "Name of the variant: the run directory's and "
                                   "ccrl-report's name for it")
    schedule: Any = described(
        SCHEDULE_NAMES["cumulative"],
        "Curriculum schedule: {_target_: a class whose instances build the stages from "
        "(num_levels, copies), and its arguments}")
    learner: Any = described(
        {"_target_": DEFAULT_TARGET},
        "Update rule: {_target_: a learner class (ccrl.agent.learner), and its keys}; "
        "algorithm/learner=NAME picks a file of conf/algorithm/learner/")


@dataclass
class MapsConfig:
    """Training levels in curriculum order."""

    train: list[str] = described(TRAIN_MAPS, "Training levels in curriculum order, "
                                             "easiest first (bundled names, map files, or "
                                             "generated:FEATURES@DIFFICULTY pools)")
    pool_size: int = bounded(16, ge=1, help="Buildings in each generated level's pool")
    buildings: Buildings = described(Buildings.pool, "Generated levels: a fixed pool "
                                     "(pool) or a new building every episode (fresh)")
    generator_seed: int = bounded(0, ge=0, le=SEED_MAX, help="Seed of the generated levels' "
                                  "buildings (the same for every run seed; test sets take "
                                  "another)")


@dataclass
class EnvConfig(EnvKeys):
    """``env.*``: every setting of :class:`~ccrl.env.settings.EnvSettings` (declared
    there, :data:`~ccrl.env.settings.EnvKeys`), then the copies and workers of a stage."""

    num_envs_per_map: int = bounded(4, ge=1, le=MAX_ENV_COPIES, help="Env copies per "
                                    "trained level (N; CPPO's stage i has N*i of its level)",
                                    resume=True)
    num_workers: int = bounded(0, ge=0, help="0 or 1: all maps stepped in this process "
                                             "(SerialEnv); more: one process per map")
    one_batch: bool = described(False, "Step a stage of several levels as one batched "
                                       "simulator (copy i on level i mod levels), not one "
                                       "worker per level: faster, other random streams (a "
                                       "stage of one level is its simulator either way)",
                                resume=True)

    def settings(self, success_threshold: float | None = None) -> EnvSettings:
        """These keys as the env builders' :class:`~ccrl.env.settings.EnvSettings`; the
        evaluation envs pass their own ``success_threshold`` (``eval.success_threshold``)."""
        settings = from_keys(EnvSettings, self)
        if success_threshold is None:
            return settings
        return settings.replace(success_threshold=success_threshold)


@dataclass
class TrainConfig:
    max_steps: int = bounded(300_000, ge=1, help="Budget in vectorised steps, over all "
                                                 "stages")
    rollout_steps: int = bounded(256, ge=1, help="Vectorised steps per rollout (per env "
                                                 "copy); one PPO update follows each")
    # With fresh episodes after each evaluation a run resumed from a checkpoint repeats
    # the uninterrupted run exactly; without (the authors' loop) a resume restarts them once.
    restart_envs_at_eval: bool = described(
        True, "Start fresh training episodes after each evaluation (exact resumes); "
              "false keeps them running (the authors' loop)")
    # 0: one thread while stepping envs and evaluating; for the update one on up to 2
    # cores, else half the cores (measured, see ccrl.threads).
    num_threads: int = bounded(0, ge=0, help="torch threads: 0 chooses per phase "
                                             "(ccrl.threads), N uses N throughout")
    # Off by default: the thread count changes the gradients' summation order, so a run
    # with it repeats itself only on a machine as loaded as before (ccrl.threads).
    free_cores: bool = described(
        False, "Before each update, one more torch thread per core the rest of the machine "
               "left idle during the previous update (a run's numbers then depend on the load)")


@dataclass
class OptimConfig:
    lr: float = bounded(3e-4, gt=0.0, help="AdamW learning rate")
    eps: float = bounded(1e-5, gt=0.0, help="AdamW epsilon")
    weight_decay: float = bounded(1e-3, ge=0.0, help="AdamW weight decay")


@dataclass
class ModelConfig:
    map_encoder: str = described("conv", "Map encoder: a name in ccrl.agent.models."
                                         "MAP_ENCODERS or package.module:Class")
    sensor_encoder: str = described("mlp", "Sensor encoder: a name in ccrl.agent.models."
                                           "SENSOR_ENCODERS or package.module:Class")
    channels: list[int] = described([8, 16], "Output channels of the map encoder's two "
                                             "convolutions")
    # 4096 features are a 400x4096 layer already, over a hundred times the paper's network.
    hidden_size: int = bounded(32, ge=1, le=4096, help="Features of each encoder (map, "
                                                       "sensors)")
    # Two chunks: each half of a minibatch on one of a 2-core machine's cores while one is
    # free, 1.16x to 1.55x the update (docs/PERFORMANCE.md); any thread count, same sums.
    grad_chunks: int = bounded(2, ge=1, le=64, help="Slices of each minibatch that the map "
                                                    "encoder's forward and backward passes "
                                                    "run in, in parallel where cores allow")
    # bfloat16 updates are about 1.2x faster on CPUs with bf16 units (AMX, AVX512-BF16).
    precision: Precision = described(Precision.float32, "Map encoder compute precision: "
                                     "float32, or bfloat16 (autocast; float32 weights)")


@dataclass
class EvalConfig:
    every: int = bounded(1000, ge=1, help="Evaluate after the rollout that reaches or "
                                          "crosses each multiple of this many vectorised steps")
    episodes: int = bounded(3, ge=1, le=MAX_ENV_COPIES, help="Episodes per evaluated level "
                                                             "(one per env copy)")
    success_threshold: float = bounded(1.0, gt=0.0, le=1.0, help="Exploration rate that "
                                       "ends an evaluation episode")
    video: bool = described(False, "A GIF of each evaluated level's first episode at every "
                                   "evaluation, in RUN_DIR/logs/videos and to logger=wandb "
                                   "or mlflow")
    concurrent: bool = described(False, "Evaluate in a thread beside the next rollout and "
                                        "update (the same steps and metrics as without)")


@dataclass
class CurriculumConfig:
    window: int = bounded(10, ge=1, help="Latest evaluations of a level that the switch "
                                         "rule averages")
    threshold: float = bounded(0.95, ge=0.0, le=1.0, help="Windowed mean exploration rate "
                               "of a stage's new levels that moves to the next stage")
    # Off by default, as in the paper: it trained every run for the full budget, and a run
    # stopped by the switch rule usually ends before the EMA of its last level reaches
    # Table I's 0.95 (the EMA trails the windowed mean on a rising curve).
    stop_when_converged: bool = described(False, "End the run once the last stage meets "
                                                 "the switch rule, before train.max_steps "
                                                 "(the paper ran the full budget)")


@dataclass
class Config:
    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    seed: int = bounded(1, ge=0, le=SEED_MAX, help="Seed of the network, the env streams "
                                                   "and the sampled actions")
    device: str = described("cpu", "Device of the network and the learner; the simulator "
                                   "runs on the CPU")
    maps: MapsConfig = field(default_factory=MapsConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    logger: Logger = described(Logger.csv, "TorchRL logger beside metrics.csv: csv, "
                                           "tensorboard, wandb (project WANDB_PROJECT, "
                                           "WANDB_MODE=offline), mlflow "
                                           "(MLFLOW_TRACKING_URI, else a store in the run "
                                           "directory) or none")
    resume: str | None = described(None, "A checkpoint (.../checkpoints/last.pt) or a run "
                                         "directory to continue; auto: this run's own "
                                         "directory if it has a checkpoint, else a new run")
    progress: bool = described(True, "tqdm progress bar on stderr")
    objective: Objective = described(Objective.explore_rate,
                                     "What a Hydra sweeper (hydra/sweeper=tune, Optuna) "
                                     "optimises: explore_rate (the last evaluation's mean) "
                                     "or transitions")


def register_configs() -> None:
    """Registers the schema as ``base_config`` (``conf/config.yaml`` builds on it), the
    ``--help`` resolver and the sweep-directory one."""
    schema = OmegaConf.structured(Config)
    # A learner's keys are its class's (checked by to_config), so the node takes any key
    # on the command line: algorithm.learner.epochs=4, without Hydra's "+".
    OmegaConf.set_struct(schema.algorithm.learner, False)
    ConfigStore.instance().store(name="base_config", node=schema)
    register_help_resolver()
    OmegaConf.register_new_resolver("ccrl.trial", trial_suffix, replace=True)
    OmegaConf.register_new_resolver("ccrl.job", job_suffix, replace=True)


def trial_suffix(sweeper_target: str, job_number: int) -> str:
    """``${ccrl.trial:${hydra.sweeper._target_},${hydra.job.num}}`` in a sweep job's
    directory name: ``_trial<N>`` under a search sweeper (Optuna), whose trials share a
    seed and an algorithm and so would share ``ALGO_seedS``; nothing otherwise, which
    keeps a seed sweep's directories, and ``resume=`` paths into them, as they were."""
    return f"_trial{job_number}" if "optuna" in sweeper_target.lower() else ""


#: Longest ``job_suffix``; a longer one keeps its start and a hash of the whole.
MAX_JOB_SUFFIX = 80


def job_suffix(override_dirname: str, sweeper_target: str) -> str:
    """``${ccrl.job:${hydra.job.override_dirname},${hydra.sweeper._target_}}`` in a sweep
    job's directory name: ``_`` and the job's swept values other than seed and algorithm
    (``ccrl-train`` leaves the rest out of ``override_dirname``), made a safe directory
    name: ``key@value`` joined by ``+``, ``/`` becomes ``-``, brackets, quotes and spaces
    go, and past
    :data:`MAX_JOB_SUFFIX` characters the rest becomes a hash. Nothing for a seed x
    algorithm sweep, so its jobs keep ``ALGO_seedS``, and nothing under a search sweeper,
    whose trials are told apart by :func:`trial_suffix`."""
    if not override_dirname or "optuna" in sweeper_target.lower():
        return ""
    name = re.sub(r"[^\w.=,+-]", "", override_dirname.replace("/", "-"))
    # A directory name is given back as a value (checkpoint=, resume=), where Hydra's
    # grammar would read "=" and "," as its own: "@" and "+" need no quotes.
    name = name.replace("=", "@").replace(",", "+")
    if len(name) > MAX_JOB_SUFFIX:
        digest = hashlib.sha1(override_dirname.encode()).hexdigest()[:8]
        name = f"{name[:MAX_JOB_SUFFIX - 9]}-{digest}"
    return f"_{name}"


def register_help_resolver() -> None:
    """``${ccrl.keys:}``: every key of the composed config's schema with its description
    and value, one per line (the ``--help`` template in ``conf/ccrl_help.yaml``)."""
    OmegaConf.register_new_resolver("ccrl.keys", _keys_help, replace=True)


def config_keys(values: Any = None) -> list[tuple[str, str, Any]]:
    """``(key, description, value)`` of every key of ``ccrl-train`` (:func:`describe_keys`
    of :class:`Config`, ``values`` a config or None for the defaults), the learner's
    keys those of the class its ``_target_`` names."""
    return _with_learner_keys(describe_keys(Config, values))


def _keys_help(*, _root_: DictConfig) -> str:
    schema = OmegaConf.get_type(_root_)
    lines = [f"  {key + '=' + _override_syntax(value):<36} {text}".rstrip()
             for key, text, value in _with_learner_keys(describe_keys(schema, _root_))]
    return "\n".join(lines).replace("$", "$$")  # Hydra fills the template with string.Template


def _with_learner_keys(keys: list[tuple[str, str, Any]]) -> list[tuple[str, str, Any]]:
    """``keys`` with ``algorithm.learner`` given as its ``_target_`` and the keys of the
    learner it names (:class:`~ccrl.agent.learner.Learner` ``Settings``)."""
    expanded = []
    for key, text, value in keys:
        if key != "algorithm.learner":
            expanded.append((key, text, value))
            continue
        node = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
        expanded.append((f"{key}._target_", text, node["_target_"]))
        cls, settings = learner_settings(node)
        expanded += describe_keys(cls.Settings, settings, f"{key}.")
    return expanded


def _override_syntax(value: Any) -> str:
    """``value`` as one would write it on the command line."""
    if OmegaConf.is_config(value):
        value = OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Enum):
        return value.name
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    if isinstance(value, list):
        return "[" + ",".join(_override_syntax(item) for item in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{_override_syntax(v)}" for k, v in value.items()) + "}"
    return str(value)


def _check_rules(config: Config) -> None:
    if not config.maps.train:
        raise ConfigError("maps.train must name at least one map")
    check_generated_levels(config.maps.train, "maps.train")
    try:
        lidar_model_class(config.env.lidar.model)
    except ValueError as error:
        raise ConfigError(f"env.lidar.model: {error}") from None
    for key, registry in (("map_encoder", MAP_ENCODERS), ("sensor_encoder", SENSOR_ENCODERS)):
        try:
            resolve(getattr(config.model, key), registry)
        except (ValueError, ImportError, AttributeError) as error:
            raise ConfigError(f"model.{key}: {str(error).splitlines()[0]}") from None
    package = LOGGER_PACKAGES.get(config.logger)
    if package is not None and importlib.util.find_spec(package) is None:
        raise ConfigError(f"logger={config.logger.value} needs the {package} package: "
                          f"pip install 'ccrl[{config.logger.value}]' (or logger=csv)")
    try:
        make_stages(make_schedule(config.algorithm.schedule), len(config.maps.train),
                    config.env.num_envs_per_map)
    except ValueError as error:
        raise ConfigError(f"algorithm.schedule: {error}") from None
    if len(config.model.channels) != 2 or min(config.model.channels) < 1:
        raise ConfigError(
            f"model.channels must be two positive widths, got {list(config.model.channels)}"
        )
    cls, settings = learner_settings(config.algorithm.learner)
    try:
        cls.check(settings, rollout_steps=config.train.rollout_steps,
                  copies=config.env.num_envs_per_map)
    except ValueError as error:
        raise ConfigError(f"algorithm.learner.{error}") from None
    try:
        check_team_size(cls, config.env.num_robots)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    check_device(config.device)
    if config.env.one_batch and config.env.num_workers > 1:
        raise ConfigError(f"env.one_batch=true steps every level in this process; "
                          f"env.num_workers must be 0 or 1, not {config.env.num_workers}")
    if config.eval.concurrent and not str(config.device).startswith("cpu"):
        # The evaluation's own generator and the skip of its draws are the CPU generator's.
        raise ConfigError(f"eval.concurrent=true runs on the CPU only, not "
                          f"device={config.device}")


def check_device(name: str, key: str = "device") -> None:
    """A :class:`ConfigError` naming ``key`` unless ``name`` is a device this machine has."""
    try:
        simulator.check_device(name)
    except ValueError as error:
        raise ConfigError(f"{key}{str(error).removeprefix('device')}") from None


def to_config(cfg: DictConfig) -> Config:
    """The composed Hydra config as a checked :class:`Config`."""
    config = OmegaConf.to_object(cfg)
    check_bounds(config)
    # Every key of the learner, its defaults filled in: what the checkpoint records.
    config.algorithm.learner = learner_node(config.algorithm.learner)
    _check_rules(config)
    return config


def plain_config(config: Config) -> dict:
    """``config`` as plain containers, enums as their names: what checkpoints store and
    loggers receive."""
    return OmegaConf.to_container(OmegaConf.structured(config), enum_to_str=True)


def check_generated_levels(specs, key: str) -> None:
    """A one-line :class:`ConfigError` naming ``key`` for the first malformed
    ``generated:FEATURES@DIFFICULTY`` entry of ``specs``."""
    for spec in filter(is_generated_level, specs):
        try:
            parse_level(spec)
        except ValueError as error:
            raise ConfigError(f"{key}: {error}") from None


def load_config(overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The checked config ``ccrl-train`` would run with these command-line overrides."""
    from hydra import compose, initialize_config_module

    register_configs()
    with initialize_config_module("ccrl.conf", version_base=None):
        return to_config(compose("config", overrides=list(overrides)))
