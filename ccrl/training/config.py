"""The training configuration: typed dataclasses registered in Hydra's ConfigStore.

The defaults are the paper's (``docs/DESIGN.md``) and live here only; ``conf/`` holds the
defaults list, the three algorithm files and Hydra's own settings. Hydra rejects unknown
keys and values of the wrong type (naming the key) while it composes the config;
:func:`to_config` then checks ranges and the rules that tie keys together, raising
:class:`ConfigError` with a one-line message naming the key.

Units: ``train.max_steps``, ``train.rollout_steps`` and ``eval.every`` count *vectorised
steps*: one step of every env copy of the current stage at once.

Example:
    >>> from omegaconf import OmegaConf
    >>> config = to_config(OmegaConf.structured(Config))
    >>> config.loss.gamma, config.curriculum.threshold
    (0.995, 0.95)
    >>> bad = OmegaConf.structured(Config); bad.train.max_steps = 0
    >>> to_config(bad)
    Traceback (most recent call last):
    ...
    ccrl.training.config.ConfigError: train.max_steps must be >= 1, got 0
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from ccrl.env.lidar import LidarConfig
from ccrl.training.curriculum import Schedule

TRAIN_MAPS = [
    "train/l1_loop", "train/l2_corridor", "train/l3_rooms", "train/l4_corner",
    "train/l5_combination",
]
TEST_MAPS = [
    "test/t1_small_office", "test/t2_warehouse", "test/t3_maze", "test/t4_large_hall",
    "test/t5_irregular",
]


class ConfigError(ValueError):
    """A configuration value out of range; the message is one line naming the key."""


class Precision(Enum):
    """Map encoder compute precision (member names are the config values)."""

    float32 = "float32"
    bfloat16 = "bfloat16"


class LidarModelName(Enum):
    """Lidar model (:mod:`ccrl.env.lidar`; member names are the config values)."""

    exact = "exact"
    sampled = "sampled"


class AgentMark(Enum):
    """Where the GEM marks the agent (:func:`ccrl.env.transforms.global_exploration_map`)."""

    centre = "centre"
    paper = "paper"


class Logger(Enum):
    """TorchRL logger beside ``metrics.csv`` (member names are the config values)."""

    csv = "csv"
    tensorboard = "tensorboard"
    none = "none"


def bounded(default: Any, *, ge: float | None = None, gt: float | None = None,
            le: float | None = None) -> Any:
    """A dataclass field whose value :func:`check_bounds` keeps within the given bounds
    (other commands' configs, such as ``ccrl-evaluate``'s, declare their fields with it)."""
    return field(default=default, metadata={"ge": ge, "gt": gt, "le": le})


@dataclass
class AlgorithmConfig:
    """Which variant: a name for the run and the curriculum schedule it follows."""

    name: str = "ccppo"
    schedule: Schedule = Schedule.cumulative


@dataclass
class MapsConfig:
    """Training levels in curriculum order, and the generalisation maps (names or paths)."""

    train: list[str] = field(default_factory=lambda: list(TRAIN_MAPS))
    test: list[str] = field(default_factory=lambda: list(TEST_MAPS))


@dataclass
class LidarSettings:
    """:class:`ccrl.env.lidar.LidarConfig` as config keys: the model and its beams."""

    #: exact (cell-exact traversal, ccrl's default) or sampled (the authors' beams).
    model: LidarModelName = LidarModelName.exact
    num_beams: int = bounded(31, ge=1)
    step_deg: float = 9.0
    max_range: float = bounded(50.0, gt=0.0)

    def to_lidar_config(self) -> LidarConfig:
        return LidarConfig(self.model.value, self.num_beams, self.step_deg, self.max_range)


@dataclass
class EnvConfig:
    num_envs_per_map: int = bounded(4, ge=1)
    #: 0 or 1: all maps stepped in this process (SerialEnv); more: one process per map.
    num_workers: int = bounded(0, ge=0)
    max_episode_steps: int = bounded(300, ge=1)
    num_obstacles: int = bounded(4, ge=0)
    success_threshold: float = bounded(0.99, gt=0.0, le=1.0)
    lidar: LidarSettings = field(default_factory=LidarSettings)
    #: The GEM's agent mark: centre (under the agent's cell centre) or paper (the
    #: authors' formula, so that states equal theirs pixel for pixel).
    agent_mark: AgentMark = AgentMark.centre

    def simulator_kwargs(self) -> dict:
        """Keyword arguments of :func:`ccrl.env.builders.make_env` that these keys set (the
        success threshold aside: training and evaluation differ there)."""
        return {"max_steps": self.max_episode_steps, "num_obstacles": self.num_obstacles,
                "lidar": self.lidar.to_lidar_config(), "agent_mark": self.agent_mark.value}


@dataclass
class TrainConfig:
    #: Budget in vectorised steps, over all stages.
    max_steps: int = bounded(300_000, ge=1)
    #: Vectorised steps per rollout (per env copy); one PPO update follows each.
    rollout_steps: int = bounded(256, ge=1)
    #: Start fresh training episodes after each evaluation, so that a run resumed from a
    #: checkpoint repeats the uninterrupted run exactly; false keeps episodes running
    #: across evaluations (the authors' loop) and a resume restarts them once.
    restart_envs_at_eval: bool = True
    #: torch threads: 0 chooses per phase from measurements (ccrl.threads: one while
    #: stepping envs and evaluating; for the update one on up to 2 cores, else half the
    #: cores); N uses N throughout.
    num_threads: int = bounded(0, ge=0)


@dataclass
class LossConfig:
    epochs: int = bounded(10, ge=1)
    minibatches: int = bounded(8, ge=1)
    gamma: float = bounded(0.995, ge=0.0, le=1.0)
    lmbda: float = bounded(0.95, ge=0.0, le=1.0)
    clip_epsilon: float = bounded(0.2, gt=0.0)
    entropy_coeff: float = bounded(0.01, ge=0.0)
    #: Weight of 0.5 * MSE(value, target).
    critic_coeff: float = bounded(1.0, ge=0.0)
    normalize_advantage: bool = True
    max_grad_norm: float = bounded(0.5, gt=0.0)
    #: Bootstrap the value at the step limit (a truncation); false treats it as terminal,
    #: as the authors' code does.
    bootstrap_truncation: bool = True
    #: DrAC rotation term; 0 turns it off.
    drac_coeff: float = bounded(0.1, ge=0.0)
    #: torch.compile the loss after the encoder (heads, ClipPPOLoss, DrAC): faster updates
    #: after a compile of some seconds (again when a stage changes the minibatch size).
    #: Needs a C++ compiler.
    compile: bool = True


@dataclass
class OptimConfig:
    lr: float = bounded(3e-4, gt=0.0)
    eps: float = bounded(1e-5, gt=0.0)
    weight_decay: float = bounded(1e-3, ge=0.0)


@dataclass
class ModelConfig:
    #: A name from ccrl.agent.models.MAP_ENCODERS / SENSOR_ENCODERS or "package.module:Class".
    map_encoder: str = "conv"
    sensor_encoder: str = "mlp"
    channels: list[int] = field(default_factory=lambda: [8, 16])
    hidden_size: int = bounded(32, ge=1)
    #: Compute precision of the map encoder: float32, or bfloat16 (autocast; float32
    #: weights), about 1.2x faster updates on CPUs with bf16 units (AMX, AVX512-BF16).
    precision: Precision = Precision.float32


@dataclass
class EvalConfig:
    #: Evaluate after the rollout that reaches or crosses each multiple of this many
    #: vectorised steps.
    every: int = bounded(1000, ge=1)
    episodes: int = bounded(3, ge=1)
    success_threshold: float = bounded(1.0, gt=0.0, le=1.0)


@dataclass
class CurriculumConfig:
    window: int = bounded(10, ge=1)
    threshold: float = bounded(0.95, ge=0.0, le=1.0)
    #: End the run once the last stage meets the switch rule, before train.max_steps.
    stop_when_converged: bool = False


@dataclass
class Config:
    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    seed: int = bounded(1, ge=0)
    #: Device of the network and the learner; the simulator runs on the CPU.
    device: str = "cpu"
    maps: MapsConfig = field(default_factory=MapsConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    logger: Logger = Logger.csv
    #: A checkpoint (``.../checkpoints/last.pt``) or a run directory to continue.
    resume: str | None = None
    #: tqdm progress bar on stderr.
    progress: bool = True


def register_configs() -> None:
    """Registers the schema as ``base_config`` (``conf/config.yaml`` builds on it)."""
    ConfigStore.instance().store(name="base_config", node=Config)


def check_bounds(node: Any, prefix: str = "") -> None:
    """Raises :class:`ConfigError` naming the first field of the dataclass ``node`` (or of
    a dataclass inside it) whose value lies outside its :func:`bounded` range."""
    for spec in dataclasses.fields(node):
        value, key = getattr(node, spec.name), f"{prefix}{spec.name}"
        if dataclasses.is_dataclass(value):
            check_bounds(value, f"{key}.")
            continue
        ge, gt, le = (spec.metadata.get(bound) for bound in ("ge", "gt", "le"))
        if ge is not None and not value >= ge:
            raise ConfigError(f"{key} must be >= {ge}, got {value}")
        if gt is not None and not value > gt:
            raise ConfigError(f"{key} must be > {gt}, got {value}")
        if le is not None and not value <= le:
            raise ConfigError(f"{key} must be <= {le}, got {value}")


def _check_rules(config: Config) -> None:
    if not config.maps.train:
        raise ConfigError("maps.train must name at least one map")
    if len(config.model.channels) != 2 or min(config.model.channels) < 1:
        raise ConfigError(
            f"model.channels must be two positive widths, got {list(config.model.channels)}"
        )
    frames = config.train.rollout_steps * config.env.num_envs_per_map
    if frames % config.loss.minibatches:
        raise ConfigError(
            f"loss.minibatches ({config.loss.minibatches}) must divide the transitions of a "
            f"rollout per map (train.rollout_steps x env.num_envs_per_map = {frames})"
        )
    try:
        torch.device(config.device)
    except RuntimeError as error:
        raise ConfigError(f"device: {error}") from None


def to_config(cfg: DictConfig) -> Config:
    """The composed Hydra config as a checked :class:`Config`."""
    config = OmegaConf.to_object(cfg)
    check_bounds(config)
    _check_rules(config)
    return config


def load_config(overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The checked config ``ccrl-train`` would run with these command-line overrides."""
    from hydra import compose, initialize_config_module

    register_configs()
    with initialize_config_module("ccrl.conf", version_base=None):
        return to_config(compose("config", overrides=list(overrides)))
