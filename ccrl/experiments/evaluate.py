"""``ccrl-evaluate``: generalisation episodes of learned policies and baselines on test maps.

    ccrl-evaluate checkpoint=outputs/ccppo/RUN                 # a run (its last.pt)
    ccrl-evaluate checkpoint=outputs/multirun/SWEEP            # every run of a sweep
    ccrl-evaluate checkpoint=[RUN_A,RUN_B/checkpoints/last.pt] eval.episodes=20 seed=0
    ccrl-evaluate policy=frontier                              # nearest-frontier baseline
    ccrl-evaluate policy=random maps.test=[test/t3_maze,my_map.png]
    ccrl-evaluate checkpoint=RUN env.lidar.range_noise=0.05 env.lidar.dropout=0.1  # noisier
    ccrl-evaluate preset=generated checkpoint=RUN              # held-out generated buildings
    ccrl-evaluate policy=frontier maps.test=[generated:rooms@0.7] maps.benchmark_size=20
    ccrl-evaluate preset=paper checkpoint=paper:ccppo          # the authors' released networks
    ccrl-evaluate checkpoint=RUN video=2     # and GIFs of 2 episodes per map (out_dir/videos)

Each policy explores each map in one batched env of ``eval.episodes`` copies, one episode
per copy (random obstacles and start pose, success threshold 1.0, step limit 300); a copy
that finishes stops counting while the others go on. Learned policies sample their actions
(``eval.greedy=true``: the most likely one). The episodes are seeded by ``seed`` alone, so
every policy (every algorithm, every training seed, the baselines) meets the same obstacles
and start poses on a map: a fixed test set, and paired comparisons.

Generated sets (the generalisation benchmark, docs/GENERATOR.md). An entry
``generated:FEATURES@DIFFICULTY`` of ``maps.test`` is a held-out set of
``maps.benchmark_size`` buildings drawn with generator seed ``maps.benchmark_seed``
(default 1; training pools use 0, and two seeds share no building), each checked solvable
by the frontier planner within ``eval.max_steps`` with ``eval.num_obstacles`` obstacles.
The sets are drawn once per command, before any policy runs, so every policy meets the
same buildings. A set is one batched env of ``eval.episodes`` copies per building: copy
``i`` plays building ``i % M`` (a cyclic :class:`~ccrl.env.map_pool.MapPool`), so every
building gets the same number of episodes, seeded by ``seed`` as on a map. Its row adds
the spread over its buildings (:func:`ccrl.experiments.metrics.building_spread`: the std
and the minimum of the buildings' mean final exploration rates, and the fraction of
buildings explored to 0.95 on average) and ``benchmark_seed``; its episode rows name their
``building``. With two sets or more, one more row, ``map`` = ``all generated sets``, pools
their episodes and buildings (``sets`` says how many). ``preset=generated`` is the
benchmark: four sets, one per feature at difficulty 0.5, 50 buildings of seed 1, 4
episodes each, with the paper's sensing. Memory grows with the copies, since a rollout
keeps every step (about 8 KB per copy and step on these buildings): the preset's commands
peaked at 1.4 to 1.9 GB resident.

Per policy and map (:func:`ccrl.experiments.metrics.summarise`): the final exploration rate, steps to
0.90 / 0.95 (the paper's "exploration steps") / 0.99 with the number of episodes that
reached each, path length (cells moved) and collision rate; written as ``evaluation.csv``,
``evaluation.json`` and ``evaluation_episodes.csv`` (one row per episode) and printed.
Results of a training run's checkpoint also go into that run's directory, where
``ccrl-report`` finds them; all results go into ``out_dir`` (default: the Hydra run
directory). Rows of the same policy, checkpoint and map already in those files are
replaced (two runs whose policies share a name, say two ``ccppo seed=1``, keep their rows
side by side, told apart by ``checkpoint``), so ``out_dir=SWEEP/baselines`` for
``policy=frontier`` and ``policy=random`` puts both baselines beside the learned policies
in the sweep's report. Each row names its test in ``protocol`` (the episode seed and
settings and any sensing override, :func:`evaluation_protocol`), and rows of another test
are never replaced: a run's directory that holds them is left as it was (a warning names
it), and an ``out_dir`` that holds them is a one-line error before any episode runs.

The authors' released networks (:mod:`ccrl.agent.published`): ``checkpoint=paper:ccppo``,
``paper:cppo`` or ``paper:ppo`` evaluates an algorithm's five networks (seeds 1, 11, 30, 80,
90), ``paper:ccppo:11`` one of them; they mix with paths in a list. They sense as they were
trained, with the paper's sampled lidar and agent mark, whatever the preset; a set
``env.*`` key overrides that as it does a checkpoint's (logged), and a beam count the
network cannot read is an error. Their rows name the source: policy ``CCPPO (published)
seed=11``, algorithm ``CCPPO (published)``, checkpoint ``paper:ccppo:11``, so they never
merge with ccrl's ``ccppo`` runs; with ``out_dir=SWEEP/published`` they are one more row of
``ccrl-report SWEEP``'s generalisation table and figure.

Every key, its default and its range are in :class:`EvaluateConfig`. A bad key or value
(a malformed generated entry included), a missing checkpoint, a file that is not a
checkpoint, weights that do not fit the model or a generated set no building of which
passes the check end the command with a one-line error naming it (exit status 2).
"""

