"""Exploration metrics: EMA smoothing, first crossings, per-episode efficiency, summaries.

Pure numpy on recorded traces, shared by :mod:`ccrl.experiments.rollouts` (test-map episodes) and
:mod:`ccrl.experiments.report` (training curves and the paper's Table I).

Conventions:

- An exploration rate is known map cells / all free and occupied cells, in [0, 1].
- Episode traces are indexed ``[copy, t]`` where column ``t`` is what the env returned
  after step ``t + 1``; the rate after the reset scan is given separately, so "steps to
  reach" counts env steps from the episode start (0 when the first scan already reaches).
- A copy's episode ends at its first ``done``; anything recorded after it is ignored.
- "Never reached" is NaN in per-episode arrays; summaries count the episodes that reached.
- Standard deviations are population ones (``ddof=0``), as ``numpy.std``.

Example:
    >>> ema([0.0, 1.0, 1.0], tau=0.9).round(3).tolist()
    [0.0, 0.1, 0.19]
    >>> first_reach([0.2, 0.96, 0.97], 0.95)
    1
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from ccrl.env.actions import FORWARD
from ccrl.env.episodes import in_first_episode

#: The paper's exploration-steps threshold, with Explore-Bench's 0.90 and 0.99 beside it.
REACH_THRESHOLDS = {"90": 0.90, "95": 0.95, "99": 0.99}
#: A team's metric of robot ``i``'s path length is ``path_length_robot_<i>``.
ROBOT_PATH_LENGTH = "path_length_robot_"
#: The paper's smoothing factor for training curves and Table I (its equation (5)).
EMA_TAU = 0.9
#: Table I's criterion: the EMA of a level's evaluation exploration rate reaches this.
SAMPLE_EFFICIENCY_THRESHOLD = 0.95


def ema(values: Sequence[float], tau: float = EMA_TAU, debiased: bool = False) -> np.ndarray:
    """Exponential moving average, ``ema_i = tau * ema_{i-1} + (1 - tau) * x_i``.

    The paper's equation (5) leaves the start open. By default the average starts at the
    first value, ``ema_0 = x_0``, so a curve starts where its first evaluation is.
    ``debiased`` starts it at 0 and divides by ``1 - tau^(i+1)`` (Adam's bias correction,
    what TensorBoard's smoothing slider shows, and so a likely source of the paper's
    figures): early values weigh more, so a level whose first evaluations are already high
    reaches a threshold sooner. Returns float64 of the same length (empty in, empty out).
    """
    values = np.asarray(values, dtype=np.float64)
    out = np.empty_like(values)
    running = 0.0 if debiased else (values[0] if values.size else 0.0)
    for i, value in enumerate(values):
        running = tau * running + (1.0 - tau) * value if (debiased or i) else value
        out[i] = running / (1.0 - tau ** (i + 1)) if debiased else running
    return out


def first_reach(values: Sequence[float], threshold: float) -> int | None:
    """Index of the first value ``>= threshold``, or None when none reaches it."""
    hits = np.flatnonzero(np.asarray(values, dtype=np.float64) >= threshold)
    return int(hits[0]) if hits.size else None


def transitions_to_reach(
    level_transitions: Sequence[float],
    explore_rate: Sequence[float],
    threshold: float = SAMPLE_EFFICIENCY_THRESHOLD,
    tau: float = EMA_TAU,
    debiased: bool = False,
) -> float:
    """Table I's sample efficiency of one run on one level.

    ``explore_rate`` is the level's evaluation exploration rate in evaluation order and
    ``level_transitions`` the transitions sampled on that level at each evaluation. Returns
    the transitions at the first evaluation whose EMA (:func:`ema`, started as
    ``debiased`` says) reaches ``threshold``, NaN if none.
    """
    index = first_reach(ema(explore_rate, tau, debiased), threshold)
    return float("nan") if index is None else float(np.asarray(level_transitions)[index])


def episode_lengths(done: np.ndarray) -> np.ndarray:
    """Steps of each copy's first episode (int [N]) from ``done`` bool [N, T].

    A copy with no ``done`` in the trace ran the whole trace: its length is ``T``
    (:func:`ccrl.env.episodes.in_first_episode`, the rule training's evaluations follow).
    """
    return in_first_episode(torch.as_tensor(np.asarray(done, dtype=bool))).sum(1).numpy()


def steps_to_reach(initial_rate: np.ndarray, rates: np.ndarray, lengths: np.ndarray,
                   threshold: float) -> np.ndarray:
    """Env steps until each copy's rate first reaches ``threshold`` within its episode.

    ``initial_rate`` [N] is the rate after the reset scan, ``rates`` [N, T] after each step,
    ``lengths`` [N] the episode lengths. Float [N], NaN where the episode never reached it.
    """
    trace = np.concatenate([np.asarray(initial_rate)[:, None], np.asarray(rates)], axis=1)
    if not np.issubdtype(trace.dtype, np.floating):
        trace = trace.astype(np.float64)
    in_episode = np.arange(trace.shape[1])[None] <= np.asarray(lengths)[:, None]
    # In the rates' own precision: the env's float32 rate of 90 of 100 cells is 0.9 there,
    # but 0.89999998 against the float64 threshold.
    reached = (trace >= trace.dtype.type(threshold)) & in_episode
    return np.where(reached.any(1), reached.argmax(1), np.nan).astype(np.float64)


def episode_metrics(
    initial_rate: np.ndarray,
    rates: np.ndarray,
    actions: np.ndarray,
    collision: np.ndarray,
    done: np.ndarray,
) -> dict[str, np.ndarray]:
    """Per-episode metrics of the first episode of each of N copies.

    Args:
        initial_rate: float [N], the exploration rate after the reset scan.
        rates: float [N, T], the rate after each step.
        actions: int [N, T], the action taken at each step (0 left, 1 forward, 2 right).
        collision: bool [N, T], the step was a move into an occupied cell.
        done: bool [N, T], the episode ended at that step.

    Returns arrays [N]: ``explore_rate`` (at the episode's end), ``steps_90``,
    ``steps_95``, ``steps_99`` (NaN if never reached), ``path_length`` (forward moves that
    did not collide, i.e. cells travelled), ``collision`` (1.0 if a collision ended the
    episode) and ``length`` (steps).
    """
    rates = np.asarray(rates)
    collision = np.asarray(collision, dtype=bool)
    lengths = episode_lengths(done)
    copies = np.arange(rates.shape[0])
    in_episode = np.arange(rates.shape[1])[None] < lengths[:, None]
    moved = (np.asarray(actions) == FORWARD) & ~collision & in_episode
    metrics = {"explore_rate": rates[copies, lengths - 1].astype(np.float64)}
    for name, threshold in REACH_THRESHOLDS.items():
        metrics[f"steps_{name}"] = steps_to_reach(initial_rate, rates, lengths, threshold)
    metrics["path_length"] = moved.sum(1).astype(np.float64)
    metrics["collision"] = collision[copies, lengths - 1].astype(np.float64)
    metrics["length"] = lengths.astype(np.float64)
    return metrics


def team_episode_metrics(
    initial_rate: np.ndarray,
    rates: np.ndarray,
    actions: np.ndarray,
    collision: np.ndarray,
    teammate_collision: np.ndarray,
    overlap_cells: np.ndarray,
    known_cells: np.ndarray,
    done: np.ndarray,
) -> dict[str, np.ndarray]:
    """Per-episode metrics of a team of R robots sharing one map, over N copies.

    Args:
        initial_rate, rates, done: as in :func:`episode_metrics` (the shared map's rate).
        actions: int [N, T, R], each robot's action at each step.
        collision: bool [N, T, R], the robot's move collided (with a wall, an obstacle or
            a teammate); any robot's collision ends the team's episode.
        teammate_collision: bool [N, T, R], that collision was with a teammate.
        overlap_cells: int [N, T], cells of the episode marked by two robots or more.
        known_cells: int [N, T], known cells of the shared map.

    Returns :func:`episode_metrics`'s arrays [N] for the team (``collision``: any robot's
    ended the episode; ``path_length``: the cells all robots travelled), then
    ``path_length_robot_<i>`` (:data:`ROBOT_PATH_LENGTH`) per robot, ``overlap``
    (overlap cells at the episode's end as a fraction of the known cells then) and
    ``teammate_collision`` (1.0 if a collision between robots ended the episode).
    """
    actions = np.asarray(actions)
    collision = np.asarray(collision, dtype=bool)
    lengths = episode_lengths(done)
    metrics = episode_metrics(initial_rate, rates, actions[..., 0], collision.any(-1), done)
    copies, last = np.arange(len(lengths)), lengths - 1
    in_episode = np.arange(actions.shape[1])[None, :, None] < lengths[:, None, None]
    moved = ((actions == FORWARD) & ~collision & in_episode).sum(1).astype(np.float64)
    metrics["path_length"] = moved.sum(-1)
    for robot in range(actions.shape[-1]):
        metrics[f"{ROBOT_PATH_LENGTH}{robot}"] = moved[:, robot]
    known = np.asarray(known_cells)[copies, last].astype(np.float64)
    metrics["overlap"] = np.asarray(overlap_cells)[copies, last] / np.maximum(known, 1.0)
    metrics["teammate_collision"] = np.asarray(teammate_collision, dtype=bool)[
        copies, last].any(-1).astype(np.float64)
    return metrics


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population std of the non-NaN values; (NaN, NaN) when there are none."""
    values = np.asarray(values, dtype=np.float64)
    values = values[~np.isnan(values)]
    if not values.size:
        return float("nan"), float("nan")
    return float(values.mean()), float(values.std())


def summarise(metrics: Mapping[str, Sequence[float]]) -> dict[str, float | int]:
    """One row of statistics over episodes from :func:`episode_metrics`-style arrays.

    ``<name>_mean`` / ``<name>_std`` for the exploration rate, steps and path length
    (steps over the episodes that reached the threshold), ``reached_<thr>`` counts,
    ``collision_rate`` (fraction of episodes ended by a collision) and ``episodes``; of a
    team's (:func:`team_episode_metrics`) also ``path_length_robot_<i>_mean`` / ``_std``,
    ``overlap_mean`` / ``_std`` and ``teammate_collision_rate``.
    """
    row: dict[str, float | int] = {"episodes": len(metrics["explore_rate"])}
    for name in ("explore_rate", *(f"steps_{t}" for t in REACH_THRESHOLDS), "path_length"):
        row[f"{name}_mean"], row[f"{name}_std"] = mean_std(metrics[name])
    for name in REACH_THRESHOLDS:
        row[f"reached_{name}"] = int(np.count_nonzero(~np.isnan(np.asarray(
            metrics[f"steps_{name}"], dtype=np.float64))))
    row["collision_rate"] = float(np.mean(metrics["collision"])) if row["episodes"] else float("nan")
    # A team's (team_episode_metrics): each robot's path, overlap, collisions between robots.
    for name in (name for name in metrics if name.startswith(ROBOT_PATH_LENGTH)):
        row[f"{name}_mean"], row[f"{name}_std"] = mean_std(metrics[name])
    if "overlap" in metrics:
        row["overlap_mean"], row["overlap_std"] = mean_std(metrics["overlap"])
        row["teammate_collision_rate"] = (float(np.mean(metrics["teammate_collision"]))
                                          if row["episodes"] else float("nan"))
    return row


def building_spread(explore_rate: Sequence[float], map_index: Sequence[int], num_maps: int,
                    threshold: float = REACH_THRESHOLDS["95"]) -> dict[str, float | int]:
    """How the final exploration rate spreads over the maps of a pool (the buildings of a
    generated test set), from one value per episode and the map it played (int in
    ``[0, num_maps)``); every map needs at least one episode.

    Each building's mean over its episodes first, then over the buildings: ``buildings``,
    ``building_explore_rate_std`` (population std of the building means),
    ``building_explore_rate_min`` (the worst building's mean) and
    ``buildings_explored_<thr>`` (the fraction of buildings whose mean reaches
    ``threshold``). With as many episodes per building, the mean of the building means is
    the episodes' mean (:func:`summarise`'s ``explore_rate_mean``).
    """
    rates = np.asarray(explore_rate, dtype=np.float64)
    maps = np.asarray(map_index, dtype=np.int64)
    counts = np.bincount(maps, minlength=num_maps)
    if counts.size != num_maps or (counts == 0).any():
        raise ValueError(f"every one of the {num_maps} maps needs an episode; episodes per "
                         f"map: {counts.tolist()}")
    means = np.bincount(maps, weights=rates, minlength=num_maps) / counts
    return {"buildings": num_maps,
            "building_explore_rate_std": float(means.std()),
            "building_explore_rate_min": float(means.min()),
            f"buildings_explored_{round(threshold * 100)}":
                float(np.mean(means >= threshold))}
