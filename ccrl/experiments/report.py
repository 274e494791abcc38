"""``ccrl-report DIR``: the paper's sample-efficiency table and figures from training runs.

    ccrl-report outputs/multirun/SWEEP
    ccrl-report outputs/multirun/SWEEP --curve-seed 11 --mapping-checkpoint RUN --maps test/t3_maze
    ccrl-report outputs/multirun/SWEEP --mapping-policy frontier
    ccrl-report outputs/multirun/SWEEP --mapping-policy frontier --mapping-robots 2

``DIR`` holds training runs (any directory below it with ``metrics.csv``; the config, with
the algorithm and seed, comes from its checkpoint, see :func:`read_config`) and,
optionally, ``ccrl-evaluate`` results (``evaluation_episodes.csv`` files, e.g. in the runs
or in a baseline's ``out_dir`` below ``DIR``). Runs whose configs differ in more than the
seed and :data:`RUN_ONLY_KEYS` are separate experiments: every table and figure has one
row, bar or panel per group (:func:`group_runs`). Written to ``DIR/report/``:

``runs.md``
    The groups, their seeds and runs, and the runs left out: duplicates of one (group,
    seed), runs with no evaluation yet, unreadable configs.
``sample_efficiency.md`` / ``.csv``
    Table I: per algorithm and level, the transitions sampled on the level when the EMA
    (tau 0.9) of its evaluation exploration rate first reaches 0.95; mean +- std over the
    seeds that reach it (the mean alone for one seed), with how many did; and where each
    level's EMA stood at the runs' last evaluation (for runs stopped before the threshold),
    and each level's rate at its first evaluation (what a curriculum's earlier stages
    transferred to it).
``training_curves.png``
    Fig. 4(a), one panel per algorithm for one seed: each level's EMA exploration rate
    against total vectorised steps, stage switches as vertical lines and each new level's
    first rate as a dotted horizontal line, on one x axis (a run that converged stops
    short); Fig. 4(b), one panel per level: mean +- std over
    seeds against the transitions sampled on the level.
``generalization.md`` / ``.csv``
    When evaluation results exist: per test map and algorithm (episodes of all seeds
    pooled), the final exploration rate, steps to 0.95 and 0.99, path length, collisions;
    with a team's results, also each robot's path, the overlap and the collisions between
    robots (a team is its own algorithm: ``frontier env.num_robots=2``, or its learner's).
``generalization.png``
    Fig. 5, when evaluation results exist: final exploration rate and steps to 0.95 per
    test map and algorithm (episodes of all seeds pooled), mean with std error bars; a
    hatched bar marked "not reached" where no episode reached 0.95.
``claims.md`` / ``.csv``
    The paper's claims with the seed as the unit (:mod:`ccrl.experiments.claims`): CCPPO
    against PPO on Table I, against CPPO on forgetting, against both on the test maps;
    differences of means with 95 % bootstrap intervals and a verdict per row.
``mapping_<map>.png``
    Fig. 6: one episode of a chosen checkpoint (default: the first CCPPO run's) or baseline
    (``--mapping-robots R``: a team of R) on each map (default:
    :func:`default_mapping_maps`, the policy's own training and test maps): the known map,
    the trajectory and the random obstacles; a team's robots each with their trajectory in
    their own colour (:data:`~ccrl.env.rendering.TRAIL_COLOURS`).

Means and standard deviations are numpy's (population std, ``ddof=0``).
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from itertools import pairwise
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from omegaconf import OmegaConf

from ccrl.env.buildings import is_generated_level
from ccrl.env.rendering import (
    AGENT_COLOUR,
    OBSTACLE_COLOUR,
    TRAIL_COLOUR,
    TRAIL_COLOURS,
    UNSEEN_COLOURS,
)
from ccrl.env.video import write_video_index
from ccrl.experiments.claims import (
    BOOTSTRAP_RESAMPLES,
    MIN_SEEDS,
    claims_table,
    level_names,
)
from ccrl.experiments.evaluation_config import EpisodesConfig, EvalEnvConfig, PolicyKind
from ccrl.experiments.metrics import (
    EMA_TAU,
    ROBOT_PATH_LENGTH,
    SAMPLE_EFFICIENCY_THRESHOLD,
    ema,
    mean_std,
    summarise,
    transitions_to_reach,
)
from ccrl.experiments.results_store import (
    EPISODES_CSV,
    episode_columns,
    read_results,
    write_csv,
)
from ccrl.experiments.rollouts import evaluate_on_map
from ccrl.experiments.subjects import baseline, checkpoint_subjects
from ccrl.experiments.tables import (
    TEAM_HEADERS,
    is_team_row,
    mean_std_text,
    steps_text,
    team_cells,
)
from ccrl.training.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from ccrl.training.formats import upgrade_config
from ccrl.training.config import TEST_MAPS, Config, plain_config

log = logging.getLogger(__name__)

REPORT_DIR = "report"
#: Display order and colours: the paper's three variants, then the baselines.
KNOWN_ALGORITHMS = ("ccppo", "cppo", "ppo", "frontier", "random")
DISPLAY_NAMES = {"ccppo": "CCPPO", "cppo": "CPPO", "ppo": "PPO", "frontier": "Frontier",
                 "random": "Random"}


class ReportError(ValueError):
    """Nothing to report on; the message is one line naming the directory."""


@dataclass
class LevelCurve:
    """One run's evaluations of one level, in evaluation order."""

    level: int
    map: str
    vector_step: np.ndarray
    level_transitions: np.ndarray
    explore_rate: np.ndarray


@dataclass
class Run:
    path: Path
    algorithm: str
    seed: int
    #: Per level (1-based, as in ``metrics.csv``).
    levels: dict[int, LevelCurve]
    #: Vectorised step of the last evaluation of each stage that was left.
    switches: list[int]
    #: The training config as ``{dotted key: value}`` (lists as tuples), from the run's
    #: checkpoint (see :func:`read_config`); empty when the run has none readable.
    config: dict = field(default_factory=dict)
    #: The file ``config`` came from (the checkpoint, or ``.hydra/config.yaml``).
    config_file: str = ""
    #: All transitions sampled by the run's last evaluation (``metrics.csv``).
    transitions: int = 0
    #: The experiment the run is a seed of (:func:`group_runs`); the algorithm until then.
    group: str = ""

    def __post_init__(self):
        self.group = self.group or self.algorithm


