"""The policies under evaluation (:class:`Subject`): the baselines, training checkpoints
and the authors' released networks, each with the sensing it acts with.

A checkpoint is data: its network is built from its own ``model`` config, sized from the
specs of the env it will see, and a class its config names is imported only if it is
ccrl's, an installed plugin's (:mod:`ccrl.training.plugins`) or trusted. It senses as it
was trained unless a set ``env.*`` key overrides that (:func:`sensor_settings`).

Example:
    >>> subject = baseline(PolicyKind.frontier)
    >>> subject.name, subject.sensing.lidar.model
    ('frontier', 'exact')
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from torchrl.envs import EnvBase
from torchrl.envs.utils import RandomPolicy

from ccrl.agent.learner import Acting, learner_settings, make_acting
from ccrl.agent.models import ActingPolicy, sizes_from_specs
from ccrl.agent.published import (
    ALGORITHMS,
    SPEC_PREFIX,
    TRAINED_ENV,
    is_published_spec,
    load_published_agent,
)
from ccrl.env.builders import make_env
from ccrl.env.frontier import FrontierPolicy
from ccrl.env.team_frontier import TeamFrontierPolicy
from ccrl.env.settings import EnvKeys, EnvSettings
from ccrl.experiments.evaluation_config import (
    EvalEnvConfig,
    PolicyKind,
    published_networks,
)
from ccrl.settings import ConfigError, describe_keys, from_keys
from ccrl.training.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from ccrl.training.config import ModelConfig
from ccrl.training.plugins import PLUGIN_GROUP, untrusted_code

log = logging.getLogger(__name__)

#: A small bundled map whose env shows a checkpoint's network the specs it will see.
SPECIMEN_MAP = "tiny/box"


@dataclass
class Subject:
    """A policy under evaluation and the names its results carry."""

    #: Builds the policy for an env (random actions need the env's action spec).
    make_policy: Callable[[EnvBase], Callable]
    name: str
    algorithm: str
    seed: int | str = ""
    checkpoint: str = ""
    #: The training run it comes from, whose directory receives its results.
    run_dir: Path | None = None
    #: The sensor model and GEM agent mark it acts with (the episodes come from the
    #: evaluation config).
    sensing: EnvSettings = EnvSettings()
    #: Fresh transforms each env it acts in needs (its learner's, e.g. a recurrent
    #: state's primer).
    env_transforms: Callable[[], list] = list


def sensor_settings(trained: dict, overrides: EvalEnvConfig, source: str) -> EnvSettings:
    """What a policy senses in evaluation: the settings of a training config's ``env``
    (``trained``, a config dict; ccrl's defaults where it has none) that ``overrides``
    has keys of, each replaced by a set key of ``overrides`` (logged when it differs from
    the training value)."""
    kept = {spec.name for spec in dataclasses.fields(type(overrides))}
    env = trained.get("env") or {}
    keys = OmegaConf.merge(OmegaConf.structured(EnvKeys),
                           {key: value for key, value in env.items() if key in kept})
    network_beams = keys.lidar.num_beams
    for key, _, value in describe_keys(type(overrides), overrides):
        if value is None:
            continue
        then = OmegaConf.select(keys, key)
        if value != then and trained:
            log.warning("%s: evaluating with env.%s=%s; it was trained with %s", source, key,
                        _plain(value), _plain(then))
        OmegaConf.update(keys, key, value)
    if keys.lidar.num_beams != network_beams and trained:
        raise ConfigError(f"env.lidar.num_beams={keys.lidar.num_beams} does not fit "
                          f"{source}: its network reads {network_beams} beams")
    try:
        return from_keys(EnvSettings, OmegaConf.to_object(keys))
    except ValueError as error:
        raise ConfigError(f"env.{error}") from None


def _plain(value):
    return value.value if isinstance(value, Enum) else value


def baseline(kind: PolicyKind, env: EvalEnvConfig | None = None) -> Subject:
    """The random (uniform over the 3 actions, each robot its own) or the nearest-frontier
    policy, sensing with ``env``'s lidar and agent mark (ccrl's defaults where unset).

    ``env.num_robots`` (default 1) makes it a team's: the greedy team frontier planner
    (:mod:`ccrl.env.team_frontier`) or a random action per robot, named by its size as a
    group of runs is (``frontier env.num_robots=2``), so that its rows sit beside the one
    robot's."""
    sensing = sensor_settings({}, env or EvalEnvConfig(), kind.value)
    robots = sensing.num_robots
    name = kind.value if robots == 1 else f"{kind.value} env.num_robots={robots}"
    if kind is PolicyKind.frontier:
        planner = FrontierPolicy if robots == 1 else TeamFrontierPolicy
        return Subject(lambda env: planner(), name, name, sensing=sensing)
    return Subject(lambda env: RandomPolicy(env.full_action_spec), name, name,
                   sensing=sensing)


