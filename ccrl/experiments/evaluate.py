"""``ccrl-evaluate``: generalisation episodes of learned policies and baselines on test maps.

    ccrl-evaluate checkpoint=outputs/ccppo/RUN                 # a run (its last.pt)
    ccrl-evaluate checkpoint=outputs/multirun/SWEEP            # every run of a sweep
    ccrl-evaluate checkpoint=[RUN_A,RUN_B/checkpoints/last.pt] eval.episodes=20 seed=0
    ccrl-evaluate policy=frontier                              # nearest-frontier baseline
    ccrl-evaluate policy=random maps.test=[test/t3_maze,my_map.png]
    ccrl-evaluate checkpoint=RUN env.lidar.range_noise=0.05 env.lidar.dropout=0.1  # noisier

Each policy explores each map in one batched env of ``eval.episodes`` copies, one episode
per copy (random obstacles and start pose, success threshold 1.0, step limit 300); a copy
that finishes stops counting while the others go on. Learned policies sample their actions
(``eval.greedy=true``: the most likely one). The episodes are seeded by ``seed`` alone, so
every policy (every algorithm, every training seed, the baselines) meets the same obstacles
and start poses on a map: a fixed test set, and paired comparisons.

Per policy and map (:func:`ccrl.experiments.metrics.summarise`): the final exploration rate, steps to
0.90 / 0.95 (the paper's "exploration steps") / 0.99 with the number of episodes that
reached each, path length (cells moved) and collision rate; written as ``evaluation.csv``,
``evaluation.json`` and ``evaluation_episodes.csv`` (one row per episode) and printed.
Results of a training run's checkpoint also go into that run's directory, where
``ccrl-report`` finds them; all results go into ``out_dir`` (default: the Hydra run
directory). Rows of the same policy and map already in those files are replaced, so
``out_dir=SWEEP/baselines`` for ``policy=frontier`` and ``policy=random`` puts both
baselines beside the learned policies in the sweep's report.

Every key, its default and its range are in :class:`EvaluateConfig`. A bad key or value,
a missing checkpoint, a file that is not a checkpoint or weights that do not fit the model
end the command with a one-line error naming it (exit status 2).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
from collections.abc import Callable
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

from ccrl.agent.models import ActingPolicy, make_agent, sizes_from_specs
from ccrl.env.builders import EnvSettings, make_env
from ccrl.env.lidar import LidarConfig
from ccrl.env.maps import load_maps
from ccrl.env.frontier import FrontierPolicy
from ccrl.experiments.metrics import REACH_THRESHOLDS, episode_metrics, summarise
from ccrl.training.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from ccrl.training.config import (
    TEST_MAPS,
    AgentMark,
    ConfigError,
    EnvConfig,
    ModelConfig,
    Precision,
    bounded,
    check_bounds,
    check_device,
    described,
)

log = logging.getLogger(__name__)

RESULTS_CSV, RESULTS_JSON, EPISODES_CSV = (
    "evaluation.csv", "evaluation.json", "evaluation_episodes.csv")
#: A small bundled map whose env shows a checkpoint's network the specs it will see.
SPECIMEN_MAP = "tiny/box"
#: Columns that name a result row; the metrics follow them.
ID_COLUMNS = ("policy", "algorithm", "seed", "checkpoint", "map")
COUNT_COLUMNS = ("eval_seed", "episodes", "episode")
EPISODE_METRICS = ("explore_rate", *(f"steps_{t}" for t in REACH_THRESHOLDS), "path_length",
                   "collision", "length")


class PolicyKind(Enum):
    """What acts (member names are the config values)."""

    checkpoint = "checkpoint"
    frontier = "frontier"
    random = "random"


@dataclass
class EpisodesConfig:
    episodes: int = bounded(20, ge=1, help="Copies per map, one episode each (the paper: 20 "
                                           "per training seed)")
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


@dataclass
class EvalMapsConfig:
    test: list[str] = described(list(TEST_MAPS), "Maps to evaluate on: bundled names or "
                                                 "map files")


@dataclass
class EvaluateConfig:
    policy: PolicyKind = described(PolicyKind.checkpoint, "checkpoint (a trained policy), "
                                   "frontier or random")
    checkpoint: Any = described(None, "With policy=checkpoint: a checkpoint file, a run or "
                                      "sweep directory, or a list of these")
    maps: EvalMapsConfig = field(default_factory=EvalMapsConfig)
    eval: EpisodesConfig = field(default_factory=EpisodesConfig)
    env: EvalEnvConfig = field(default_factory=EvalEnvConfig)
    seed: int = described(0, "Seed of the episodes (obstacles, start poses) and of sampled "
                             "actions")
    device: str = described("cpu", "Device of the learned network; the simulator runs on "
                                   "the CPU")
    #: Evaluation steps small batches, where more threads mostly wait on each other: on a
    #: shared 2-core machine 1 thread ran the frontier baseline 8x faster than 2.
    num_threads: int = bounded(1, ge=0, help="torch threads (0: torch's default, all cores)")
    out_dir: str | None = described(None, "Where all results go besides the runs' own "
                                          "directories (null: Hydra's run directory)")


ConfigStore.instance().store(name="evaluate_base", node=EvaluateConfig)


# -- episodes ---------------------------------------------------------------------------
def make_eval_env(map_spec: str, config: EpisodesConfig, seed: int,
                  sensing: EnvSettings = EnvSettings()) -> EnvBase:
    """The batched evaluation env: ``sensing`` (the policy's sensor and state) with the
    episodes of ``config``, plus the raw keys planners read."""
    settings = sensing.replace(success_threshold=config.success_threshold,
                               max_steps=config.max_steps, num_obstacles=config.num_obstacles)
    return make_env(map_spec, config.episodes, settings, seed=seed, keep_raw=True)


def run_episodes(env: EnvBase, policy: Callable, max_steps: int) -> TensorDictBase:
    """One episode in every copy of ``env``: the rollout, ``[copies, T]``.

    TorchRL's rollout with ``break_when_all_done`` freezes a copy's entries at its first
    ``done`` (later ones repeat that step) and ends when every copy is done, so no copy
    starts a second episode. The simulator still steps the finished copies (its state
    moves on), so a picture of a final state needs a one-copy env, as ``ccrl-report`` uses.
    """
    with torch.no_grad():
        return env.rollout(max_steps, policy, break_when_any_done=False,
                           break_when_all_done=True, auto_cast_to_device=True)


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


def evaluate_on_map(subject: Subject, map_spec: str, config: EpisodesConfig, seed: int
                    ) -> tuple[dict[str, np.ndarray], TensorDictBase, EnvBase]:
    """Per-episode metrics of one policy on one map, with the rollout and its env."""
    env = make_eval_env(map_spec, config, seed, subject.sensing)
    torch.manual_seed(seed)  # sampled and random actions: the same whatever ran before
    exploration = ExplorationType.DETERMINISTIC if config.greedy else ExplorationType.RANDOM
    with set_exploration_type(exploration):
        rollout = run_episodes(env, subject.make_policy(env), config.max_steps)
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


def sensor_settings(trained: dict, overrides: EvalEnvConfig, source: str) -> EnvSettings:
    """The lidar and agent mark to evaluate with: a training config's ``env`` keys
    (``trained``, a config dict; ccrl's defaults where it has none), each replaced by a set
    key of ``overrides`` (logged when it differs from the training value)."""
    env = OmegaConf.merge(OmegaConf.structured(EnvConfig), {
        key: value for key, value in (trained.get("env") or {}).items()
        if key in ("lidar", "agent_mark")})
    settings = {f"lidar.{key}": value for key, value in env.lidar.items()}
    settings["agent_mark"] = env.agent_mark
    chosen = {f"lidar.{spec.name}": getattr(overrides.lidar, spec.name)
              for spec in dataclasses.fields(SensorOverrides)}
    chosen["agent_mark"] = overrides.agent_mark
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
    return EnvSettings(lidar=lidar, agent_mark=_plain(settings["agent_mark"]))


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


def load_actor(path: Path, device: str = "cpu", env: EvalEnvConfig | None = None
               ) -> tuple[torch.nn.Module, dict, EnvSettings]:
    """The acting policy of a training checkpoint, the checkpoint's config dict and the
    sensing it acts with (:func:`sensor_settings` of ``env``). The network is built from
    the checkpoint's own ``model`` config, precision included, and sized from the specs
    of the env it will see."""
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
    sensing = sensor_settings(config, env or EvalEnvConfig(), str(path))
    model = {**vars(ModelConfig()), **config.get("model", {})}
    precision = Precision(model["precision"]).value  # an enum default or a saved string
    specimen = make_env(SPECIMEN_MAP, 1, sensing)
    agent = make_agent(map_encoder=model["map_encoder"], sensor_encoder=model["sensor_encoder"],
                       channels=model["channels"], hidden_size=model["hidden_size"],
                       precision=precision,
                       **sizes_from_specs(specimen.observation_spec, specimen.action_spec))
    try:
        agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError, TypeError) as error:
        detail = " ".join(str(error).split("\n\t")[1:2] or [str(error)]).strip()
        raise CheckpointError(f"{path}: the weights do not fit the model of its config "
                              f"({detail})") from None
    return ActingPolicy(agent.to(device).eval()), config, sensing


def checkpoint_subjects(spec: Any, device: str, env: EvalEnvConfig | None = None
                        ) -> list[Subject]:
    """One :class:`Subject` per checkpoint named by ``spec`` (see ``checkpoint``), sensing
    as it was trained unless ``env`` sets a key."""
    specs = [spec] if isinstance(spec, (str, Path)) else list(spec)
    paths = [path for item in specs for path in find_checkpoints(item)]
    subjects, names = [], set()
    for path in paths:
        actor, config, sensing = load_actor(path, device, env)
        algorithm = (config.get("algorithm") or {}).get("name", "checkpoint")
        seed = config.get("seed", "")
        name = f"{algorithm} seed={seed}" if seed != "" else algorithm
        if name in names:  # e.g. two sweeps with the same seed: tell them apart by path
            name = f"{name} ({path})"
        names.add(name)
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else None
        subjects.append(Subject(lambda env, actor=actor: actor, name, algorithm, seed,
                                str(path.resolve()), run_dir, sensing))
    return subjects


# -- output -------------------------------------------------------------------------------
def _read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def write_csv(path: Path, rows: list[dict]) -> None:
    """``rows`` as a CSV file whose columns are every key of any row, in first-seen order."""
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    with path.open("w", newline="") as file:
        writer = csv.DictWriter(file, columns)
        writer.writeheader()
        writer.writerows(rows)


def _json_value(key: str, value: str) -> Any:
    """CSV text back to JSON: names as text (a numeric seed as a number), counts as
    integers, metrics as floats; NaN and missing values as null."""
    if key in ID_COLUMNS:
        return int(value) if key == "seed" and value.lstrip("-").isdigit() else value
    if value == "":
        return None
    if key in COUNT_COLUMNS or key.startswith("reached_"):
        return int(float(value))
    number = float(value)
    return None if math.isnan(number) else number


def write_results(out_dir: Path, results: list[dict], episodes: list[dict]) -> None:
    """Merge summary and per-episode rows into ``out_dir``'s three files: rows of the
    same (policy, map) are replaced, others kept."""
    out_dir.mkdir(parents=True, exist_ok=True)
    new = {(str(row["policy"]), str(row["map"])) for row in results}
    for name, rows in ((RESULTS_CSV, results), (EPISODES_CSV, episodes)):
        kept = [row for row in _read_rows(out_dir / name)
                if (row["policy"], row["map"]) not in new]
        write_csv(out_dir / name, kept + rows)
    merged = [{key: _json_value(key, value) for key, value in row.items()}
              for row in _read_rows(out_dir / RESULTS_CSV)]
    (out_dir / RESULTS_JSON).write_text(json.dumps(merged, indent=2) + "\n")


def mean_std_text(row: dict, name: str, digits: int) -> str:
    """``"mean +- std"`` of a summary row's ``name``; "-" where nothing was measured."""
    mean, std = row[f"{name}_mean"], row[f"{name}_std"]
    return "-" if math.isnan(mean) else f"{mean:.{digits}f} +- {std:.{digits}f}"


def steps_text(row: dict, threshold: str) -> str:
    """Steps to exploration rate 0.<threshold> of a summary row: mean +- std over the
    episodes that reached it, with (reached / episodes)."""
    return (f"{mean_std_text(row, f'steps_{threshold}', 1)} "
            f"({row[f'reached_{threshold}']}/{row['episodes']})")


def format_table(results: list[dict]) -> str:
    """The summary rows as a fixed-width text table: mean +- std; steps over the episodes
    that reached the rate, with (reached / episodes)."""
    header = ["policy", "map", "explore rate",
              *(f"steps to 0.{t}" for t in ("95", "90", "99")), "path length", "collisions"]
    lines = [header]
    for row in results:
        steps = [steps_text(row, t) for t in ("95", "90", "99")]
        lines.append([row["policy"], row["map"], mean_std_text(row, "explore_rate", 3), *steps,
                      mean_std_text(row, "path_length", 1), f"{row['collision_rate']:.2f}"])
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(header))]
    return "\n".join("  ".join(str(cell).ljust(width) for cell, width in zip(line, widths))
                     .rstrip() for line in lines)


