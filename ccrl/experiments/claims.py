"""The paper's three claims, tested with the training seed as the unit.

- Table I: CCPPO samples fewer transitions than PPO before a level's EMA reaches 0.95;
- Fig. 4(a): CCPPO forgets less than CPPO, that is it explores the levels it has already
  passed better once the curriculum has moved on;
- Fig. 5: CCPPO generalises best to the unseen test maps.

Beside them, where the runs hold a team (``env.num_robots`` above 1) and one robot of the
same algorithm, the team against the robot (:func:`team_comparisons`): steps to 0.95 on
the test maps, those steps times the robots (0 difference: the team exactly halves them,
for two), and each level's rate at its first evaluation (what the earlier stages
transferred to it).

The paper states them from means over five seeds. Here each becomes a difference of means
over seeds, ``mean(CCPPO) - mean(other)``, with a 95 % bootstrap interval (the seeds of
each algorithm resampled with replacement, independently), and a verdict: ``holds`` when
the interval lies wholly on the claimed side of 0, ``reversed`` when it lies wholly on the
other side, ``could not tell`` when it holds 0 or either side has fewer than
:data:`MIN_SEEDS` seeds. A percentile bootstrap over five seeds is a rough interval: it
says how much the seeds disagree, not more.

Example:
    >>> difference, low, high = bootstrap_difference([1.0, 1.1, 0.9], [0.5, 0.6, 0.4])
    >>> round(difference, 2), bool(low > 0)
    (0.5, True)
    >>> verdict(0.5, 0.3, 0.7, better="higher")
    'holds'
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ccrl.experiments.metrics import (
    EMA_TAU,
    SAMPLE_EFFICIENCY_THRESHOLD,
    transitions_to_reach,
)

#: Fewer seeds than this on either side of a comparison: no verdict.
MIN_SEEDS = 2
BOOTSTRAP_RESAMPLES = 10_000
INTERVAL = 0.95


@dataclass(frozen=True)
class Comparison:
    """One row: CCPPO against ``other`` on one measure at one place (a level or maps)."""

    claim: str
    measure: str
    where: str
    ours: str
    other: str
    better: str  # "lower" or "higher": the claimed direction for ``ours``; "none": no claim
    ours_values: tuple[float, ...]
    other_values: tuple[float, ...]

    def row(self) -> dict:
        ours, other = np.array(self.ours_values), np.array(self.other_values)
        enough = min(ours.size, other.size) >= MIN_SEEDS
        difference, low, high = (bootstrap_difference(ours, other) if enough
                                 else (_mean(ours) - _mean(other), math.nan, math.nan))
        return {"claim": self.claim, "measure": self.measure, "where": self.where,
                "algorithm": self.ours, "other": self.other, "better": self.better,
                "seeds": ours.size, "other_seeds": other.size,
                "mean": _mean(ours), "other_mean": _mean(other), "difference": difference,
                "low": low, "high": high,
                "verdict": ("no claim" if self.better == "none"
                            else verdict(difference, low, high, self.better) if enough
                            else "could not tell")}


def _mean(values: np.ndarray) -> float:
    return float(values.mean()) if values.size else math.nan


def bootstrap_difference(ours: Sequence[float], other: Sequence[float], *,
                         resamples: int = BOOTSTRAP_RESAMPLES, interval: float = INTERVAL,
                         seed: int = 0) -> tuple[float, float, float]:
    """``mean(ours) - mean(other)`` and its percentile bootstrap interval, each group
    resampled with replacement on its own (the groups are different seeds' runs, not
    pairs). Deterministic for a given ``seed``."""
    ours, other = np.asarray(ours, dtype=np.float64), np.asarray(other, dtype=np.float64)
    rng = np.random.default_rng(seed)
    resampled = (rng.choice(ours, size=(resamples, ours.size)).mean(axis=1)
                 - rng.choice(other, size=(resamples, other.size)).mean(axis=1))
    low, high = np.quantile(resampled, [(1 - interval) / 2, (1 + interval) / 2])
    return float(ours.mean() - other.mean()), float(low), float(high)


def verdict(difference: float, low: float, high: float, better: str) -> str:
    """``holds`` / ``reversed`` / ``could not tell`` for an interval and a claimed
    direction (``better="lower"``: ours should be smaller)."""
    sign = -1.0 if better == "lower" else 1.0
    if sign * low > 0 and sign * high > 0:
        return "holds"
    if sign * low < 0 and sign * high < 0:
        return "reversed"
    return "could not tell"


# -- the three claims ----------------------------------------------------------------------
def level_names(runs) -> dict[int, str]:
    """``{level: "L<level> (<map name>)"}`` over the levels any run trained on, in order;
    runs that trained on other maps at one level give ``"L1 (box / loop)"``."""
    maps: dict[int, dict[str, None]] = defaultdict(dict)
    for run in runs:
        for level, curve in run.levels.items():
            maps[level].setdefault(Path(curve.map).name)
    return {level: f"L{level} ({' / '.join(maps[level])})" for level in sorted(maps)}


def sample_efficiency_comparisons(runs, ours: str = "ccppo", other: str = "ppo",
                                  threshold: float = SAMPLE_EFFICIENCY_THRESHOLD,
                                  tau: float = EMA_TAU) -> list[Comparison]:
    """Table I per level: transitions sampled on the level when its EMA first reaches
    ``threshold``, over the seeds that reached it (how many did is in the row). The paper
    claims CCPPO ahead on the last four levels only: on the first, CCPPO's first stage is
    PPO on that level alone, and the paper has PPO ahead there."""
    names = level_names(runs)
    first = min(names, default=None)
    comparisons = []
    for level, name in names.items():
        values = {}
        for algorithm in (ours, other):
            reached = [transitions_to_reach(run.levels[level].level_transitions,
                                            run.levels[level].explore_rate, threshold, tau)
                       for run in runs if run.group == algorithm and level in run.levels]
            values[algorithm] = tuple(v for v in reached if not math.isnan(v))
        comparisons.append(Comparison(
            "Table I", f"transitions to EMA {threshold}", name, ours, other,
            "lower" if level != first else "none", values[ours], values[other]))
    return comparisons


def passed_level_rates(run) -> np.ndarray:
    """Every evaluation of a level after the stage that brought the level in had ended
    (the levels a curriculum has moved on from); empty for a run of one stage."""
    rates = []
    for curve in run.levels.values():
        # An evaluation's stage: 1 + the switches (last steps of the stages left) before it.
        stages = np.searchsorted(run.switches, curve.vector_step, side="left")
        rates.append(curve.explore_rate[stages > stages[0]])
    return np.concatenate(rates) if rates else np.empty(0)


def forgetting_comparisons(runs, ours: str = "ccppo", other: str = "cppo") -> list[Comparison]:
    """Fig. 4(a): per run, the mean and the lowest evaluation exploration rate on the
    levels it had already passed (raw evaluations, no EMA)."""
    values = {}
    for algorithm in (ours, other):
        rates = [passed_level_rates(run) for run in runs if run.group == algorithm]
        values[algorithm] = [r for r in rates if r.size]
    return [
        Comparison("Fig. 4(a)", f"{name} rate on levels already passed", "training levels",
                   ours, other, "higher", tuple(float(reduce(r)) for r in values[ours]),
                   tuple(float(reduce(r)) for r in values[other]))
        for name, reduce in (("mean", np.mean), ("lowest", np.min))
    ]


#: Fig. 5's two measures, per episode: the final exploration rate, and whether the rate
#: reached 0.95 (the paper's exploration steps are counted only where it did).
EPISODE_MEASURES = {
    "final exploration rate": lambda row: float(row["explore_rate"]),
    "episodes reaching 0.95": lambda row: float(not math.isnan(float(row["steps_95"]))),
}


def generalization_comparisons(episodes: list[dict], ours: str = "ccppo",
                               others: Sequence[str] = ("cppo", "ppo")) -> list[Comparison]:
    """Fig. 5: per trained policy (algorithm and seed), the mean of each measure over its
    episodes on each test map, and over each set of maps (``paper/``, ``test/``: the map's
    folder) the mean of its per-map means."""
    places = _map_places(episodes)
    comparisons = []
    for measure, value in EPISODE_MEASURES.items():
        means = _policy_map_means(episodes, value)
        comparisons += [Comparison("Fig. 5", measure, where, ours, other, "higher",
                                   _seed_values(means, ours, chosen),
                                   _seed_values(means, other, chosen))
                        for other in others for where, chosen in places]
    return comparisons


def _map_places(episodes: list[dict]) -> list[tuple[str, list[str]]]:
    """Each folder of the episodes' maps (``paper/ (5 maps)``), then each map alone."""
    maps = list(dict.fromkeys(row["map"] for row in episodes))
    places = [(f"{folder}/ ({len(chosen)} maps)", chosen) for folder, chosen in (
        (folder, [m for m in maps if str(Path(m).parent) == folder])
        for folder in dict.fromkeys(str(Path(m).parent) for m in maps))]
    return places + [(name, [name]) for name in maps]