from __future__ import annotations

import csv
import dataclasses
import fcntl
import json
import logging
import math
import os
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.envs.utils import RandomPolicy

from ccrl.agent.learner import Acting, make_acting, with_transforms
from ccrl.agent.models import ActingPolicy, sizes_from_specs
from ccrl.agent.published import (
    ALGORITHMS,
    SPEC_PREFIX,
    TRAINED_ENV,
    PublishedSpecError,
    is_published_spec,
    load_published_agent,
    parse_spec,
)
from ccrl.env.builders import EnvSettings, make_env
from ccrl.env.buildings import is_generated_level
from ccrl.env.frontier import FrontierPolicy
from ccrl.env.lidar import LidarConfig
from ccrl.env.map_pool import MapPool
from ccrl.env.maps import load_maps
from ccrl.env.odometry import check_slip
from ccrl.env.video import FrameRecorder, first_copies, write_episode_videos
from ccrl.experiments.metrics import (
    REACH_THRESHOLDS,
    building_spread,
    episode_metrics,
    summarise,
)
from ccrl.training.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from ccrl.training.config import (
    MAX_ENV_COPIES,
    SEED_MAX,
    TEST_MAPS,
    AgentMark,
    ConfigError,
    EnvConfig,
    MapsConfig,
    ModelConfig,
    bounded,
    check_bounds,
    check_generated_levels,
    check_device,
    described,
)
from ccrl.training.levels import generated_pool
from ccrl.training.plugins import PLUGIN_GROUP, untrusted_code

log = logging.getLogger(__name__)

RESULTS_CSV, RESULTS_JSON, EPISODES_CSV = (
    "evaluation.csv", "evaluation.json", "evaluation_episodes.csv")
#: The lock file that evaluations writing into one directory take in turn.
RESULTS_LOCK = ".ccrl-evaluate.lock"
#: A small bundled map whose env shows a checkpoint's network the specs it will see.
SPECIMEN_MAP = "tiny/box"
#: Columns that name a result row; the metrics follow them.
ID_COLUMNS = ("policy", "algorithm", "seed", "checkpoint", "map")
COUNT_COLUMNS = ("eval_seed", "episodes", "episode", "benchmark_seed", "buildings", "sets")
#: The ``map`` of the row over every generated set of a command (two sets or more).
ALL_SETS = "all generated sets"
EPISODE_METRICS = ("explore_rate", *(f"steps_{t}" for t in REACH_THRESHOLDS), "path_length",
                   "collision", "length")


class PolicyKind(Enum):
    """What acts (member names are the config values)."""

    checkpoint = "checkpoint"
    frontier = "frontier"
    random = "random"


