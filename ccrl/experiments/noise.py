"""The noise study: how a policy's exploration degrades as its lidar or its odometry gets worse.

Every policy plays the same seeded episodes (the same random obstacles and start poses, as
in ``ccrl-evaluate``) on every map once per noise setting, so the settings are paired:
a change in the exploration rate comes from the sensor, not from easier episodes. The
settings vary one kind of noise at a time from the noiseless sensor
(:func:`one_at_a_time`): Gaussian range noise alone, then dropout alone
(:class:`ccrl.env.lidar.LidarConfig` defines both), then odometry slip alone
(:mod:`ccrl.env.odometry`). Each policy senses as it was trained, with only the noise
replaced.

The lidar noise corrupts only the readings (the ``aux_obs`` features), not the known map
(docs/NOISE.md): a policy that acts on the map alone, such as the nearest-frontier
explorer, is a control whose rate must not move. Odometry slip corrupts the map itself
(the robot writes what it sees where it believes it is), so there every policy may suffer.

Outputs (:func:`write_study`): ``noise.csv``, one row per policy, map and setting with the
:func:`ccrl.experiments.metrics.summarise` columns, and ``noise.png``
(:func:`plot_noise_study`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ccrl.env.lidar import LidarConfig
from ccrl.env.odometry import check_slip
from ccrl.experiments.evaluation_config import EpisodesConfig
from ccrl.experiments.metrics import summarise
from ccrl.experiments.results_store import write_csv
from ccrl.experiments.rollouts import evaluate_on_map
from ccrl.experiments.subjects import Subject

#: The noise levels of docs/results/noise/ (range noise in reading units).
RANGE_NOISES = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2)
DROPOUTS = (0.0, 0.02, 0.05, 0.1, 0.3, 0.5)
#: Odometry slip: the probability that a forward move is miscounted by a cell.
SLIPS = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2)
#: The kinds of noise, as the study's columns name them.
KINDS = ("range_noise", "dropout", "odometry_slip")
STUDY_CSV, STUDY_PNG = "noise.csv", "noise.png"


@dataclass(frozen=True)
class NoiseSetting:
    """One robot: lidar ``range_noise`` (std in reading units) and ``dropout``
    (probability), and ``odometry_slip`` (probability per forward move)."""

    range_noise: float = 0.0
    dropout: float = 0.0
    odometry_slip: float = 0.0

    def __post_init__(self):
        LidarConfig(range_noise=self.range_noise, dropout=self.dropout)  # one-line ValueError
        check_slip(self.odometry_slip)


def one_at_a_time(range_noises: Sequence[float] = RANGE_NOISES,
                  dropouts: Sequence[float] = DROPOUTS,
                  slips: Sequence[float] = SLIPS) -> list[NoiseSetting]:
    """The noiseless robot, then each non-zero range noise alone, each non-zero dropout
    alone and each non-zero odometry slip alone (the noiseless point serves every sweep,
    so it runs once)."""
    return ([NoiseSetting()]
            + [NoiseSetting(range_noise=level) for level in range_noises if level > 0]
            + [NoiseSetting(dropout=level) for level in dropouts if level > 0]
            + [NoiseSetting(odometry_slip=level) for level in slips if level > 0])


def with_noise(subject: Subject, setting: NoiseSetting) -> Subject:
    """``subject`` sensing with its own lidar but the noise of ``setting``."""
    lidar = dataclasses.replace(subject.sensing.lidar, range_noise=setting.range_noise,
                                dropout=setting.dropout)
    sensing = subject.sensing.replace(lidar=lidar, odometry_slip=setting.odometry_slip)
    return dataclasses.replace(subject, sensing=sensing)


def noise_study(subjects: Sequence[Subject], maps: Sequence[str],
                settings: Sequence[NoiseSetting], episodes: EpisodesConfig, seed: int,
                progress=None) -> list[dict]:
    """One summary row per subject, setting and map (``progress(row)`` after each)."""
    rows = []
    for subject in subjects:
        for setting in settings:
            noisy = with_noise(subject, setting)
            for map_spec in maps:
                metrics = evaluate_on_map(noisy, map_spec, episodes, seed)[0]
                row = {"policy": subject.name, "map": map_spec,
                       **{kind: getattr(setting, kind) for kind in KINDS},
                       "eval_seed": seed, **summarise(metrics)}
                rows.append(row)
                if progress is not None:
                    progress(row)
    return rows


def _sweep(rows: list[dict], kind: str) -> list[dict]:
    """The rows of one sweep: those whose other kinds of noise are zero (a row written
    before a kind existed counts it as zero)."""
    others = [other for other in KINDS if other != kind]
    return sorted((row for row in rows if all(float(row.get(other, 0.0)) == 0.0
                                              for other in others)),
                  key=lambda row: float(row[kind]))


def plot_noise_study(rows: list[dict], out: Path) -> None:
    """Final exploration rate (top) and collision rate (bottom) against the noise level, one
    column per kind of noise the study varied (range noise, dropout, odometry slip): per
    policy a bold line of the mean over the maps and a thin line per map, in the policy's
    colour."""
    policies = list(dict.fromkeys(row["policy"] for row in rows))
    maps = list(dict.fromkeys(row["map"] for row in rows))
    labels = {"range_noise": "range noise (std, fraction of max range)",
              "dropout": "dropout (probability of no echo)",
              "odometry_slip": "odometry slip (probability per forward move)"}
    kinds = [(kind, label) for kind, label in labels.items()
             if any(float(row.get(kind, 0.0)) > 0 for row in rows)]
    metrics = (("explore_rate_mean", "final exploration rate"),
               ("collision_rate", "episodes ended by a collision"))
    figure = Figure(figsize=(5 * len(kinds), 7), layout="constrained")
    axes = figure.subplots(len(metrics), len(kinds), sharex="col", sharey="row",
                           squeeze=False)
    for row_axes, (metric, metric_label) in zip(axes, metrics):
        for axis, (kind, kind_label) in zip(row_axes, kinds):
            sweep = _sweep(rows, kind)
            for index, policy in enumerate(policies):
                mine = [row for row in sweep if row["policy"] == policy]
                levels = sorted({float(row[kind]) for row in mine})
                for map_spec in maps:
                    points = [row for row in mine if row["map"] == map_spec]
                    axis.plot([float(row[kind]) for row in points],
                              [float(row[metric]) for row in points],
                              color=f"C{index}", linewidth=0.8, alpha=0.35)
                means = [np.mean([float(row[metric]) for row in mine
                                  if float(row[kind]) == level]) for level in levels]
                axis.plot(levels, means, color=f"C{index}", linewidth=2.5, marker="o",
                          label=f"{policy} (mean of {len(maps)} maps)")
            axis.set_ylim(-0.03, 1.03)
            axis.grid(alpha=0.3)
            if metric == metrics[-1][0]:
                axis.set_xlabel(kind_label)
        row_axes[0].set_ylabel(metric_label)
    axes[0][0].legend(loc="lower left", fontsize="small")
    figure.suptitle("Thin lines: one map each")
    figure.savefig(out, dpi=120)


def write_study(rows: list[dict], out_dir: Path) -> list[Path]:
    """``noise.csv`` and ``noise.png`` in ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / STUDY_CSV, rows)
    plot_noise_study(rows, out_dir / STUDY_PNG)
    return [out_dir / STUDY_CSV, out_dir / STUDY_PNG]
