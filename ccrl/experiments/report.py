"""``ccrl-report DIR``: the paper's sample-efficiency table and figures from training runs.

    ccrl-report outputs/multirun/SWEEP
    ccrl-report outputs/multirun/SWEEP --curve-seed 11 --mapping-checkpoint RUN --maps test/t3_maze
    ccrl-report outputs/multirun/SWEEP --mapping-policy frontier

``DIR`` holds training runs (any directory below it with ``metrics.csv``; the algorithm and
seed come from its ``.hydra/config.yaml``) and, optionally, ``ccrl-evaluate`` results
(``evaluation_episodes.csv`` files, e.g. in the runs or in a baseline's ``out_dir`` below
``DIR``). Written to ``DIR/report/``:

``sample_efficiency.md`` / ``.csv``
    Table I: per algorithm and level, the transitions sampled on the level when the EMA
    (tau 0.9) of its evaluation exploration rate first reaches 0.95; mean +- std over the
    seeds that reach it, with how many did; and where each level's EMA stood at the runs'
    last evaluation (for runs stopped before the threshold).
``training_curves.png``
    Fig. 4(a), one panel per algorithm for one seed: each level's EMA exploration rate
    against total vectorised steps, stage switches as vertical lines and each new level's
    first rate as a dotted horizontal line; Fig. 4(b), one panel per level: mean +- std over
    seeds against the transitions sampled on the level.
``generalization.md`` / ``.csv``
    When evaluation results exist: per test map and algorithm (episodes of all seeds
    pooled), the final exploration rate, steps to 0.95 and 0.99, path length, collisions.
``generalization.png``
    Fig. 5, when evaluation results exist: final exploration rate and steps to 0.95 per
    test map and algorithm (episodes of all seeds pooled), mean with std error bars.
``claims.md`` / ``.csv``
    The paper's claims with the seed as the unit (:mod:`ccrl.experiments.claims`): CCPPO
    against PPO on Table I, against CPPO on forgetting, against both on the test maps;
    differences of means with 95 % bootstrap intervals and a verdict per row.
``mapping_<map>.png``
    Fig. 6: one episode of a chosen checkpoint (default: the first CCPPO run's) or baseline
    on each map: the known map, the trajectory and the random obstacles.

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from omegaconf import OmegaConf

from ccrl.env.rendering import (
    AGENT_COLOUR,
    OBSTACLE_COLOUR,
    TRAIL_COLOUR,
    UNSEEN_COLOURS,
)
from ccrl.env.video import write_video_index
from ccrl.experiments.claims import (
    BOOTSTRAP_RESAMPLES,
    MIN_SEEDS,
    claims_table,
    level_names,
)
from ccrl.experiments.evaluate import (
    EPISODE_METRICS,
    EPISODES_CSV,
    EpisodesConfig,
    PolicyKind,
    baseline,
    checkpoint_subjects,
    evaluate_on_map,
    mean_std_text,
    steps_text,
    write_csv,
)
from ccrl.experiments.metrics import (
    EMA_TAU,
    SAMPLE_EFFICIENCY_THRESHOLD,
    ema,
    mean_std,
    summarise,
    transitions_to_reach,
)
from ccrl.training.checkpoint import CHECKPOINT_NAME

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


# -- reading -------------------------------------------------------------------------------
def _algorithm_key(name: str) -> tuple[int, str]:
    return (KNOWN_ALGORITHMS.index(name) if name in KNOWN_ALGORITHMS else len(KNOWN_ALGORITHMS),
            name)


def display_name(algorithm: str) -> str:
    return DISPLAY_NAMES.get(algorithm, algorithm)


def colour(algorithm: str, all_algorithms: Sequence[str]) -> str:
    """The same colour for an algorithm in every figure of one report."""
    ordered = sorted(set(all_algorithms) | set(KNOWN_ALGORITHMS), key=_algorithm_key)
    return f"C{ordered.index(algorithm) % 10}"


def read_run(path: Path) -> Run:
    """A run directory: its ``metrics.csv`` and the algorithm and seed of its config."""
    config_file = path / ".hydra" / "config.yaml"
    config = OmegaConf.load(config_file) if config_file.is_file() else OmegaConf.create({})
    algorithm = str(OmegaConf.select(config, "algorithm.name", default=None) or path.name)
    seed = OmegaConf.select(config, "seed", default=None)
    with (path / "metrics.csv").open(newline="") as file:
        rows = list(csv.DictReader(file))
    by_level: dict[int, list[dict]] = defaultdict(list)
    for row in rows:
        by_level[int(row["level"])].append(row)
    levels = {
        level: LevelCurve(
            level, level_rows[0].get("map", f"L{level}"),
            np.array([float(r["vector_step"]) for r in level_rows]),
            np.array([float(r["level_transitions"]) for r in level_rows]),
            np.array([float(r["explore_rate"]) for r in level_rows]),
        )
        for level, level_rows in sorted(by_level.items())
    }
    switches = [int(float(a["vector_step"])) for a, b in zip(rows, rows[1:])
                if int(b["stage"]) > int(a["stage"])]
    return Run(path, algorithm, int(seed) if seed is not None else -1, levels, switches)


def find_runs(root: Path) -> list[Run]:
    """Every training run at or below ``root``, by algorithm then seed; a run with no
    evaluation yet (a crashed or just-started run's empty ``metrics.csv``) is skipped
    with a warning."""
    paths = sorted({p.parent for p in root.glob("**/metrics.csv")
                    if REPORT_DIR not in p.relative_to(root).parts[:1]})
    runs = []
    for run in map(read_run, paths):
        if run.levels:
            runs.append(run)
        else:
            log.warning("%s: no evaluation in its metrics.csv; left out of the report",
                        run.path)
    return sorted(runs, key=lambda run: (_algorithm_key(run.algorithm), run.seed, str(run.path)))


def find_episodes(root: Path, maps: Sequence[str] | None = None) -> list[dict]:
    """Per-episode evaluation rows at or below ``root``; a row found in several files
    (a run's own and a combined ``out_dir``) counts once.

    ``maps`` keeps only those maps. By default, when ``root`` has its own evaluation file
    (``ccrl-evaluate ... out_dir=ROOT``, the sweep's evaluation), only the maps it names
    count, so a side evaluation inside a run directory does not become a bar of Fig. 5.
    """
    if maps is None and (root / EPISODES_CSV).is_file():
        with (root / EPISODES_CSV).open(newline="") as file:
            maps = sorted({row["map"] for row in csv.DictReader(file)})
    rows, seen = [], set()
    for path in sorted(root.glob(f"**/{EPISODES_CSV}")):
        if path.relative_to(root).parts[0] == REPORT_DIR:
            continue
        with path.open(newline="") as file:
            for row in csv.DictReader(file):
                if maps is not None and row["map"] not in maps:
                    continue
                key = tuple(row.get(k, "") for k in ("policy", "checkpoint", "map",
                                                     "eval_seed", "episode"))
                if key not in seen:
                    seen.add(key)
                    rows.append(row)
    return rows


# -- Table I -------------------------------------------------------------------------------
def sample_efficiency(runs: list[Run], threshold: float = SAMPLE_EFFICIENCY_THRESHOLD,
                      tau: float = EMA_TAU) -> list[dict]:
    """Table I rows: one per algorithm and level, transitions over the seeds."""
    table = []
    algorithms = sorted({run.algorithm for run in runs}, key=_algorithm_key)
    for algorithm in algorithms:
        group = [run for run in runs if run.algorithm == algorithm]
        for level, name in level_names(runs).items():
            # A run whose curriculum never got to the level did not reach it either.
            reach = {start: [(run.seed, transitions_to_reach(
                run.levels[level].level_transitions, run.levels[level].explore_rate,
                threshold, tau, debiased=start == "debiased")
                if level in run.levels else float("nan")) for run in group]
                for start in ("first", "debiased")}
            values = reach["first"]
            mean, std = mean_std([value for _, value in values])
            debiased = [value for _, value in reach["debiased"]]
            debiased_mean, debiased_std = mean_std(debiased)
            # Where the runs stood at their last evaluation, so that a budget too short
            # to reach the threshold shows how far from it each level was.
            curves = [run.levels[level] for run in group if level in run.levels]
            trained, _ = mean_std([curve.level_transitions[-1] for curve in curves])
            final_mean, final_std = mean_std([ema(curve.explore_rate, tau)[-1]
                                              for curve in curves])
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
            })
    return table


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
    return (f"{row[f'{prefix}transitions_mean'] / 1e3:.1f} +- "
            f"{row[f'{prefix}transitions_std'] / 1e3:.1f} ({row[f'{prefix}reached']}/{row['runs']})")


def _stopped_cell(row: dict) -> str:
    if not row["trained_runs"]:
        return "-"
    return (f"{row['final_ema_mean']:.2f} +- {row['final_ema_std']:.2f} after "
            f"{row['trained_transitions_mean'] / 1e3:.0f} ({row['trained_runs']}/{row['runs']})")


def write_sample_efficiency(table: list[dict], out_dir: Path, threshold: float, tau: float):
    write_csv(out_dir / "sample_efficiency.csv", table)
    lines = [
        "# Sample efficiency (the paper's Table I)", "",
        f"Transitions sampled on a level (x10^3) when the EMA (tau = {tau}) of its "
        f"evaluation exploration rate first reaches {threshold}: mean +- std over the seeds "
        "that reach it, and (seeds that reach it / runs); a run that never trained on the "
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
        "evaluation, mean +- std over the runs that trained on the level, after the "
        "transitions sampled on it by then (x10^3, mean), and (runs that trained on it / "
        "runs).", "",
        *_level_table(table, _stopped_cell),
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
                         threshold: float) -> int:
    """Writes Fig. 4(a) and 4(b) into one PNG; returns the seed shown in 4(a)."""
    algorithms = sorted({run.algorithm for run in runs}, key=_algorithm_key)
    names = level_names(runs)
    seeds = sorted({run.seed for run in runs})
    if curve_seed is None:
        common = [s for s in seeds if all(any(r.seed == s and r.algorithm == a for r in runs)
                                          for a in algorithms)]
        curve_seed = (common or seeds)[0]
    figure = Figure(figsize=(4.2 * max(len(algorithms), len(names), 3), 9.0),
                    layout="constrained")
    top, bottom = figure.subfigures(2, 1)
    top.suptitle(f"Fig. 4(a): exploration rate on each level met so far, seed {curve_seed} "
                 f"(EMA, tau = {tau})\ndotted: stage switches (vertical) and the first rate "
                 "of each level that joins (horizontal)")
    bottom.suptitle("Fig. 4(b): exploration rate against the transitions sampled on each "
                    f"level, mean +- std over seeds (EMA, tau = {tau})\na curve ends where "
                    "its level leaves the training set; thin past the shortest run's end "
                    "(fewer seeds)")
    level_colour = {level: f"C{i % 10}" for i, level in enumerate(names)}

    axes = top.subplots(1, len(algorithms), sharey=True, squeeze=False)[0]
    for ax, algorithm in zip(axes, algorithms):
        run = next((r for r in runs if r.algorithm == algorithm and r.seed == curve_seed), None)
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
                      if run.algorithm == algorithm and level in run.levels]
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
    return curve_seed


# -- Fig. 5 --------------------------------------------------------------------------------
def generalization_table(episodes: list[dict]) -> list[dict]:
    """Per algorithm and test map, :func:`ccrl.experiments.metrics.summarise` of its episodes pooled
    over the seeds (the paper's 100 episodes per map: 20 per seed), map by map."""
    maps = list(dict.fromkeys(row["map"] for row in episodes))
    algorithms = sorted({row["algorithm"] for row in episodes}, key=_algorithm_key)
    table = []
    for name in maps:
        for algorithm in algorithms:
            rows = [r for r in episodes if r["algorithm"] == algorithm and r["map"] == name]
            if not rows:
                continue
            pooled = {key: [float(r[key]) for r in rows] for key in EPISODE_METRICS}
            seeds = {r.get("seed", "") for r in rows} - {""}
            table.append({"algorithm": algorithm, "map": name, "seeds": len(seeds),
                          **summarise(pooled)})
    return table


def write_generalization(table: list[dict], out_dir: Path) -> None:
    write_csv(out_dir / "generalization.csv", table)
    lines = [
        "# Generalisation to the test maps (the paper's Fig. 5)", "",
        "Per test map and algorithm, over the episodes of all its seeds pooled: final "
        "exploration rate, steps to 0.95 (the paper's exploration steps) and to 0.99 over "
        "the episodes that reached them (reached / episodes), path length in cells and the "
        "fraction of episodes ended by a collision.", "",
        *markdown_table(
            ["map", "algorithm", "seeds", "exploration rate", "steps to 0.95",
             "steps to 0.99", "path length", "collisions"],
            ([Path(row["map"]).name, display_name(row["algorithm"]), row["seeds"] or "-",
              mean_std_text(row, "explore_rate", 3), steps_text(row, "95"),
              steps_text(row, "99"), mean_std_text(row, "path_length", 1),
              f"{row['collision_rate']:.2f}"] for row in table)),
    ]
    (out_dir / "generalization.md").write_text("\n".join(lines) + "\n")


def plot_generalization(episodes: list[dict], out: Path) -> None:
    """Bars of final exploration rate and steps to 0.95, per test map and algorithm."""
    maps = list(dict.fromkeys(row["map"] for row in episodes))
    algorithms = sorted({row["algorithm"] for row in episodes}, key=_algorithm_key)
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
        for xi, top, note in zip(x, heights + spread, notes):
            steps_ax.annotate(note, (xi, top), xytext=(0, 3), textcoords="offset points",
                              ha="center", va="bottom", fontsize="x-small", rotation=90)
    rate_ax.set_ylabel("final exploration rate")
    rate_ax.set_ylim(0, 1.05)
    figure.legend(loc="outside lower center", ncols=min(len(algorithms), 5), fontsize="small")
    steps_ax.set_ylabel("steps to exploration rate 0.95")
    steps_ax.set_title("episodes that reached 0.95 (counts above the bars: reached / episodes)",
                       fontsize="small")
    steps_ax.set_xticks(positions, [Path(name).name for name in maps])
    steps_ax.set_xlabel("test map")
    steps_ax.margins(y=0.2)
    steps_ax.set_ylim(bottom=0)  # an error bar below zero steps means nothing
    for ax in (rate_ax, steps_ax):
        ax.grid(axis="y", alpha=0.3)
    figure.savefig(out, dpi=110)


# -- the claims ----------------------------------------------------------------------------
def _claim_number(row: dict, value: float) -> str:
    if math.isnan(value):
        return "-"
    return f"{value / 1e3:.1f}" if row["claim"] == "Table I" else f"{value:.3f}"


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
        f"tell\": it holds 0, or a side has fewer than {MIN_SEEDS} seeds; \"no claim\": the "
        "paper claims nothing there (Table I's first level). Table I counts "
        "x10^3 transitions over the seeds that reached the threshold (lower is better); "
        "Fig. 4(a) takes every evaluation of a level after its own stage ended; Fig. 5 "
        "takes each seed's mean over its episodes on a map (of the final exploration rate, "
        "and of whether it reached 0.95), and per set of maps the mean of those.", "",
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
    ended = "collision" if metrics["collision"][0] else f"{steps} steps"
    who = display_name(subject.algorithm) + (f" (seed {subject.seed})" if subject.seed != "" else "")
    ax.set_title(f"Fig. 6: {who} on {map_spec}\nexploration rate {rate:.3f} at the "
                 f"end of the episode ({ended}, path {int(metrics['path_length'][0])} cells)")
    swatches = [
        Patch(facecolor="white", edgecolor="0.5", label="known free"),
        Patch(facecolor="black", label="known wall"),
        Patch(facecolor=np.array(UNSEEN_COLOURS[0]) / 255, edgecolor="0.5",
              label="free, not yet seen"),
        Patch(facecolor=np.array(UNSEEN_COLOURS[255]) / 255, label="wall, not yet seen"),
        Patch(facecolor=np.array(OBSTACLE_COLOUR) / 255, label="random obstacle"),
        Patch(facecolor=np.array(TRAIL_COLOUR) / 255, label="trajectory"),
        Patch(facecolor=np.array(AGENT_COLOUR) / 255, label="agent (yellow tick: heading)"),
        Patch(facecolor=np.array(UNSEEN_COLOURS[128]) / 255, label="outside the building"),
    ]
    figure.legend(handles=swatches, loc="outside lower center", ncols=4, fontsize="small")
    figure.savefig(out, dpi=110)
    return rate


def default_mapping_checkpoint(runs: list[Run]) -> Path | None:
    """The first run's checkpoint, CCPPO first (runs are sorted by algorithm, seed)."""
    for run in runs:
        if (run.path / CHECKPOINT_NAME).is_file():
            return run.path / CHECKPOINT_NAME
    return None


def report(args: argparse.Namespace) -> list[Path]:
    """Writes every output that the directory's contents allow; returns their paths."""
    root = args.dir
    if not root.is_dir():
        raise ReportError(f"{root}: no such directory")
    out_dir = args.out or root / REPORT_DIR
    runs, episodes = find_runs(root), find_episodes(root, args.test_maps)
    if not runs and not episodes:
        raise ReportError(f"{root}: no training runs (metrics.csv) or evaluation results "
                          f"({EPISODES_CSV}) in it")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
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
        if args.mapping_policy:
            subject = baseline(PolicyKind(args.mapping_policy))
        else:
            checkpoint = args.mapping_checkpoint or default_mapping_checkpoint(runs)
            subject = checkpoint_subjects(checkpoint, "cpu")[0] if checkpoint else None
        if subject is None:
            print("ccrl-report: no checkpoint for the mapping pictures; give "
                  "--mapping-checkpoint or --mapping-policy", file=sys.stderr)
        for map_spec in args.maps if subject else []:
            out = out_dir / f"mapping_{Path(map_spec).stem}.png"
            plot_mapping(subject, map_spec, out, seed=args.seed, max_steps=args.max_steps,
                         greedy=args.greedy)
            written.append(out)
    return written