@dataclass
class EpisodesConfig:
    episodes: int = bounded(20, ge=1, le=MAX_ENV_COPIES, help="Copies per map, one episode "
                                                              "each (the paper: 20 per "
                                                              "training seed)")
    max_steps: int = bounded(300, ge=1, help="Step limit of an episode")
    success_threshold: float = bounded(1.0, gt=0.0, le=1.0, help="Exploration rate that "
                                       "ends an episode with success")
    num_obstacles: int = bounded(4, ge=0, help="Random single-cell obstacles per episode")
    greedy: bool = described(False, "The most likely action instead of a sample (learned "
                                    "policies only)")


@dataclass
class SensorOverrides:
    """``env.lidar.*`` of the training config; unset keys keep the checkpoint's."""

    model: str | None = described(None, "Lidar model (exact, sampled, package.module:Class); "
                                        "null: the checkpoint's")
    num_beams: int | None = described(None, "Beams; null: the checkpoint's (must fit its "
                                            "network)")
    step_deg: float | None = described(None, "Degrees between beams; null: the checkpoint's")
    max_range: float | None = described(None, "Range in cells; null: the checkpoint's")
    range_noise: float | None = described(None, "Std of Gaussian noise on each reading, as a "
                                                "fraction of max_range; null: the checkpoint's")
    dropout: float | None = described(None, "Probability a beam reads max range (no echo); "
                                            "null: the checkpoint's")


@dataclass
class EvalEnvConfig:
    """The sensor and state a policy sees. Unset (null) keys: a checkpoint's own settings,
    or ccrl's defaults for the baselines; a set key overrides the checkpoint's (logged)."""

    lidar: SensorOverrides = field(default_factory=SensorOverrides)
    agent_mark: AgentMark | None = described(None, "GEM agent mark (centre, paper); null: "
                                                   "the checkpoint's")
    odometry_slip: float | None = described(None, "Probability a forward move is miscounted "
                                                  "by a cell; null: the checkpoint's")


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


# -- episodes ---------------------------------------------------------------------------
def make_eval_env(map_spec: str | MapPool, config: EpisodesConfig, seed: int,
                  sensing: EnvSettings = EnvSettings()) -> EnvBase:
    """The batched evaluation env: ``sensing`` (the policy's sensor and state) with the
    episodes of ``config``, plus the raw keys planners read. A pool (a generated set) gets
    ``config.episodes`` copies per map, which a cyclic pool shares out evenly."""
    settings = sensing.replace(success_threshold=config.success_threshold,
                               max_steps=config.max_steps, num_obstacles=config.num_obstacles)
    copies = config.episodes * (len(map_spec) if isinstance(map_spec, MapPool) else 1)
    return make_env(map_spec, copies, settings, seed=seed, keep_raw=True)


def run_episodes(env: EnvBase, policy: Callable, max_steps: int,
                 recorder: FrameRecorder | None = None) -> TensorDictBase:
    """One episode in every copy of ``env``: the rollout, ``[copies, T]``; ``recorder``
    takes the frames of its copies (the same reset and steps as without it).

    TorchRL's rollout with ``break_when_all_done`` freezes a copy's entries at its first
    ``done`` (later ones repeat that step) and ends when every copy is done, so no copy
    starts a second episode. The simulator still steps the finished copies (its state
    moves on), so a picture of a final state needs a one-copy env, as ``ccrl-report`` uses.
    """
    with torch.no_grad():
        recording = {} if recorder is None else recorder.rollout_kwargs(env)
        rollout = env.rollout(max_steps, policy, break_when_any_done=False,
                              break_when_all_done=True, auto_cast_to_device=True, **recording)
        if recorder is not None:
            recorder(env)  # the frame after the last step
        return rollout


def rollout_metrics(rollout: TensorDictBase) -> dict[str, np.ndarray]:
    """:func:`ccrl.experiments.metrics.episode_metrics` of a :func:`run_episodes` rollout."""
    following = rollout["next"]
    return episode_metrics(
        initial_rate=rollout["explore_rate"][:, 0].numpy(),
        rates=following["explore_rate"].numpy(),
        actions=rollout["action"].numpy(),
        collision=following["collision"].squeeze(-1).numpy(),
        done=following["done"].squeeze(-1).numpy(),
    )