def _policy_map_means(episodes: list[dict], value) -> dict[tuple[str, str], dict[str, float]]:
    """``{(algorithm, seed): {map: mean of value(episode)}}`` over the trained policies
    (a baseline has no seed to compare over); NaN values (a measure an episode has not
    got) are left out, and a map where every episode's is NaN has a NaN mean."""
    values: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in episodes:
        if row.get("seed", "") != "":
            values[(row["algorithm"], str(row["seed"]))][row["map"]].append(value(row))
    return {policy: {name: _mean(np.array([x for x in v if not math.isnan(x)]))
                     for name, v in by_map.items()}
            for policy, by_map in sorted(values.items())}


def _seed_values(means: dict[tuple[str, str], dict[str, float]], algorithm: str,
                 chosen: list[str]) -> tuple[float, ...]:
    """One value per seed of ``algorithm`` that was evaluated on every map of ``chosen``
    and has a value on each."""
    per_seed = (float(np.mean([by_map[name] for name in chosen]))
                for (policy, _), by_map in means.items()
                if policy == algorithm and all(name in by_map for name in chosen))
    return tuple(value for value in per_seed if not math.isnan(value))


def _robots(run) -> int:
    return int(run.config.get("env.num_robots", 1) or 1)


def team_comparisons(runs, episodes: list[dict]) -> list[Comparison]:
    """Each team's group (``env.num_robots`` above 1) against each one-robot group of the
    same algorithm: on the test maps, each seed's mean steps to 0.95 over its episodes
    that reached it (``lower``), the same times the robots (no claim: for two robots a
    difference of 0 is a team that exactly halves the steps, below 0 more than halves
    them), and on each level after the first, its rate at its first evaluation (no claim:
    whether the earlier stages' transfer holds for the team)."""
    robots = {run.group: _robots(run) for run in runs}
    algorithm = {run.group: run.algorithm for run in runs}
    pairs = [(team, one) for team, count in robots.items() if count > 1
             for one, single in robots.items() if single == 1 and algorithm[one] == algorithm[team]]
    names = level_names(runs)
    steps = _policy_map_means(episodes, lambda row: float(row["steps_95"]))
    comparisons = []
    for team, one in pairs:
        for where, chosen in _map_places(episodes):
            ours, other = _seed_values(steps, team, chosen), _seed_values(steps, one, chosen)
            comparisons.append(Comparison("Team", "steps to 0.95", where, team, one,
                                          "lower", ours, other))
            comparisons.append(Comparison(
                "Team", f"steps to 0.95 x robots ({robots[team]} against 1)", where, team, one,
                "none", tuple(value * robots[team] for value in ours), other))
        for level, name in list(names.items())[1:]:
            first = {group: tuple(float(run.levels[level].explore_rate[0]) for run in runs
                                  if run.group == group and level in run.levels)
                     for group in (team, one)}
            comparisons.append(Comparison("Team", "rate at its first evaluation", name,
                                          team, one, "none", first[team], first[one]))
    return comparisons


def claims_table(runs, episodes: list[dict], threshold: float = SAMPLE_EFFICIENCY_THRESHOLD,
                 tau: float = EMA_TAU) -> list[dict]:
    """Every comparison the runs and episodes allow: Table I and forgetting where both
    algorithms have training runs, Fig. 5 where both have evaluated seeds, a team against
    one robot (:func:`team_comparisons`) where the runs hold both. An algorithm is
    a run's group (``ccrl.experiments.report.group_runs``): where an algorithm has several,
    their names carry the keys that tell them apart, and none is compared."""
    trained = {run.group for run in runs}
    evaluated = {row["algorithm"] for row in episodes if row.get("seed", "") != ""}
    comparisons = []
    if {"ccppo", "ppo"} <= trained:
        comparisons += sample_efficiency_comparisons(runs, threshold=threshold, tau=tau)
    if {"ccppo", "cppo"} <= trained:
        comparisons += forgetting_comparisons(runs)
    if "ccppo" in evaluated:
        comparisons += generalization_comparisons(
            episodes, others=[name for name in ("cppo", "ppo") if name in evaluated])
    comparisons += team_comparisons(runs, episodes)
    return [comparison.row() for comparison in comparisons
            if comparison.ours_values or comparison.other_values]