@dataclass
class LeftOut:
    """A run directory that the report leaves out, and why (one line)."""

    path: Path
    why: str


@dataclass
class Runs:
    """What :func:`scan_runs` found: the runs the report uses, grouped, and the others."""

    runs: list[Run]
    left_out: list[LeftOut]
    #: Runs whose config came from ``.hydra/config.yaml`` (no readable checkpoint).
    hydra_config: list[Path]


#: Config keys that say how a run was executed or logged, not which experiment it is: runs
#: that differ only in these (and the seed) are seeds of one experiment. ``maps.test``:
#: evaluation maps, in the training config of older versions.
RUN_ONLY_KEYS = ("seed", "resume", "progress", "logger", "objective", "device",
                 "train.num_threads", "train.free_cores", "env.num_workers",
                 "algorithm.learner.compile", "model.grad_chunks", "maps.test")


# -- reading -------------------------------------------------------------------------------
def _algorithm_key(name: str) -> tuple[int, str]:
    return (KNOWN_ALGORITHMS.index(name) if name in KNOWN_ALGORITHMS else len(KNOWN_ALGORITHMS),
            name)


def _group_key(group: str) -> tuple[int, str, str]:
    """Groups in the algorithms' display order; an algorithm's own name first."""
    algorithm, _, rest = group.partition(" ")
    return (*_algorithm_key(algorithm), rest)


def display_name(group: str) -> str:
    """``CCPPO`` for ``ccppo``; a group's differing keys follow the algorithm's name."""
    algorithm, _, rest = group.partition(" ")
    return " ".join(filter(None, (DISPLAY_NAMES.get(algorithm, algorithm), rest)))


def colour(group: str, all_groups: Sequence[str]) -> str:
    """The same colour for an algorithm (or group) in every figure of one report."""
    ordered = sorted(set(all_groups) | set(KNOWN_ALGORITHMS), key=_group_key)
    return f"C{ordered.index(group) % 10}"