def evaluate_on_map(subject: Subject, map_spec: str | MapPool, config: EpisodesConfig,
                    seed: int, recorder: FrameRecorder | None = None
                    ) -> tuple[dict[str, np.ndarray], TensorDictBase, EnvBase]:
    """Per-episode metrics of one policy on one map or one pool, with the rollout and its
    env; the rollout's ``map_index`` says which map of a pool each copy played. A
    ``recorder`` takes the frames of its first copies' episodes."""
    env = with_transforms(make_eval_env(map_spec, config, seed, subject.sensing),
                          subject.env_transforms())
    torch.manual_seed(seed)  # sampled and random actions: the same whatever ran before
    exploration = ExplorationType.DETERMINISTIC if config.greedy else ExplorationType.RANDOM
    with set_exploration_type(exploration):
        rollout = run_episodes(env, subject.make_policy(env), config.max_steps, recorder)
    return rollout_metrics(rollout), rollout, env


# -- policies -----------------------------------------------------------------------------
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
    """The lidar, agent mark and odometry slip to evaluate with: a training config's ``env`` keys
    (``trained``, a config dict; ccrl's defaults where it has none), each replaced by a set
    key of ``overrides`` (logged when it differs from the training value)."""
    env = OmegaConf.merge(OmegaConf.structured(EnvConfig), {
        key: value for key, value in (trained.get("env") or {}).items()
        if key in ("lidar", "agent_mark", "odometry_slip")})
    settings = {f"lidar.{key}": value for key, value in env.lidar.items()}
    settings["agent_mark"] = env.agent_mark
    settings["odometry_slip"] = env.odometry_slip
    chosen = {f"lidar.{spec.name}": getattr(overrides.lidar, spec.name)
              for spec in dataclasses.fields(SensorOverrides)}
    chosen["agent_mark"] = overrides.agent_mark
    chosen["odometry_slip"] = overrides.odometry_slip
    for key, value in chosen.items():
        if value is None:
            continue
        if value != settings[key] and trained:
            log.warning("%s: evaluating with env.%s=%s; it was trained with %s", source, key,
                        _plain(value), _plain(settings[key]))
        settings[key] = value
    if settings["lidar.num_beams"] != env.lidar.num_beams and trained:
        raise ConfigError(f"env.lidar.num_beams={settings['lidar.num_beams']} does not fit "
                          f"{source}: its network reads {env.lidar.num_beams} beams")
    try:
        lidar = LidarConfig(**{key.removeprefix("lidar."): _plain(value)
                               for key, value in settings.items() if key.startswith("lidar.")})
    except ValueError as error:
        raise ConfigError(f"env.{error}") from None
    try:
        slip = check_slip(settings["odometry_slip"])
    except ValueError as error:
        raise ConfigError(f"env.{error}") from None
    return EnvSettings(lidar=lidar, agent_mark=_plain(settings["agent_mark"]),
                       odometry_slip=slip)


def _plain(value):
    return value.value if isinstance(value, Enum) else value