def find_checkpoints(spec: str | Path) -> list[Path]:
    """Checkpoint files named by a file, a run directory or a sweep directory (sorted)."""
    path = Path(spec).expanduser()
    if path.is_file():
        return [path]
    if (path / CHECKPOINT_NAME).is_file():
        return [path / CHECKPOINT_NAME]
    found = sorted(path.glob(f"**/{CHECKPOINT_NAME}")) if path.is_dir() else []
    if not found:
        what = "no such file or directory" if not path.exists() else "no checkpoint in it"
        raise CheckpointError(f"checkpoint={spec}: {what}")
    return found


def load_actor(path: Path, device: str = "cpu", env: EvalEnvConfig | None = None,
               trust_code: bool = False) -> tuple[Acting, dict, EnvSettings]:
    """The trained network of a checkpoint ready to act (its policy and the env transforms
    its learner needs), the checkpoint's config dict and the sensing it acts with
    (:func:`sensor_settings` of ``env``). The network is built by the checkpoint's learner
    (``algorithm.learner``) from its own ``model`` config, precision included, and sized
    from the specs of the env it will see. Unless ``trust_code``, a checkpoint whose config names a class
    that is neither ccrl's nor an installed plugin's (:mod:`ccrl.training.plugins`) is a
    one-line :class:`CheckpointError`, raised before anything it names is imported."""
    try:
        state = load_checkpoint(path)
    except CheckpointError as error:
        # torch's messages can run over several lines; the first says what went wrong.
        raise CheckpointError(str(error).splitlines()[0].strip()) from None
    not_finite = [name for name, value in state["agent"].items()
                  if value.is_floating_point() and not torch.isfinite(value).all()]
    if not_finite:
        raise CheckpointError(f"{path}: the weights hold NaN or inf ({not_finite[0]}"
                              f"{f' and {len(not_finite) - 1} more' if len(not_finite) > 1 else ''})")
    config = state.get("config") or {}
    if not trust_code:
        check_trusted(config, path, env or EvalEnvConfig())
    sensing = sensor_settings(config, env or EvalEnvConfig(), str(path))
    model = {**vars(ModelConfig()), **config.get("model", {})}
    try:
        learner, _ = learner_settings(config["algorithm"]["learner"])
        check_team_size(learner, sensing.num_robots, path)
        specimen = make_env(SPECIMEN_MAP, 1, sensing)
        acting = make_acting(
            config["algorithm"]["learner"], model=model,
            sizes=sizes_from_specs(specimen.observation_spec, specimen.action_spec),
            device=device)
    except ConfigError as error:
        raise CheckpointError(f"{path}: {error}") from None
    try:
        acting.agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError, TypeError) as error:
        detail = " ".join(str(error).split("\n\t")[1:2] or [str(error)]).strip()
        raise CheckpointError(f"{path}: the weights do not fit the model of its config "
                              f"({detail})") from None
    return acting, config, sensing


def check_team_size(learner: type, num_robots: int, path: Path) -> None:
    """A one-line :class:`CheckpointError` unless the learner class of checkpoint ``path``
    acts for ``num_robots`` robots: a team learner (its ``teams`` attribute true) for two
    or more, any other for one."""
    teams = getattr(learner, "teams", False)
    if teams != (num_robots > 1):
        raise CheckpointError(
            f"{path}: env.num_robots={num_robots}, but its learner "
            f"{learner.__module__}.{learner.__qualname__} acts for "
            f"{'teams of 2 or more robots' if teams else 'one robot'}")


