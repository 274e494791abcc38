"""What a training run shows and writes as it goes: ``metrics.csv``, the TorchRL logger,
the progress bar, the seconds per phase, and at the end ``summary.json`` and one line on
how the run ended. ``summary.json`` is read back through :func:`read_summary`, which brings
one of an older format to today's (:func:`ccrl.training.formats.upgrade_summary`).

``metrics.csv`` has one row per evaluation per level (:data:`METRIC_COLUMNS`); it is
rewritten from the checkpoint's rows when a run resumes, so it never holds an evaluation
the checkpoint lacks.
"""

from __future__ import annotations

import csv
import json
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ccrl.training.config import Config, plain_config
from ccrl.training.curriculum import Curriculum
from ccrl.training.formats import FORMAT_KEY, SUMMARY_FORMAT, FormatError, upgrade_summary
from ccrl.training.loggers import LOGS_DIR, log_videos, make_logger

#: The columns of ``metrics.csv``.
METRIC_COLUMNS = (
    "vector_step", "transitions", "stage", "level", "map", "level_transitions",
    "explore_rate", "return", "episode_steps",
)


class MetricsFile:
    """``metrics.csv``: one row per evaluation per level, rewritten from ``rows`` on open."""

    def __init__(self, path: Path, rows: list[dict]):
        self.rows = list(rows)
        self.file = open(path, "w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=METRIC_COLUMNS)
        self.writer.writeheader()
        self.writer.writerows(self.rows)
        self.file.flush()

    def write(self, rows: list[dict]) -> None:
        self.rows.extend(rows)
        self.writer.writerows(rows)
        self.file.flush()

    def close(self) -> None:
        self.file.close()


class Report:
    """What a run shows and writes as it goes: ``metrics.csv``, the TorchRL logger, the
    progress bar and the seconds spent per phase."""

    def __init__(self, config: Config, run_dir: Path, rows: list[dict], vector_step: int):
        self.metrics = MetricsFile(run_dir / "metrics.csv", rows)
        self.logs = run_dir / LOGS_DIR
        self.logger = make_logger(
            config.logger, run_dir,
            plain_config(config),
            resumed_at=vector_step if config.resume else None)
        self.bar = tqdm(total=config.train.max_steps, initial=vector_step, unit="step",
                        disable=not config.progress, dynamic_ncols=True)
        self.seconds: dict[str, float] = defaultdict(float)
        #: The latest exploration rate of each level evaluated so far, and the bar's text.
        self.latest: dict[int, float] = {}
        self.postfix = ""

    @contextmanager
    def timed(self, phase: str):
        started = time.perf_counter()
        yield
        self.seconds[phase] += time.perf_counter() - started

    def scalars(self, scalars: dict[str, float], step: int) -> None:
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(name, value, step=step)

    def show(self, text: str) -> None:
        """``text`` beside the progress bar."""
        self.bar.set_postfix_str(text)
        self.postfix = text

    def trained(self, stats: dict[str, float], steps: int, vector_step: int) -> None:
        """An update after ``steps`` more vectorised steps, with its loss statistics."""
        self.bar.update(steps)
        self.scalars({f"train/{k}": v for k, v in stats.items()}, vector_step)

    def evaluated(self, result: dict, curriculum: Curriculum, vector_step: int) -> None:
        """An evaluation (rows, scalars, videos and rates, as
        :func:`ccrl.training.loop.evaluation_record` gives them)."""
        self.latest.update(result["explore_rate"])
        self.metrics.write(result["rows"])
        self.scalars(result["scalars"], vector_step)
        log_videos(self.logger, self.logs, result["videos"], vector_step)
        self.show(progress_text(curriculum, self.latest))

    def close(self) -> None:
        self.bar.close()
        self.metrics.close()
        if self.logger is not None:
            self.logger.close()  # W&B and MLflow runs end here, their files complete


def progress_text(curriculum: Curriculum, latest: dict[int, float]) -> str:
    rates = " ".join(f"L{level + 1} {rate:.2f}" for level, rate in sorted(latest.items()))
    return f"stage {curriculum.stage_index + 1}/{len(curriculum.stages)} | {rates}"


def write_summary(run_dir: Path, counters: dict, curriculum: Curriculum, seconds: dict,
                   sampled: int, stopped_by: str | None = None,
                   rows: list[dict] = (), *, ended: str | None = None,
                   wall_s: float | None = None) -> dict:
    """The run's counters, its last evaluation and timings, written to ``summary.json``.
    The rate is of this process: the ``sampled`` transitions over its own phase seconds
    (a resumed run's earlier transitions took earlier seconds); ``wall_s`` is this
    process's wall clock from loading the maps to the end.

    ``format``: :data:`~ccrl.training.formats.SUMMARY_FORMAT`; ``converged``: the last stage
    met ``curriculum.threshold``; ``ended``: why the run ended, ``budget``, ``converged`` or
    the stop signal's name."""
    total = sum(value for key, value in seconds.items() if key != "first_update")
    last = [row for row in rows if row["vector_step"] == rows[-1]["vector_step"]] if rows else []
    summary = {
        FORMAT_KEY: SUMMARY_FORMAT,
        **counters,
        # The last evaluation's mean over its levels: what a sweeper optimises (objective=).
        "explore_rate": (round(float(np.mean([row["explore_rate"] for row in last])), 6)
                         if last else None),
        "stage": curriculum.stage_index + 1,
        "converged": curriculum.finished,
        "ended": ended,
        "level_transitions": curriculum.level_transitions,
        "seconds": {key: round(value, 2) for key, value in seconds.items()},
        "wall_s": None if wall_s is None else round(wall_s, 2),
        "transitions_per_s": round(sampled / total, 1) if total else None,
        "stopped_by": stopped_by,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def read_summary(path: Path) -> dict:
    """The ``summary.json`` at ``path`` in today's format; a one-line :class:`FormatError`
    naming it if it is not JSON or of a newer format."""
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise FormatError(f"{path}: not a run summary (not JSON: {error})") from None
    return upgrade_summary(summary, str(path))


def final_line(run_dir: Path, summary: dict) -> str:
    """One line on how a run ended, from its ``summary`` (today's format): directory, why
    it ended, transitions and wall clock, e.g. ``outputs/x: finished its budget at vector
    step 1024, 4,096 transitions in 12.3 s (333.0 transitions/s)``; ``ended`` where the
    summary does not say why (an upgraded one of format 1 not stopped by a signal)."""
    ended = summary["ended"]
    how = {"budget": "finished its budget", "converged": "converged",
           None: "ended"}.get(ended, f"stopped by {ended}")
    if how == "finished its budget" and summary["converged"]:
        how += " (its last stage converged)"
    text = (f"{run_dir}: {how} at vector step {summary['vector_step']}, "
            f"{summary['transitions']:,} transitions")
    if summary["wall_s"] is not None:
        text += f" in {summary['wall_s']:.1f} s"
    if summary["transitions_per_s"] is not None:
        text += f" ({summary['transitions_per_s']} transitions/s)"
    return text