def baseline(kind: PolicyKind, env: EvalEnvConfig | None = None) -> Subject:
    """The random (uniform over the 3 actions) or the nearest-frontier policy, sensing with
    ``env``'s lidar and agent mark (ccrl's defaults where unset)."""
    sensing = sensor_settings({}, env or EvalEnvConfig(), kind.value)
    if kind is PolicyKind.frontier:
        return Subject(lambda env: FrontierPolicy(), "frontier", "frontier", sensing=sensing)
    return Subject(lambda env: RandomPolicy(env.full_action_spec), "random", "random",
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
    specimen = make_env(SPECIMEN_MAP, 1, sensing)
    try:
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


def published_subjects(spec: str, device: str, env: EvalEnvConfig | None = None
                       ) -> list[Subject]:
    """One :class:`Subject` per released network of the paper's authors that ``spec``
    names (``paper:ALGORITHM[:SEED]``, :mod:`ccrl.agent.published`), sensing as they were
    trained (the paper's sampled lidar and agent mark) unless ``env`` sets a key. Their
    rows say ``published``: algorithm ``CCPPO (published)``, never ccrl's ``ccppo``."""
    subjects = []
    for algorithm, seed in _published_networks(spec):
        source = f"{SPEC_PREFIX}{algorithm}:{seed}"
        sensing = sensor_settings({"env": TRAINED_ENV}, env or EvalEnvConfig(), source)
        specimen = make_env(SPECIMEN_MAP, 1, sensing)
        agent = load_published_agent(
            algorithm, seed, **sizes_from_specs(specimen.observation_spec, specimen.action_spec))
        actor = ActingPolicy(agent.to(device).eval())
        label = f"{ALGORITHMS[algorithm]} (published)"
        subjects.append(Subject(lambda env, actor=actor: actor, f"{label} seed={seed}", label,
                                seed, source, None, sensing))
    return subjects


def _published_networks(spec: str) -> list[tuple[str, int]]:
    try:
        return parse_spec(spec)
    except PublishedSpecError as error:
        raise ConfigError(str(error)) from None


def check_trusted(config: dict, path: Path, env: EvalEnvConfig) -> None:
    """A one-line :class:`CheckpointError` naming the first key of the checkpoint's
    ``config`` that names code ccrl does not trust
    (:func:`ccrl.training.plugins.untrusted_code`) and the overrides that accept it; a
    sensing key set in ``env`` replaces the checkpoint's and is not checked."""
    given = ("env.lidar.model",) if env.lidar.model is not None else ()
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


# -- output -------------------------------------------------------------------------------
def _read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def write_csv(path: Path, rows: list[dict]) -> None:
    """``rows`` as a CSV file whose columns are every key of any row, in first-seen order;
    written beside ``path`` and renamed into place, so a reader never meets half a file."""
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    partial = path.with_name(f"{path.name}.{os.getpid()}.partial")
    with partial.open("w", newline="") as file:
        writer = csv.DictWriter(file, columns)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(partial, path)


@contextmanager
def results_lock(out_dir: Path):
    """Holds ``out_dir``'s results lock (an exclusive ``flock`` on :data:`RESULTS_LOCK`,
    released by the kernel if the holder dies), so that evaluations writing into one
    directory at once merge their rows one after the other."""
    with open(out_dir / RESULTS_LOCK, "a") as file:
        fcntl.flock(file, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(file, fcntl.LOCK_UN)


def _json_value(key: str, value: str) -> Any:
    """CSV text back to JSON: names as text (a numeric seed as a number), counts as
    integers, metrics as floats; NaN and missing values as null."""
    if key in ID_COLUMNS or key == "protocol":
        return int(value) if key == "seed" and value.lstrip("-").isdigit() else value
    if value == "":
        return None
    if key in COUNT_COLUMNS or key.startswith("reached_"):
        return int(float(value))
    number = float(value)
    return None if math.isnan(number) else number


def _row_key(row: dict) -> tuple[str, str, str]:
    """What a row is of: (policy, checkpoint, map). A file written before rows named their
    checkpoint counts it as ""."""
    return str(row["policy"]), str(row.get("checkpoint") or ""), str(row["map"])


def write_results(out_dir: Path, results: list[dict], episodes: list[dict]) -> None:
    """Merge summary and per-episode rows into ``out_dir``'s three files: rows of the
    same (policy, checkpoint, map) are replaced, others kept. Concurrent calls on one
    directory (two ``ccrl-evaluate`` runs) keep both's rows (:func:`results_lock`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    new = {_row_key(row) for row in results}
    with results_lock(out_dir):  # another evaluation's read-merge-write waits for ours
        for name, rows in ((RESULTS_CSV, results), (EPISODES_CSV, episodes)):
            kept = [row for row in _read_rows(out_dir / name) if _row_key(row) not in new]
            write_csv(out_dir / name, kept + rows)
        merged = [{key: _json_value(key, value) for key, value in row.items()}
                  for row in _read_rows(out_dir / RESULTS_CSV)]
        partial = out_dir / f"{RESULTS_JSON}.{os.getpid()}.partial"
        partial.write_text(json.dumps(merged, indent=2) + "\n")
        os.replace(partial, out_dir / RESULTS_JSON)


def evaluation_protocol(config: EvaluateConfig) -> str:
    """What makes two evaluations of one policy on one map the same test: the episodes'
    seed and settings, and every sensing override (the checkpoint's own sensing is the same
    for the same checkpoint). Recorded in each row, so that rows of another test are never
    replaced by this one's."""
    episodes = dataclasses.asdict(config.eval)
    sensing = {f"lidar.{key}": value for key, value in dataclasses.asdict(config.env.lidar).items()
               if value is not None}
    sensing.update({key: getattr(config.env, key) for key in ("agent_mark", "odometry_slip")
                    if getattr(config.env, key) is not None})
    if any(is_generated_level(spec) for spec in config.maps.test):
        sensing.update(benchmark_size=config.maps.benchmark_size,
                       benchmark_seed=config.maps.benchmark_seed)
    parts = {"seed": config.seed, **episodes, **sensing}
    return " ".join(f"{key}={_plain_text(value)}" for key, value in parts.items())


def _plain_text(value) -> str:
    return value.value if isinstance(value, Enum) else str(value)


def _row_protocol(row: dict) -> str:
    """A row's protocol; a row written before rows named it gives its seed and episodes,
    the part of the protocol it records and the start of every protocol ("" if it records
    neither)."""
    if row.get("protocol"):
        return row["protocol"]
    if not (row.get("eval_seed") and row.get("episodes")):
        return ""
    return f"seed={int(float(row['eval_seed']))} episodes={int(float(row['episodes']))}"


def _same_test(old: dict, protocol: str) -> bool:
    """Whether ``old`` (a summary row) comes from the test ``protocol`` describes, as far as
    it records its own; a row that records nothing counts as the same, as before."""
    recorded = _row_protocol(old)
    if old.get("protocol"):
        return recorded == protocol
    return not recorded or protocol.startswith(f"{recorded} ")


def protocol_clash(out_dir: Path, keys: list[tuple[str, str, str]], protocol: str) -> str | None:
    """Where ``out_dir``'s ``evaluation.csv`` holds a row of one of ``keys`` (policy,
    checkpoint, map) from another test than ``protocol``, which writing there would replace:
    ``"holds POLICY on MAP from another test (...)"``, else None."""
    wanted = set(keys)
    for old in _read_rows(out_dir / RESULTS_CSV):
        key = _row_key(old)
        if key in wanted and not _same_test(old, protocol):
            return (f"holds {key[0]} on {key[2]} from another test "
                    f"({_row_protocol(old)}; this one: {protocol})")
    return None


def mean_std_text(row: dict, name: str, digits: int) -> str:
    """``"mean +- std"`` of a summary row's ``name``; "-" where nothing was measured."""
    mean, std = row[f"{name}_mean"], row[f"{name}_std"]
    return "-" if math.isnan(mean) else f"{mean:.{digits}f} +- {std:.{digits}f}"


def steps_text(row: dict, threshold: str) -> str:
    """Steps to exploration rate 0.<threshold> of a summary row: mean +- std over the
    episodes that reached it, with (reached / episodes)."""
    return (f"{mean_std_text(row, f'steps_{threshold}', 1)} "
            f"({row[f'reached_{threshold}']}/{row['episodes']})")


def buildings_text(row: dict) -> str:
    """A generated set's spread over its buildings: the std and the smallest of the
    buildings' mean exploration rates, and the fraction of buildings explored to 0.95 on
    average; "-" for a map."""
    if "buildings" not in row:
        return "-"
    return (f"std {row['building_explore_rate_std']:.3f}, min "
            f"{row['building_explore_rate_min']:.3f}, {row['buildings_explored_95']:.0%} of "
            f"{row['buildings']} >= 0.95")


def format_table(results: list[dict]) -> str:
    """The summary rows as a fixed-width text table: mean +- std; steps over the episodes
    that reached the rate, with (reached / episodes); for generated sets, the spread over
    their buildings (:func:`buildings_text`), in a column of its own when there are any."""
    spread = any("buildings" in row for row in results)
    header = ["policy", "map", "explore rate",
              *(f"steps to 0.{t}" for t in ("95", "90", "99")), "path length", "collisions",
              *(["per building"] if spread else [])]
    lines = [header]
    for row in results:
        steps = [steps_text(row, t) for t in ("95", "90", "99")]
        lines.append([row["policy"], row["map"], mean_std_text(row, "explore_rate", 3), *steps,
                      mean_std_text(row, "path_length", 1), f"{row['collision_rate']:.2f}",
                      *([buildings_text(row)] if spread else [])])
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(header))]
    return "\n".join("  ".join(str(cell).ljust(width) for cell, width in zip(line, widths))
                     .rstrip() for line in lines)