# -- command ------------------------------------------------------------------------------
def evaluate(subjects: list[Subject], config: EvaluateConfig) -> tuple[list[dict], list[dict]]:
    """Summary rows and per-episode rows of every subject on every map."""
    results, episodes = [], []
    for subject in subjects:
        for map_spec in config.maps.test:
            metrics = evaluate_on_map(subject, map_spec, config.eval, config.seed)[0]
            ids = {"policy": subject.name, "algorithm": subject.algorithm,
                   "seed": subject.seed, "checkpoint": subject.checkpoint, "map": map_spec,
                   "eval_seed": config.seed}
            results.append({**ids, **summarise(metrics)})
            episodes += [{**ids, "episode": index,
                          **{name: float(metrics[name][index]) for name in EPISODE_METRICS}}
                         for index in range(len(metrics["explore_rate"]))]
    return results, episodes


def check_config(config: EvaluateConfig) -> None:
    """Ranges and the rules between keys; :class:`ConfigError` naming the key."""
    check_bounds(config)
    if not config.maps.test:
        raise ConfigError("maps.test must name at least one map")
    if config.policy is PolicyKind.checkpoint and config.checkpoint in (None, "", []):
        raise ConfigError("checkpoint: give checkpoint=PATH (a checkpoint, a run or a sweep "
                          "directory), or policy=frontier or policy=random")
    if not (config.checkpoint is None or isinstance(config.checkpoint, (str, list))):
        raise ConfigError(f"checkpoint must be a path or a list of paths, got {config.checkpoint!r}")
    check_device(config.device)


def run(config: EvaluateConfig, default_out: str | Path) -> list[dict]:
    """Evaluate as configured, write the files, print the table; returns the summary rows."""
    check_config(config)
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    # Every map checked before the first is evaluated: a bad last map fails at once.
    load_maps(config.maps.test, num_obstacles=config.eval.num_obstacles)
    if config.policy is PolicyKind.checkpoint:
        subjects = checkpoint_subjects(config.checkpoint, config.device, config.env)
    else:
        subjects = [baseline(config.policy, config.env)]
    results, episodes = evaluate(subjects, config)
    out_dir = Path(config.out_dir) if config.out_dir else Path(default_out)
    write_results(out_dir, results, episodes)
    for subject in subjects:
        if subject.run_dir is not None:
            write_results(subject.run_dir,
                          [row for row in results if row["policy"] == subject.name],
                          [row for row in episodes if row["policy"] == subject.name])
    print(format_table(results))
    print(f"results: {(out_dir / RESULTS_CSV).resolve()}")
    return results