def published_subjects(spec: str, device: str, env: EvalEnvConfig | None = None
                       ) -> list[Subject]:
    """One :class:`Subject` per released network of the paper's authors that ``spec``
    names (``paper:ALGORITHM[:SEED]``, :mod:`ccrl.agent.published`), sensing as they were
    trained (the paper's sampled lidar and agent mark) unless ``env`` sets a key. Their
    rows say ``published``: algorithm ``CCPPO (published)``, never ccrl's ``ccppo``."""
    subjects = []
    for algorithm, seed in published_networks(spec):
        source = f"{SPEC_PREFIX}{algorithm}:{seed}"
        sensing = sensor_settings({"env": TRAINED_ENV}, env or EvalEnvConfig(), source)
        if sensing.num_robots != 1:
            raise ConfigError(f"env.num_robots={sensing.num_robots}: {source} is one "
                              f"robot's network")
        specimen = make_env(SPECIMEN_MAP, 1, sensing)
        agent = load_published_agent(
            algorithm, seed, **sizes_from_specs(specimen.observation_spec, specimen.action_spec))
        actor = ActingPolicy(agent.to(device).eval())
        label = f"{ALGORITHMS[algorithm]} (published)"
        subjects.append(Subject(lambda env, actor=actor: actor, f"{label} seed={seed}", label,
                                seed, source, None, sensing))
    return subjects


def check_trusted(config: dict, path: Path, env: EvalEnvConfig) -> None:
    """A one-line :class:`CheckpointError` naming the first key of the checkpoint's
    ``config`` that names code ccrl does not trust
    (:func:`ccrl.training.plugins.untrusted_code`) and the overrides that accept it; a
    sensing key set in ``env`` replaces the checkpoint's and is not checked."""
    given = tuple(f"env.{key}" for key, _, value in describe_keys(type(env), env)
                  if value is not None)
    untrusted = untrusted_code(config, ignore=given)
    if untrusted:
        key, value = untrusted[0]
        instead = f" or {key}=NAME on the command line" if key.startswith("env.") else ""
        raise CheckpointError(
            f"{path}: {key}={value!r} names code that is neither ccrl's nor an installed "
            f"{PLUGIN_GROUP} entry point; a checkpoint is data, so it is not imported "
            f"(trust_checkpoint_code=true imports it{instead})")


def checkpoint_subjects(spec: Any, device: str, env: EvalEnvConfig | None = None,
                        trust_code: bool = False) -> list[Subject]:
    """One :class:`Subject` per checkpoint named by ``spec`` (see ``checkpoint``), sensing
    as it was trained unless ``env`` sets a key; ``paper:...`` entries give the authors'
    networks (:func:`published_subjects`); ``trust_code`` as in :func:`load_actor`."""
    specs = [spec] if isinstance(spec, (str, Path)) else list(spec)
    # A released network named twice (paper:ccppo and paper:ccppo:11) is evaluated once.
    subjects = list({subject.name: subject for item in specs if is_published_spec(item)
                     for subject in published_subjects(item, device, env)}.values())
    paths = [path for item in specs if not is_published_spec(item)
             for path in find_checkpoints(item)]
    names = {subject.name for subject in subjects}
    for path in paths:
        acting, config, sensing = load_actor(path, device, env, trust_code)
        algorithm = (config.get("algorithm") or {}).get("name", "checkpoint")
        seed = config.get("seed", "")
        name = f"{algorithm} seed={seed}" if seed != "" else algorithm
        if name in names:  # e.g. two sweeps with the same seed: tell them apart by path
            name = f"{name} ({path})"
        names.add(name)
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else None
        subjects.append(Subject(lambda env, policy=acting.policy: policy, name, algorithm,
                                seed, str(path.resolve()), run_dir, sensing,
                                acting.env_transforms))
    return subjects