def flatten(config: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` as ``{"a.b": 1}``; lists as tuples, so that values hash."""
    flat = {}
    for key, value in config.items():
        if isinstance(value, dict) and value:
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = _hashable(value)
    return flat


def _hashable(value):
    if isinstance(value, (list, tuple)):
        return tuple(map(_hashable, value))
    if isinstance(value, dict):
        return tuple(sorted((key, _hashable(item)) for key, item in value.items()))
    return value


def _with_defaults(flat: dict) -> dict:
    """``flat`` with the keys of today's schema that it lacks (a run of an older version
    ran with their defaults), except where it holds the key in another form (a schedule
    by name where the schema has its ``_target_``)."""
    defaults = flatten(plain_config(Config()))
    filled = dict(flat)
    for key, value in defaults.items():
        parts = key.split(".")
        prefixes = {".".join(parts[:i]) for i in range(1, len(parts))}
        if key not in flat and not prefixes & flat.keys() \
                and not any(other.startswith(key + ".") for other in flat):
            filled[key] = value
    return filled


def read_config(path: Path) -> tuple[dict, str]:
    """A run's training config, flattened, and the file it came from.

    The checkpoint's config is the one the run trained with: only the run writes it.
    ``.hydra/config.yaml`` is Hydra's, rewritten by any later command on the directory,
    even a refused one; it is read only for a run without a readable checkpoint. Raises
    :class:`ReportError` (one line naming the file) when neither can be read."""
    checkpoint = path / CHECKPOINT_NAME
    if checkpoint.is_file():
        try:
            return flatten(load_checkpoint(checkpoint)["config"]), str(checkpoint)
        except CheckpointError as error:
            log.warning("%s", error)
    config_file = path / ".hydra" / "config.yaml"
    if not config_file.is_file():
        return {}, ""
    log.warning("%s: no readable checkpoint; its config is read from %s, which a later "
                "command on the directory can rewrite", path, config_file)
    try:
        config = OmegaConf.to_container(OmegaConf.load(config_file), resolve=True)
    except Exception as error:  # noqa: BLE001 - YAML and interpolation errors alike
        first_line = (str(error).strip().splitlines() or [repr(error)])[0]
        raise ReportError(f"{config_file}: not a readable config ({first_line})") from None
    if not isinstance(config, dict):
        raise ReportError(f"{config_file}: not a readable config (not a mapping)")
    return flatten(upgrade_config(config)), str(config_file)


def read_metrics(path: Path) -> list[dict]:
    """The rows of a ``metrics.csv`` with their numbers parsed; a row cut short (the last
    one of a writer killed mid-line, which lacks its line end) or one that does not parse
    is left out with a one-line warning naming the file and line."""
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        log.warning("%s: line %d is cut short (a writer killed mid-row); ignored",
                    path, len(lines))
        lines = lines[:-1]
    rows = []
    for number, row in enumerate(csv.DictReader(lines), start=2):
        try:
            parsed = {key: row[key] for key in ("map",) if row.get(key) is not None}
            for key in ("vector_step", "transitions", "stage", "level", "level_transitions",
                        "explore_rate"):
                parsed[key] = float(row[key])
        except (KeyError, TypeError, ValueError):
            log.warning("%s: line %d is not a row of evaluations; ignored", path, number)
            continue
        rows.append(parsed)
    return rows


def read_run(path: Path) -> Run:
    """A run directory: its ``metrics.csv`` and the config of its checkpoint."""
    config, config_file = read_config(path)
    algorithm = str(config.get("algorithm.name") or path.name)
    seed = config.get("seed")
    rows = read_metrics(path / "metrics.csv")
    by_level: dict[int, list[dict]] = defaultdict(list)
    for row in rows:
        by_level[int(row["level"])].append(row)
    levels = {
        level: LevelCurve(
            level, level_rows[0].get("map", f"L{level}"),
            np.array([r["vector_step"] for r in level_rows]),
            np.array([r["level_transitions"] for r in level_rows]),
            np.array([r["explore_rate"] for r in level_rows]),
        )
        for level, level_rows in sorted(by_level.items())
    }
    switches = [int(a["vector_step"]) for a, b in pairwise(rows) if b["stage"] > a["stage"]]
    return Run(path, algorithm, int(seed) if seed is not None else -1, levels, switches,
               config, config_file, int(rows[-1]["transitions"]) if rows else 0)


def experiment(run: Run) -> tuple:
    """What makes runs seeds of one experiment: the config without :data:`RUN_ONLY_KEYS`."""
    config = _with_defaults(run.config) if run.config else {"algorithm.name": run.algorithm}
    return tuple(sorted((key, value) for key, value in config.items()
                        if not any(key == k or key.startswith(k + ".") for k in RUN_ONLY_KEYS)))


def _command_line_value(value) -> str:
    """A config value as one writes it on the command line."""
    if isinstance(value, tuple):
        return "[" + ",".join(map(_command_line_value, value)) + "]"
    if isinstance(value, bool):
        return str(value).lower()
    return "null" if value is None else str(value)


@cache
def config_group_choices() -> dict[tuple[str, str], str]:
    """``{("algorithm.learner", "ccrl.agent.mappo.MAPPO"): "mappo", ...}``: the option of
    each of ccrl's config groups whose file names a ``_target_``, by the group's key and
    that target, so that a report names a learner as one chooses it."""
    root = resources.files("ccrl.conf")
    choices = {}

    def visit(folder, group: tuple[str, ...]) -> None:
        for entry in folder.iterdir():
            if entry.is_dir():
                visit(entry, (*group, entry.name))
            elif entry.name.endswith(".yaml") and group:
                target = (OmegaConf.create(entry.read_text()) or {}).get("_target_")
                if target is not None:
                    choices[(".".join(group), str(target))] = entry.name.removesuffix(".yaml")

    visit(root, ())
    return choices


def override_text(key: str, value) -> str:
    """``key=value`` as one writes it on the command line; a ``_target_`` that one of
    ccrl's config groups names by an option as that choice (``algorithm/learner=mappo``)."""
    group = key.removesuffix("._target_")
    choice = config_group_choices().get((group, value)) if group != key else None
    if choice is not None:
        return f"{group.replace('.', '/')}={choice}"
    return f"{key}={_command_line_value(value)}"


def group_runs(runs: list[Run]) -> tuple[list[Run], list[LeftOut]]:
    """Sets each run's ``group`` to its experiment's name and leaves out all but one run of
    each (experiment, seed): the one with the most transitions (then the first by path).

    A group is named by its algorithm, followed by the keys in which it differs from the
    other groups of that algorithm (``ccppo algorithm.learner.drac_coeff=0.0``; a learner
    or schedule of ccrl's config groups by its option, ``ccppo algorithm/learner=mappo``);
    an algorithm with one group keeps its plain name."""
    experiments: dict[tuple, list[Run]] = defaultdict(list)
    for run in runs:
        experiments[experiment(run)].append(run)
    by_algorithm: dict[str, list[tuple]] = defaultdict(list)
    for key, members in experiments.items():
        by_algorithm[members[0].algorithm].append(key)
    kept, left_out = [], []
    for algorithm, keys in by_algorithm.items():
        configs = [dict(key) for key in keys]
        differing = sorted(k for k in set().union(*configs)
                           if len({_command_line_value(c.get(k, "-")) for c in configs}) > 1)
        for key, config in zip(keys, configs):
            name = " ".join([algorithm, *(override_text(k, config.get(k, "-"))
                                          for k in differing)])
            by_seed: dict[int, list[Run]] = defaultdict(list)
            for run in experiments[key]:
                run.group = name
                by_seed[run.seed].append(run)
            for seed, same in by_seed.items():
                best = min(same, key=lambda run: (-run.transitions, str(run.path)))
                kept.append(best)
                for run in same:
                    if run is not best:
                        why = (f"a duplicate of {best.path} ({display_name(name)}, seed "
                               f"{seed}), which has the most transitions")
                        log.warning("%s: %s; left out of the report", run.path, why)
                        left_out.append(LeftOut(run.path, why))
    return kept, left_out


def scan_runs(root: Path) -> Runs:
    """Every training run at or below ``root``, grouped (:func:`group_runs`) and sorted by
    group then seed. A run with no evaluation yet (a crashed or just-started run's empty
    ``metrics.csv``), an unreadable config or a duplicate is left out with a warning."""
    paths = sorted({p.parent for p in root.glob("**/metrics.csv")
                    if REPORT_DIR not in p.relative_to(root).parts[:1]})
    runs, left_out, hydra_config = [], [], []
    for path in paths:
        try:
            run = read_run(path)
        except ReportError as error:
            log.warning("%s; the run is left out of the report", error)
            left_out.append(LeftOut(path, str(error)))
            continue
        if not run.levels:
            log.warning("%s: no evaluation in its metrics.csv; left out of the report", path)
            left_out.append(LeftOut(path, "no evaluation in its metrics.csv"))
            continue
        runs.append(run)
        if run.config_file.endswith("config.yaml"):
            hydra_config.append(path)
    kept, duplicates = group_runs(runs)
    return Runs(sorted(kept, key=lambda run: (_group_key(run.group), run.seed, str(run.path))),
                left_out + duplicates, hydra_config)


def find_runs(root: Path) -> list[Run]:
    """The runs of :func:`scan_runs` that the report uses."""
    return scan_runs(root).runs


def find_episodes(root: Path, maps: Sequence[str] | None = None) -> list[dict]:
    """Per-episode evaluation rows at or below ``root``, in today's format
    (:func:`~ccrl.experiments.results_store.read_results`); a row found in several files
    (a run's own and a combined ``out_dir``) counts once.

    ``maps`` keeps only those maps. By default, when ``root`` has its own evaluation file
    (``ccrl-evaluate ... out_dir=ROOT``, the sweep's evaluation), only the maps it names
    count, so a side evaluation inside a run directory does not become a bar of Fig. 5.
    """
    if maps is None and (root / EPISODES_CSV).is_file():
        maps = sorted({row["map"] for row in read_results(root / EPISODES_CSV)})
    rows, seen = [], set()
    for path in sorted(root.glob(f"**/{EPISODES_CSV}")):
        if path.relative_to(root).parts[0] == REPORT_DIR:
            continue
        for row in read_results(path):
            if maps is not None and row["map"] not in maps:
                continue
            key = tuple(row[k] for k in ("policy", "checkpoint", "map", "eval_seed", "episode"))
            if key not in seen:
                seen.add(key)
                rows.append(row)
    return rows


# -- Table I -------------------------------------------------------------------------------
def sample_efficiency(runs: list[Run], threshold: float = SAMPLE_EFFICIENCY_THRESHOLD,
                      tau: float = EMA_TAU) -> list[dict]:
    """Table I rows: one per group (:func:`group_runs`; its name in ``algorithm``) and
    level, transitions over the seeds; a std over fewer than two values is NaN."""
    table = []
    algorithms = sorted({run.group for run in runs}, key=_group_key)
    for algorithm in algorithms:
        group = [run for run in runs if run.group == algorithm]
        for level, name in level_names(runs).items():
            # A run whose curriculum never got to the level did not reach it either.
            reach = {start: [(run.seed, transitions_to_reach(
                run.levels[level].level_transitions, run.levels[level].explore_rate,
                threshold, tau, debiased=start == "debiased")
                if level in run.levels else float("nan")) for run in group]
                for start in ("first", "debiased")}
            values = reach["first"]
            mean, std = _mean_spread([value for _, value in values])
            debiased = [value for _, value in reach["debiased"]]
            debiased_mean, debiased_std = _mean_spread(debiased)
            # Where the runs stood at their last evaluation, so that a budget too short
            # to reach the threshold shows how far from it each level was.
            curves = [run.levels[level] for run in group if level in run.levels]
            trained, _ = mean_std([curve.level_transitions[-1] for curve in curves])
            final_mean, final_std = _mean_spread([ema(curve.explore_rate, tau)[-1]
                                                  for curve in curves])
            # The level's first evaluation: what the earlier stages transferred to it.
            first_mean, first_std = _mean_spread([curve.explore_rate[0] for curve in curves])
            table.append({
                "algorithm": algorithm, "level": level, "map": name,
                "runs": len(values),
                "reached": sum(not math.isnan(value) for _, value in values),
                "transitions_mean": mean, "transitions_std": std,
                "per_seed": ";".join(f"{seed}:{value:g}" for seed, value in values),
                # The same with the bias-corrected EMA (metrics.ema's debiased start).
                "debiased_reached": sum(not math.isnan(value) for value in debiased),
                "debiased_transitions_mean": debiased_mean,
                "debiased_transitions_std": debiased_std,
                "trained_runs": len(curves), "trained_transitions_mean": trained,
                "final_ema_mean": final_mean, "final_ema_std": final_std,
                "first_rate_mean": first_mean, "first_rate_std": first_std,
            })
    return table


def _mean_spread(values: Sequence[float]) -> tuple[float, float]:
    """:func:`mean_std` of the non-NaN values, the std NaN over fewer than two: the spread
    of one seed is not known, and 0 would read as seeds that agree."""
    mean, std = mean_std(values)
    return mean, std if np.count_nonzero(~np.isnan(np.asarray(values, float))) > 1 else math.nan


def _plus_minus(mean: float, std: float, scale: float, digits: int) -> str:
    """``mean +- std`` divided by ``scale``; the mean alone where the std is NaN."""
    text = f"{mean / scale:.{digits}f}"
    return text if math.isnan(std) else f"{text} +- {std / scale:.{digits}f}"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    """The lines of a Markdown table: the header, its rule, then one line per row."""
    def line(cells):
        return "| " + " | ".join(str(cell) for cell in cells) + " |"
    return [line(header), "|---" * len(header) + "|", *(line(row) for row in rows)]


def _level_table(table: list[dict], cell: Callable[[dict], str]) -> list[str]:
    """Markdown lines of one row per algorithm and one column per level of ``table``;
    ``cell`` writes a (algorithm, level) row of it, "-" where the algorithm has none."""
    levels = list(dict.fromkeys((row["level"], row["map"]) for row in table))
    rows = []
    for algorithm in dict.fromkeys(row["algorithm"] for row in table):
        by_level = {row["level"]: row for row in table if row["algorithm"] == algorithm}
        rows.append([display_name(algorithm),
                     *(cell(by_level[level]) if level in by_level else "-" for level, _ in levels)])
    return markdown_table(["algorithm", *(name for _, name in levels)], rows)


def _reached_cell(row: dict, prefix: str = "") -> str:
    if not row["runs"]:
        return "-"
    if not row[f"{prefix}reached"]:
        return f"never (0/{row['runs']})"
    return (f"{_plus_minus(row[f'{prefix}transitions_mean'], row[f'{prefix}transitions_std'], 1e3, 1)} "
            f"({row[f'{prefix}reached']}/{row['runs']})")


def _stopped_cell(row: dict) -> str:
    if not row["trained_runs"]:
        return "-"
    return (f"{_plus_minus(row['final_ema_mean'], row['final_ema_std'], 1, 2)} after "
            f"{row['trained_transitions_mean'] / 1e3:.0f} ({row['trained_runs']}/{row['runs']})")


def _first_cell(row: dict) -> str:
    if not row["trained_runs"]:
        return "-"
    return (f"{_plus_minus(row['first_rate_mean'], row['first_rate_std'], 1, 2)} "
            f"({row['trained_runs']}/{row['runs']})")


def write_sample_efficiency(table: list[dict], out_dir: Path, threshold: float, tau: float):
    write_csv(out_dir / "sample_efficiency.csv", table)
    lines = [
        "# Sample efficiency (the paper's Table I)", "",
        f"Transitions sampled on a level (x10^3) when the EMA (tau = {tau}) of its "
        f"evaluation exploration rate first reaches {threshold}: mean +- std over the seeds "
        "that reach it (the mean alone where one does), and (seeds that reach it / runs); "
        "a run that never trained on the "
        "level counts as not reaching it. \"never\": no run reached it.", "",
        *_level_table(table, _reached_cell),
        "", "## The same with the bias-corrected EMA", "",
        "The paper does not say where its EMA starts. Above, it starts at the first "
        "evaluation; here it starts at 0 and is divided by 1 - tau^n after n evaluations "
        "(TensorBoard's smoothing; the authors logged their evaluations to TensorBoard), so that a "
        "level whose first evaluations are already high reaches the threshold sooner.", "",
        *_level_table(table, lambda row: _reached_cell(row, "debiased_")),
        "", "## Where the runs stopped", "",
        f"EMA (tau = {tau}) of each level's evaluation exploration rate at the last "
        "evaluation, mean +- std over the runs that trained on the level (the mean alone "
        "over one), after the "
        "transitions sampled on it by then (x10^3, mean), and (runs that trained on it / "
        "runs).", "",
        *_level_table(table, _stopped_cell),
        "", "## Each level's first evaluation", "",
        "The evaluation exploration rate of each level at its first evaluation (for a "
        "curriculum, the first after the level joins: what the earlier stages transferred "
        "to it), mean +- std over the runs that trained on the level (the mean alone over "
        "one), and (runs that trained on it / runs).", "",
        *_level_table(table, _first_cell),
    ]
    (out_dir / "sample_efficiency.md").write_text("\n".join(lines) + "\n")


# -- Fig. 4 --------------------------------------------------------------------------------
def _trained_points(curve: LevelCurve, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(transitions, EMA rate) at the evaluations while the level was trained: once its
    counter stops (CPPO after leaving the level) later evaluations share one x."""
    smoothed = ema(curve.explore_rate, tau)
    keep = np.r_[True, np.diff(curve.level_transitions) > 0]
    return curve.level_transitions[keep], smoothed[keep]


def plot_training_curves(runs: list[Run], out: Path, curve_seed: int | None, tau: float,
                         threshold: float) -> Figure:
    """Writes Fig. 4(a) and 4(b) into one PNG; returns the figure."""
    algorithms = sorted({run.group for run in runs}, key=_group_key)
    names = level_names(runs)
    seeds = sorted({run.seed for run in runs})
    if curve_seed is None:
        common = [s for s in seeds if all(any(r.seed == s and r.group == a for r in runs)
                                          for a in algorithms)]
        curve_seed = (common or seeds)[0]
    figure = Figure(figsize=(4.2 * max(len(algorithms), len(names), 3), 9.0),
                    layout="constrained")
    top, bottom = figure.subfigures(2, 1)
    top.suptitle(f"Fig. 4(a): exploration rate on each level met so far, seed {curve_seed} "
                 f"(EMA, tau = {tau})\ndotted: stage switches (vertical) and the first rate "
                 "of each level that joins (horizontal); a curve ends where its run stopped "
                 "(budget spent or converged)")
    bottom.suptitle("Fig. 4(b): exploration rate against the transitions sampled on each "
                    f"level, mean +- std over seeds (EMA, tau = {tau})\na curve ends where "
                    "its level leaves the training set; thin past the shortest run's end "
                    "(fewer seeds)")
    level_colour = {level: f"C{i % 10}" for i, level in enumerate(names)}

    # One x axis for all: runs that converge stop early, and their panels show it.
    axes = top.subplots(1, len(algorithms), sharex=True, sharey=True, squeeze=False)[0]
    for ax, algorithm in zip(axes, algorithms):
        run = next((r for r in runs if r.group == algorithm and r.seed == curve_seed), None)
        ax.set_title(display_name(algorithm) + ("" if run else f" (no seed {curve_seed})"))
        ax.set_xlabel("total vectorised steps (x10^3)")
        ax.grid(alpha=0.3)
        if run is None:
            continue
        for level, curve in run.levels.items():
            ax.plot(curve.vector_step / 1e3, ema(curve.explore_rate, tau),
                    color=level_colour[level], label=names[level])
        for i, step in enumerate(run.switches):
            ax.axvline(step / 1e3, color="0.3", linestyle=":", linewidth=1,
                       label="stage switch" if i == 0 else None)
            # The level that joins after this switch: its first evaluation's rate.
            joining = [c for c in run.levels.values() if c.vector_step[0] > step
                       and (i + 1 == len(run.switches) or c.vector_step[0] <= run.switches[i + 1])]
            for curve in joining:
                end = run.switches[i + 1] if i + 1 < len(run.switches) else curve.vector_step[-1]
                ax.hlines(curve.explore_rate[0], step / 1e3, end / 1e3,
                          color=level_colour[curve.level], linestyle=":", linewidth=1)
        if ax.get_legend_handles_labels()[0]:  # a run with no evaluation yet draws nothing
            ax.legend(fontsize="small", loc="lower right")
    axes[0].set_ylabel("exploration rate")
    axes[0].set_ylim(-0.02, 1.02)

    axes = bottom.subplots(1, len(names), sharey=True, squeeze=False)[0]
    for ax, (level, name) in zip(axes, names.items()):
        ax.set_title(name)
        ax.set_xlabel("transitions sampled on level (x10^3)")
        ax.axhline(threshold, color="0.5", linestyle="--", linewidth=1,
                   label=f"rate {threshold}")
        ax.grid(alpha=0.3)
        for algorithm in algorithms:
            points = [_trained_points(run.levels[level], tau) for run in runs
                      if run.group == algorithm and level in run.levels]
            if not points:
                continue
            grid = np.unique(np.concatenate([x for x, _ in points]))
            curves = np.stack([np.interp(grid, x, y, left=np.nan, right=np.nan)
                               for x, y in points])
            covered = ~np.isnan(curves)
            count = covered.sum(0)
            mean = np.where(covered, curves, 0).sum(0) / count
            std = np.sqrt(np.where(covered, (curves - mean) ** 2, 0).sum(0) / count)
            c = colour(algorithm, algorithms)
            # Past the end of the shortest run the mean covers fewer seeds: a thin line.
            every_seed = np.where(count == len(points), mean, np.nan)
            ax.plot(grid / 1e3, mean, color=c, linewidth=0.7, alpha=0.6)
            ax.plot(grid / 1e3, every_seed, color=c, label=f"{display_name(algorithm)} "
                    f"({len(points)} seed{'s' if len(points) > 1 else ''})")
            ax.fill_between(grid / 1e3, mean - std, mean + std, color=c, alpha=0.2)
        ax.legend(fontsize="small", loc="lower right")
    axes[0].set_ylabel("exploration rate")
    axes[0].set_ylim(-0.02, 1.02)
    figure.savefig(out, dpi=110)
    return figure


# -- Fig. 5 --------------------------------------------------------------------------------
def generalization_table(episodes: list[dict]) -> list[dict]:
    """Per algorithm and test map, :func:`ccrl.experiments.metrics.summarise` of its episodes pooled
    over the seeds (the paper's 100 episodes per map: 20 per seed), map by map."""
    maps = list(dict.fromkeys(row["map"] for row in episodes))
    algorithms = sorted({row["algorithm"] for row in episodes}, key=_group_key)
    table = []
    for name in maps:
        for algorithm in algorithms:
            rows = [r for r in episodes if r["algorithm"] == algorithm and r["map"] == name]
            if not rows:
                continue
            # A team's metrics where every episode has them (one robot's rows, beside a
            # team's in one file, have them empty).
            columns = [key for key in episode_columns(rows[0])
                       if all(r.get(key) not in (None, "") for r in rows)]
            pooled = {key: [float(r[key]) for r in rows] for key in columns}
            seeds = {r.get("seed", "") for r in rows} - {""}
            table.append({"algorithm": algorithm, "map": name, "seeds": len(seeds),
                          **summarise(pooled)})
    return table


def write_generalization(table: list[dict], out_dir: Path) -> None:
    write_csv(out_dir / "generalization.csv", table)
    teams = any(is_team_row(row) for row in table)
    lines = [
        "# Generalisation to the test maps (the paper's Fig. 5)", "",
        "Per test map and algorithm, over the episodes of all its seeds pooled: final "
        "exploration rate, steps to 0.95 (the paper's exploration steps) and to 0.99 over "
        "the episodes that reached them (reached / episodes), path length in cells and the "
        "fraction of episodes ended by a collision."
        + (" For a team: exploration of the shared map, the path length of all its robots "
           "together, then each robot's mean path, the overlap (cells two robots or more "
           "saw, as a fraction of the known cells at the episode's end) and the fraction of "
           "episodes ended by a collision between robots." if teams else ""), "",
        *markdown_table(
            ["map", "algorithm", "seeds", "exploration rate", "steps to 0.95",
             "steps to 0.99", "path length", "collisions", *(TEAM_HEADERS if teams else [])],
            ([Path(row["map"]).name, display_name(row["algorithm"]), row["seeds"] or "-",
              mean_std_text(row, "explore_rate", 3), steps_text(row, "95"),
              steps_text(row, "99"), mean_std_text(row, "path_length", 1),
              f"{row['collision_rate']:.2f}", *(team_cells(row) if teams else [])]
             for row in table)),
    ]
    (out_dir / "generalization.md").write_text("\n".join(lines) + "\n")


def plot_generalization(episodes: list[dict], out: Path) -> Figure:
    """Bars of final exploration rate and steps to 0.95, per test map and algorithm, into
    a PNG; returns the figure."""
    maps = list(dict.fromkeys(row["map"] for row in episodes))
    algorithms = sorted({row["algorithm"] for row in episodes}, key=_group_key)
    figure = Figure(figsize=(max(7.0, 2.0 + 0.45 * len(maps) * len(algorithms)), 7.5),
                    layout="constrained")
    figure.suptitle("Fig. 5: generalisation to the test maps (mean and std over episodes, "
                    "all seeds pooled)")
    rate_ax, steps_ax = figure.subplots(2, 1, sharex=True)
    width = 0.8 / len(algorithms)
    positions = np.arange(len(maps))
    for i, algorithm in enumerate(algorithms):
        rates, steps, notes = [], [], []
        for name in maps:
            rows = [r for r in episodes if r["algorithm"] == algorithm and r["map"] == name]
            rates.append(mean_std([float(r["explore_rate"]) for r in rows]))
            values = [float(r["steps_95"]) for r in rows]
            steps.append(mean_std(values))
            notes.append(f"{sum(not math.isnan(v) for v in values)}/{len(values)}")
        x = positions - 0.4 + width * (i + 0.5)
        c = colour(algorithm, algorithms)
        episodes_each = max(len([r for r in episodes if r["algorithm"] == algorithm
                                 and r["map"] == name]) for name in maps)
        label = f"{display_name(algorithm)} ({episodes_each} episodes per map)"
        rate_ax.bar(x, [m for m, _ in rates], width, yerr=[s for _, s in rates], capsize=3,
                    color=c, label=label)
        heights = np.nan_to_num([m for m, _ in steps])
        spread = np.nan_to_num([s for _, s in steps])
        steps_ax.bar(x, heights, width, yerr=spread, capsize=3, color=c)
        # No episode reached 0.95: no bar at all, which would read as 0 steps, but a
        # hatched outline over the whole height and the words.
        missed = np.isnan([m for m, _ in steps])
        if missed.any():
            steps_ax.bar(x[missed], 1.0, width, bottom=0, color="none", edgecolor=c,
                         hatch="//", linewidth=0.8, transform=steps_ax.get_xaxis_transform(),
                         label=None)
        for xi, top, note, miss in zip(x, heights + spread, notes, missed):
            if miss:
                steps_ax.annotate(f"not reached ({note})", (xi, 0.02), ha="center",
                                  va="bottom", fontsize="x-small", rotation=90,
                                  xycoords=steps_ax.get_xaxis_transform(),
                                  bbox={"facecolor": "white", "edgecolor": "none", "pad": 1})
            else:
                steps_ax.annotate(note, (xi, top), xytext=(0, 3), textcoords="offset points",
                                  ha="center", va="bottom", fontsize="x-small", rotation=90)
    rate_ax.set_ylabel("final exploration rate")
    rate_ax.set_ylim(0, 1.05)
    figure.legend(loc="outside lower center", ncols=min(len(algorithms), 5), fontsize="small")
    steps_ax.set_ylabel("steps to exploration rate 0.95")
    steps_ax.set_title("episodes that reached 0.95 (counts above the bars: reached / episodes; "
                       "hatched: no episode reached it)", fontsize="small")
    steps_ax.set_xticks(positions, [Path(name).name for name in maps])
    steps_ax.set_xlabel("test map")
    steps_ax.margins(y=0.2)
    steps_ax.set_ylim(bottom=0)  # an error bar below zero steps means nothing
    for ax in (rate_ax, steps_ax):
        ax.grid(axis="y", alpha=0.3)
    figure.savefig(out, dpi=110)
    return figure


# -- the claims ----------------------------------------------------------------------------
def _claim_number(row: dict, value: float) -> str:
    if math.isnan(value):
        return "-"
    if row["claim"] == "Table I":
        return f"{value / 1e3:.1f}"
    return f"{value:.1f}" if row["measure"].startswith("steps") else f"{value:.3f}"


def _claim_cells(row: dict) -> list[str]:
    interval = ("" if math.isnan(row["low"]) else
                f" [{_claim_number(row, row['low'])}, {_claim_number(row, row['high'])}]")
    return [row["claim"], row["measure"], row["where"],
            f"{display_name(row['algorithm'])} {_claim_number(row, row['mean'])} ({row['seeds']})",
            f"{display_name(row['other'])} {_claim_number(row, row['other_mean'])} "
            f"({row['other_seeds']})",
            f"{_claim_number(row, row['difference'])}{interval}", row["verdict"]]


def write_claims(table: list[dict], out_dir: Path) -> None:
    write_csv(out_dir / "claims.csv", table)
    lines = [
        "# The paper's claims, seed by seed", "",
        "Each row compares the per-seed values of two algorithms: their means (seeds), the "
        "difference of the means and its 95 % bootstrap interval (each algorithm's seeds "
        f"resampled on their own, {BOOTSTRAP_RESAMPLES} times). \"holds\": the interval lies "
        "wholly on the side the paper claims; \"reversed\": wholly on the other; \"could not "
        f"tell\": it holds 0, or a side has fewer than {MIN_SEEDS} seeds; \"no claim\": "
        "nothing is claimed there (Table I's first level; a team's rows but its steps to "
        "0.95). Table I counts "
        "x10^3 transitions over the seeds that reached the threshold (lower is better); "
        "Fig. 4(a) takes every evaluation of a level after its own stage ended; Fig. 5 "
        "takes each seed's mean over its episodes on a map (of the final exploration rate, "
        "and of whether it reached 0.95), and per set of maps the mean of those. \"Team\" "
        "compares a team with one robot of the same algorithm: each seed's mean steps to "
        "0.95 over its episodes that reached it, the same times the team's robots (for two, "
        "a difference of 0 is a team that exactly halves the steps, below 0 more than "
        "halves them), and each level's rate at its first evaluation.", "",
        *markdown_table(["claim", "measure", "where", "algorithm (seeds)", "other (seeds)",
                         "difference [95 % interval]", "verdict"],
                        (_claim_cells(row) for row in table)),
    ]
    (out_dir / "claims.md").write_text("\n".join(lines) + "\n")


# -- Fig. 6 --------------------------------------------------------------------------------
def plot_mapping(subject, map_spec: str, out: Path, *, seed: int, max_steps: int,
                 greedy: bool) -> float:
    """One episode of ``subject`` on ``map_spec`` drawn at its end; returns its rate."""
    config = EpisodesConfig(episodes=1, max_steps=max_steps, greedy=greedy)
    metrics, _, env = evaluate_on_map(subject, map_spec, config, seed)
    simulator = env.base_env
    # One copy: the rollout stopped right after its episode ended, so the state is final.
    picture = simulator.render(0)
    rate, steps = float(metrics["explore_rate"][0]), int(metrics["length"][0])
    figure = Figure(figsize=(7, 7 * picture.shape[0] / picture.shape[1] + 1.2),
                    layout="constrained")
    ax = figure.subplots()
    ax.imshow(picture, interpolation="nearest")
    ax.set_axis_off()
    robots = simulator.num_robots
    ended = "collision" if metrics["collision"][0] else f"{steps} steps"
    who = display_name(subject.algorithm) + (f" (seed {subject.seed})" if subject.seed != "" else "")
    path = (f"path {int(metrics['path_length'][0])} cells" if robots == 1 else
            "paths " + " + ".join(str(int(metrics[f"{ROBOT_PATH_LENGTH}{robot}"][0]))
                                  for robot in range(robots)) + " cells, overlap "
            f"{metrics['overlap'][0]:.3f}")
    # A team's paths and overlap take a line of their own: one line would outrun the figure.
    ax.set_title(f"Fig. 6: {who} on {map_spec}\nexploration rate {rate:.3f} at the "
                 f"end of the episode ({ended}" + (f", {path})" if robots == 1 else f")\n{path}"))
    trajectories = ([Patch(facecolor=np.array(TRAIL_COLOUR) / 255, label="trajectory")]
                    if robots == 1 else
                    [Patch(facecolor=np.array(TRAIL_COLOURS[robot % len(TRAIL_COLOURS)]) / 255,
                           label=f"robot {robot}'s trajectory") for robot in range(robots)])
    swatches = [
        Patch(facecolor="white", edgecolor="0.5", label="known free"),
        Patch(facecolor="black", label="known wall"),
        Patch(facecolor=np.array(UNSEEN_COLOURS[0]) / 255, edgecolor="0.5",
              label="free, not yet seen"),
        Patch(facecolor=np.array(UNSEEN_COLOURS[255]) / 255, label="wall, not yet seen"),
        Patch(facecolor=np.array(OBSTACLE_COLOUR) / 255, label="random obstacle"),
        *trajectories,
        Patch(facecolor=np.array(AGENT_COLOUR) / 255,
              label="agent (yellow tick: heading)" if robots == 1 else
              "robots (framed in their trajectory's colour; yellow tick: heading)"),
        Patch(facecolor=np.array(UNSEEN_COLOURS[128]) / 255, label="outside the building"),
    ]
    figure.legend(handles=swatches, loc="outside lower center", ncols=4 if robots == 1 else 3,
                  fontsize="small")
    figure.savefig(out, dpi=110, bbox_inches="tight")  # nothing of a long legend cut off
    return rate


def default_mapping_checkpoint(runs: list[Run]) -> Path | None:
    """The first run's checkpoint, CCPPO first (runs are sorted by group, seed)."""
    for run in runs:
        if (run.path / CHECKPOINT_NAME).is_file():
            return run.path / CHECKPOINT_NAME
    return None


def default_mapping_maps(config: dict, episodes: list[dict]) -> list[str]:
    """Fig. 6's maps for a policy trained with ``config`` (flattened): its training maps,
    then its test maps (``maps.test`` in the configs of older versions, else the maps of
    the evaluation results found); the bundled test maps for none. A generated level is a
    pool of buildings, not one map to draw: it is left out."""
    train = list(config.get("maps.train", ()))
    test = list(config.get("maps.test", ())) or list(dict.fromkeys(row["map"] for row in episodes))
    maps = list(dict.fromkeys(spec for spec in train + test if not is_generated_level(spec)))
    return maps or list(TEST_MAPS)


def relabel_episodes(episodes: list[dict], runs: Runs) -> list[dict]:
    """``episodes`` with each trained policy's ``algorithm`` set to the group of the run
    whose checkpoint it is, and without the episodes of runs left out (duplicates).

    A row names its checkpoint by the path it was evaluated from, often another
    checkout's: it belongs to the run whose checkpoint path ends in the most of the same
    parts (at least the run's directory name and ``checkpoints/last.pt``)."""
    owners = {tuple(Path(run.path / CHECKPOINT_NAME).resolve().parts): run.group
              for run in runs.runs}
    owners.update({tuple(Path(left.path / CHECKPOINT_NAME).resolve().parts): None
                   for left in runs.left_out})
    needed = len(Path(CHECKPOINT_NAME).parts) + 1

    def owner(checkpoint: str):
        parts = Path(checkpoint).parts
        best, best_length, tie = "", 0, False
        for path, group in owners.items():
            length = 0
            while length < min(len(parts), len(path)) and parts[-1 - length] == path[-1 - length]:
                length += 1
            if length > best_length:
                best, best_length, tie = group, length, False
            elif length == best_length:
                tie = True
        return best if best_length >= needed and not tie else ""

    relabelled, owner_of = [], {}
    for row in episodes:
        if not row.get("checkpoint"):
            relabelled.append(row)
            continue
        if row["checkpoint"] not in owner_of:
            owner_of[row["checkpoint"]] = owner(row["checkpoint"])
        group = owner_of[row["checkpoint"]]
        if group is not None:
            relabelled.append({**row, "algorithm": group or row["algorithm"]})
    return relabelled


def write_runs(runs: Runs, root: Path, out_dir: Path) -> None:
    """``runs.md``: how the runs below ``root`` were grouped into experiments, and the
    runs left out (paths relative to ``root``)."""
    def where(path: Path) -> str:
        return str(path.relative_to(root)) if path.is_relative_to(root) else str(path)

    groups = list(dict.fromkeys(run.group for run in runs.runs))
    lines = [
        "# Runs and their groups", "",
        ("Runs are seeds of one experiment when their training configs (each read from the "
         "run's checkpoint) agree in every key but the seed and those that say how a run "
         f"was executed or logged: {', '.join(RUN_ONLY_KEYS[1:])}. A group is named by its "
         "algorithm and the keys in which it differs from the other groups of that "
         "algorithm. Of several runs of one group and seed (a run and a copy of it) the "
         "report keeps the one with the most transitions."), "",
        *markdown_table(["group", "seeds", "runs"], (
            [display_name(group),
             " ".join(str(run.seed) for run in runs.runs if run.group == group),
             " ".join(where(run.path) for run in runs.runs if run.group == group)]
            for group in groups)),
    ]
    if runs.left_out:
        lines += ["", "## Left out", "",
                  *markdown_table(["run", "why"], ([where(left.path), left.why]
                                                   for left in runs.left_out))]
    if runs.hydra_config:
        lines += ["", "## Config from .hydra/config.yaml", "",
                  "These runs have no readable checkpoint; their config comes from "
                  ".hydra/config.yaml, which a later command on the directory can rewrite: "
                  + ", ".join(map(where, runs.hydra_config))]
    (out_dir / "runs.md").write_text("\n".join(lines) + "\n")


def check_args(args: argparse.Namespace) -> None:
    """A one-line :class:`ReportError` naming the first option outside its range."""
    if not 0 <= args.tau < 1:  # also NaN: no comparison holds for it
        raise ReportError(f"--tau must be in [0, 1) (the EMA's weight of the past), got {args.tau}")
    if not 0 <= args.threshold <= 1:
        raise ReportError(f"--threshold must be an exploration rate in [0, 1], got "
                          f"{args.threshold}")
    if not args.max_steps >= 1:
        raise ReportError(f"--max-steps must be >= 1, got {args.max_steps}")
    if not args.mapping_robots >= 1:
        raise ReportError(f"--mapping-robots must be >= 1, got {args.mapping_robots}")


def report(args: argparse.Namespace) -> list[Path]:
    """Writes every output that the directory's contents allow; returns their paths."""
    check_args(args)
    root = args.dir
    if not root.is_dir():
        raise ReportError(f"{root}: no such directory")
    out_dir = args.out or root / REPORT_DIR
    found = scan_runs(root)
    runs, episodes = found.runs, relabel_episodes(find_episodes(root, args.test_maps), found)
    if not runs and not episodes:
        raise ReportError(f"{root}: no training runs (metrics.csv) or evaluation results "
                          f"({EPISODES_CSV}) in it")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    if runs or found.left_out:
        write_runs(found, root, out_dir)
        written.append(out_dir / "runs.md")
    if runs:
        table = sample_efficiency(runs, args.threshold, args.tau)
        write_sample_efficiency(table, out_dir, args.threshold, args.tau)
        written += [out_dir / "sample_efficiency.md", out_dir / "sample_efficiency.csv"]
        plot_training_curves(runs, out_dir / "training_curves.png", args.curve_seed, args.tau,
                             args.threshold)
        written.append(out_dir / "training_curves.png")
    if episodes:
        write_generalization(generalization_table(episodes), out_dir)
        plot_generalization(episodes, out_dir / "generalization.png")
        written += [out_dir / name for name in
                    ("generalization.md", "generalization.csv", "generalization.png")]
    written += write_video_index(root, out_dir)  # ccrl-evaluate video=N's GIFs, linked
    claims = claims_table(runs, episodes, args.threshold, args.tau)
    if claims:
        write_claims(claims, out_dir)
        written += [out_dir / "claims.md", out_dir / "claims.csv"]
    if not args.no_mapping:
        config = runs[0].config if runs else {}
        if args.mapping_policy:
            subject = baseline(PolicyKind(args.mapping_policy),
                               EvalEnvConfig(num_robots=args.mapping_robots))
        else:
            checkpoint = args.mapping_checkpoint or default_mapping_checkpoint(runs)
            subject = checkpoint_subjects(checkpoint, "cpu")[0] if checkpoint else None
            if subject is not None:
                config = flatten(load_checkpoint(subject.checkpoint)["config"])
        if subject is None:
            print("ccrl-report: no checkpoint for the mapping pictures; give "
                  "--mapping-checkpoint or --mapping-policy", file=sys.stderr)
        for map_spec in (args.maps or default_mapping_maps(config, episodes)) if subject else []:
            out = out_dir / f"mapping_{Path(map_spec).stem}.png"
            plot_mapping(subject, map_spec, out, seed=args.seed, max_steps=args.max_steps,
                         greedy=args.greedy)
            written.append(out)
    return written