# -- command ------------------------------------------------------------------------------
def load_test_maps(config: EvaluateConfig) -> list[str | MapPool]:
    """``maps.test`` ready to evaluate on: each map checked (its spec is kept), each
    generated entry drawn as its held-out set, a cyclic pool of ``maps.benchmark_size``
    buildings of ``maps.benchmark_seed`` solvable within ``eval.max_steps``. Drawn once, so
    that every policy meets the same buildings."""
    plain = [spec for spec in config.maps.test if not is_generated_level(spec)]
    load_maps(plain, num_obstacles=config.eval.num_obstacles)
    if any(map(is_generated_level, config.maps.test)) \
            and config.maps.benchmark_seed == MapsConfig().generator_seed:
        log.warning("maps.benchmark_seed=%d is the training pools' default generator seed: "
                    "the generated sets hold ccrl-train's own buildings",
                    config.maps.benchmark_seed)
    return [generated_pool(spec, size=config.maps.benchmark_size,
                           seed=config.maps.benchmark_seed,
                           num_obstacles=config.eval.num_obstacles,
                           max_steps=config.eval.max_steps, assignment="cyclic")
            if is_generated_level(spec) else spec for spec in config.maps.test]


def evaluate(subjects: list[Subject], config: EvaluateConfig,
             test_maps: list[str | MapPool] | None = None, video_dir: Path | None = None
             ) -> tuple[list[dict], list[dict]]:
    """Summary rows and per-episode rows of every subject on every map of ``test_maps``
    (default: :func:`load_test_maps`). A generated set's row adds the spread over its
    buildings (:func:`ccrl.experiments.metrics.building_spread`), its episodes name their
    building, and with two sets or more a row :data:`ALL_SETS` pools them. With
    ``config.video`` and a ``video_dir``, the first ``config.video`` episodes of each
    subject on each map go there as GIFs (:mod:`ccrl.env.video`)."""
    test_maps = load_test_maps(config) if test_maps is None else test_maps
    num_sets = sum(isinstance(test, MapPool) for test in test_maps)
    results, episodes = [], []
    for subject in subjects:
        pooled: list[tuple[dict, np.ndarray, int]] = []  # a set's metrics, buildings, size
        for test in test_maps:
            recorder = (FrameRecorder(first_copies(config.video))
                        if config.video and video_dir else None)
            metrics, rollout, _ = evaluate_on_map(subject, test, config.eval, config.seed,
                                                  recorder)
            ids = {"policy": subject.name, "algorithm": subject.algorithm,
                   "seed": subject.seed, "checkpoint": subject.checkpoint,
                   "map": test.name if isinstance(test, MapPool) else test,
                   "eval_seed": config.seed, "protocol": evaluation_protocol(config)}
            if recorder is not None:
                write_episode_videos(video_dir, subject.name, ids["map"],
                                     recorder.episodes(metrics["length"]))
            row, buildings = summarise(metrics), []
            if isinstance(test, MapPool):
                played = rollout["map_index"][:, 0].numpy()
                pooled.append((metrics, played, len(test)))
                row.update(benchmark_seed=config.maps.benchmark_seed,
                           **building_spread(metrics["explore_rate"], played, len(test)))
                buildings = [test.names[index] for index in played]
            results.append({**ids, **row})
            episodes += [{**ids, "episode": index,
                          **({"building": buildings[index]} if buildings else {}),
                          **{name: float(metrics[name][index]) for name in EPISODE_METRICS}}
                         for index in range(len(metrics["explore_rate"]))]
        if num_sets >= 2:
            results.append(_all_sets_row(results[-1], pooled, config.maps.benchmark_seed))
    return results, episodes


