"""``ccrl-evaluate``'s config: its keys with their defaults, descriptions and ranges,
registered in Hydra's ConfigStore as ``evaluate_base`` (``conf/evaluate.yaml`` builds on
it), and the rules between them (:func:`check_config`).

The env's settings come from :class:`~ccrl.env.settings.EnvSettings`, as their tags say:
those of the test's episodes are ``eval.*`` keys (:func:`episodes_config`), those a policy
senses with, and its team size ``env.num_robots`` (:data:`POLICY_OWN`), are optional
``env.*`` keys, unset meaning as it was trained (:func:`sensing_overrides`).

Example:
    >>> config = EvaluateConfig(policy=PolicyKind.frontier)
    >>> config.eval.max_steps, config.eval.success_threshold, config.env.lidar.model
    (300, 1.0, None)
    >>> check_config(EvaluateConfig())
    Traceback (most recent call last):
    ...
    ccrl.settings.ConfigError: checkpoint: give checkpoint=PATH (a checkpoint, a run or a sweep directory), or policy=frontier or policy=random
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from hydra.core.config_store import ConfigStore

from ccrl.agent.published import PublishedSpecError, is_published_spec, parse_spec
from ccrl.env.lidar import LidarConfig
from ccrl.env.settings import EnvSettings, Evaluation, evaluated_as
from ccrl.settings import (
    ConfigError,
    bounded,
    check_bounds,
    described,
    key_fields,
    keys_class,
    optional_key_fields,
)
from ccrl.training.config import (
    MAX_ENV_COPIES,
    SEED_MAX,
    TEST_MAPS,
    check_device,
    check_generated_levels,
)


class PolicyKind(Enum):
    """What acts (member names are the config values)."""

    checkpoint = "checkpoint"
    frontier = "frontier"
    random = "random"


#: The note of every ``env.*`` key of ccrl-evaluate: unset, a policy senses as it was trained.
AS_TRAINED = "null: the checkpoint's"


#: Settings tagged :attr:`~ccrl.env.settings.Evaluation.EPISODE` that ccrl-evaluate takes
#: as the policy's own, like its sensing: a policy acts for the team it was trained for, so
#: a team checkpoint evaluates with its own team size unless ``env.num_robots`` sets one
#: (the baselines: 1 unless set).
POLICY_OWN = ("num_robots",)


def test_setting(spec) -> bool:
    """Whether a setting's field is the test's, an ``eval.*`` key alike for every policy."""
    return evaluated_as(Evaluation.EPISODE)(spec) and spec.name not in POLICY_OWN


def policy_setting(spec) -> bool:
    """Whether a setting's field is the policy's own, an optional ``env.*`` key: its
    sensing and :data:`POLICY_OWN`."""
    return evaluated_as(Evaluation.SENSING)(spec) or spec.name in POLICY_OWN


def episodes_config(settings: type = EnvSettings, name: str = "EpisodesConfig",
                    module: str = __name__) -> type:
    """``eval.*``: the test's episodes, the same for every policy: how many, the settings
    of ``settings`` tagged :attr:`~ccrl.env.settings.Evaluation.EPISODE` but those of
    :data:`POLICY_OWN` (:func:`test_setting`) under their own names (``eval.max_steps``:
    ccrl-evaluate has no run budget to mistake it for), success at full exploration, and
    whether actions are sampled."""
    return keys_class(name, module, [
        ("episodes", int, bounded(20, ge=1, le=MAX_ENV_COPIES, help="Copies per map, one "
                                  "episode each (the paper: 20 per training seed)")),
        *key_fields(settings, test_setting, defaults={"success_threshold": 1.0},
                    renamed=False),
        ("greedy", bool, described(False, "The most likely action instead of a sample "
                                          "(learned policies only)")),
    ], doc="``eval.*``: the test's episodes, the same for every policy "
           "(:func:`episodes_config`).")


def sensing_overrides(settings: type = EnvSettings, name: str = "EvalEnvConfig",
                      module: str = __name__) -> type:
    """``env.*``: the sensor and state a policy sees, every setting of ``settings`` tagged
    :attr:`~ccrl.env.settings.Evaluation.SENSING`, and its team size (:data:`POLICY_OWN`,
    :func:`policy_setting`), each optional. Unset (null) keys: a checkpoint's own
    settings, or ccrl's defaults for the baselines; a set key overrides the checkpoint's
    (logged)."""
    return keys_class(name, module, optional_key_fields(
        settings, policy_setting, nested={"lidar": SensorOverrides},
        note=AS_TRAINED), doc="``env.*``: the sensor and state a policy sees; unset keys keep "
                              "its own (:func:`sensing_overrides`).")


SensorOverrides = keys_class("SensorOverrides", __name__,
                             optional_key_fields(LidarConfig, note=AS_TRAINED),
                             doc="``env.lidar.*``: unset keys keep the checkpoint's.")
EpisodesConfig = episodes_config()
EvalEnvConfig = sensing_overrides()


@dataclass
class EvalMapsConfig:
    test: list[str] = described(list(TEST_MAPS), "Maps to evaluate on: bundled names, map "
                                                 "files, or generated:FEATURES@DIFFICULTY "
                                                 "sets of held-out buildings")
    benchmark_size: int = bounded(50, ge=1, help="Buildings in each generated set of "
                                                 "maps.test (eval.episodes each)")
    benchmark_seed: int = bounded(1, ge=0, le=SEED_MAX, help="Generator seed of the "
                                  "generated sets (training pools use 0; seeds share no "
                                  "building)")


@dataclass
class EvaluateConfig:
    policy: PolicyKind = described(PolicyKind.checkpoint, "checkpoint (a trained policy), "
                                   "frontier or random")
    checkpoint: Any = described(None, "With policy=checkpoint: a checkpoint file, a run or "
                                      "sweep directory, the authors' released networks "
                                      "(paper:ccppo, paper:cppo, paper:ppo; one seed: "
                                      "paper:ccppo:11), or a list of these")
    maps: EvalMapsConfig = field(default_factory=EvalMapsConfig)
    eval: EpisodesConfig = field(default_factory=EpisodesConfig)
    env: EvalEnvConfig = field(default_factory=EvalEnvConfig)
    seed: int = bounded(0, le=SEED_MAX, help="Seed of the episodes (obstacles, start poses) "
                                              "and of sampled actions")
    device: str = described("cpu", "Device of the learned network; the simulator runs on "
                                   "the CPU")
    #: Evaluation steps small batches, where more threads mostly wait on each other: on a
    #: shared 2-core machine 1 thread ran the frontier baseline 8x faster than 2.
    num_threads: int = bounded(1, ge=0, help="torch threads (0: torch's default, all cores)")
    out_dir: str | None = described(None, "Where all results go besides the runs' own "
                                          "directories (null: Hydra's run directory)")
    video: int = bounded(0, ge=0, help="Episodes per policy and map written as GIFs to "
                                       "out_dir/videos (the first of eval.episodes; 0: none)")
    trust_checkpoint_code: bool = described(
        False, "Import the classes a checkpoint's config names even if they are neither "
               "ccrl's nor an installed ccrl.plugins entry point (ccrl.training.plugins)")


ConfigStore.instance().store(name="evaluate_base", node=EvaluateConfig)


def check_config(config: EvaluateConfig) -> None:
    """Ranges and the rules between keys; :class:`ConfigError` naming the key."""
    check_bounds(config)
    if not config.maps.test:
        raise ConfigError("maps.test must name at least one map")
    check_generated_levels(config.maps.test, "maps.test")
    if config.policy is PolicyKind.checkpoint and config.checkpoint in (None, "", []):
        raise ConfigError("checkpoint: give checkpoint=PATH (a checkpoint, a run or a sweep "
                          "directory), or policy=frontier or policy=random")
    if not (config.checkpoint is None or isinstance(config.checkpoint, (str, list))):
        raise ConfigError(f"checkpoint must be a path or a list of paths, got {config.checkpoint!r}")
    specs = config.checkpoint if isinstance(config.checkpoint, list) else [config.checkpoint]
    for spec in filter(is_published_spec, specs):
        published_networks(spec)
    check_device(config.device)
    if config.video > config.eval.episodes:
        raise ConfigError(f"video={config.video} exceeds eval.episodes={config.eval.episodes}: "
                          f"a video is one of the evaluation's episodes")


def published_networks(spec: str) -> list[tuple[str, int]]:
    """``(algorithm, seed)`` of each released network a ``paper:...`` entry of
    ``checkpoint`` names, or a one-line :class:`ConfigError` naming the choices."""
    try:
        return parse_spec(spec)
    except PublishedSpecError as error:
        raise ConfigError(str(error)) from None