def _all_sets_row(last: dict, pooled: list[tuple[dict, np.ndarray, int]],
                  benchmark_seed: int) -> dict:
    """The :data:`ALL_SETS` row of one subject: its episodes of every set as one, the
    buildings of each set numbered after those of the sets before."""
    metrics = {name: np.concatenate([part[name] for part, _, _ in pooled])
               for name in pooled[0][0]}
    offsets = np.cumsum([0] + [size for _, _, size in pooled])
    played = np.concatenate([maps + offset for (_, maps, _), offset in zip(pooled, offsets)])
    ids = {key: last[key] for key in (*ID_COLUMNS, "eval_seed", "protocol")}
    return {**ids, "map": ALL_SETS, **summarise(metrics), "benchmark_seed": benchmark_seed,
            **building_spread(metrics["explore_rate"], played, int(offsets[-1])),
            "sets": len(pooled)}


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
        _published_networks(spec)
    check_device(config.device)
    if config.video > config.eval.episodes:
        raise ConfigError(f"video={config.video} exceeds eval.episodes={config.eval.episodes}: "
                          f"a video is one of the evaluation's episodes")


def check_writable(out_dir: Path) -> None:
    """A one-line :class:`ConfigError` naming ``out_dir`` unless files can be made in it
    (made if missing): found before any episode runs rather than after the last."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=out_dir).close()
    except OSError as error:
        raise ConfigError(f"out_dir: cannot write in {out_dir} "
                          f"({error.strerror or type(error).__name__})") from None


def run(config: EvaluateConfig, default_out: str | Path) -> list[dict]:
    """Evaluate as configured, write the files, print the table; returns the summary rows."""
    check_config(config)
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    # Every map checked (and every set drawn) before the first is evaluated: a bad last
    # map fails at once.
    test_maps = load_test_maps(config)
    if config.policy is PolicyKind.checkpoint:
        subjects = checkpoint_subjects(config.checkpoint, config.device, config.env,
                                       config.trust_checkpoint_code)
    else:
        subjects = [baseline(config.policy, config.env)]
    # Nothing already written is lost: rows of another test (another episode seed, episode
    # settings or sensing) are never replaced. For out_dir that is an error before any
    # episode runs; a run's own directory is left as it was, with a warning.
    out_dir = Path(config.out_dir) if config.out_dir else Path(default_out)
    check_writable(out_dir)
    protocol = evaluation_protocol(config)
    names = [test.name if isinstance(test, MapPool) else test for test in test_maps]

    def keys(chosen: list[Subject]) -> list[tuple[str, str, str]]:
        return [(subject.name, subject.checkpoint or "", name)
                for subject in chosen for name in names]

    clash = protocol_clash(out_dir, keys(subjects), protocol)
    if clash:
        raise ConfigError(f"out_dir: {out_dir / RESULTS_CSV} {clash}; choose another out_dir")
    results, episodes = evaluate(subjects, config, test_maps, video_dir=out_dir)
    write_results(out_dir, results, episodes)
    for subject in subjects:
        if subject.run_dir is None or subject.run_dir.resolve() == out_dir.resolve():
            continue
        clash = protocol_clash(subject.run_dir, keys([subject]), protocol)
        if clash:
            log.warning("%s left as it was: it %s; these results are in %s only",
                        subject.run_dir / RESULTS_CSV, clash, out_dir)
            continue
        write_results(subject.run_dir,
                      [row for row in results if row["policy"] == subject.name],
                      [row for row in episodes if row["policy"] == subject.name])
    print(format_table(results))
    print(f"results: {(out_dir / RESULTS_CSV).resolve()}")
    return results
