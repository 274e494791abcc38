"""The results store: an evaluation's rows in a directory's ``evaluation.csv`` (one row
per policy and map), ``evaluation.json`` (the same rows) and ``evaluation_episodes.csv``
(one row per episode), merged with the rows already there.

Rows of the same policy, checkpoint and map are replaced, others kept; evaluations
writing into one directory at once take its lock in turn (:func:`results_lock`). Each row
names its test in ``protocol`` (:func:`evaluation_protocol`), so that a row of another
test is never replaced (:func:`protocol_clash`), and its format in ``format``: rows are
read through :func:`ccrl.training.formats.upgrade_result_row` (:func:`read_results`), so a
merge writes the rows an older ccrl wrote in today's format. Files are written beside their
place and renamed into it, so a reader never meets half a file.

Example:
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp())
    >>> row = {"policy": "frontier", "algorithm": "frontier", "seed": "", "checkpoint": "",
    ...        "map": "tiny/box", "explore_rate_mean": 0.98}
    >>> write_results(out, [row], [])
    >>> json.loads((out / RESULTS_JSON).read_text())[0]["explore_rate_mean"]
    0.98
"""

from __future__ import annotations

import csv
import dataclasses
import fcntl
import json
import math
import os
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Any

from ccrl.env.buildings import is_generated_level
from ccrl.experiments.evaluation_config import EvaluateConfig
from ccrl.experiments.metrics import REACH_THRESHOLDS, ROBOT_PATH_LENGTH
from ccrl.settings import describe_keys
from ccrl.training.formats import (
    FORMAT_KEY,
    RESULT_ROW_FORMAT,
    UNRECORDED_REST,
    upgrade_result_row,
)

RESULTS_CSV, RESULTS_JSON, EPISODES_CSV = (
    "evaluation.csv", "evaluation.json", "evaluation_episodes.csv")
#: The lock file that evaluations writing into one directory take in turn.
RESULTS_LOCK = ".ccrl-evaluate.lock"
#: Columns that name a result row; the metrics follow them.
ID_COLUMNS = ("policy", "algorithm", "seed", "checkpoint", "map")
COUNT_COLUMNS = ("eval_seed", "episodes", "episode", "benchmark_seed", "buildings", "sets",
                 "num_robots")
#: The settings a team brought, at one robot's values, which a protocol leaves out.
ONE_ROBOT_SETTINGS = {"num_robots": "1", "robot_reward": "team"}
#: The metrics of each row of :data:`EPISODES_CSV`, after its ids.
EPISODE_METRICS = ("explore_rate", *(f"steps_{t}" for t in REACH_THRESHOLDS), "path_length",
                   "collision", "length")
#: A team's episode rows add these (``num_robots`` among their ids): each robot's path
#: length (``path_length_robot_<i>``), then :data:`TEAM_METRICS`.
TEAM_METRICS = ("overlap", "teammate_collision")


def episode_columns(metrics) -> list[str]:
    """The metrics of an episode row, in order, of the names in ``metrics`` (per-episode
    arrays, or a row's columns): :data:`EPISODE_METRICS`, then a team's (each robot's path
    length, :data:`TEAM_METRICS`) where it has them."""
    robots = sorted((name for name in metrics if name.startswith(ROBOT_PATH_LENGTH)),
                    key=lambda name: int(name.removeprefix(ROBOT_PATH_LENGTH)))
    return [*EPISODE_METRICS, *robots, *(name for name in TEAM_METRICS if name in metrics)]


def read_rows(path: Path) -> list[dict]:
    """The rows of the CSV file ``path`` as dicts of text; none if there is no file."""
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def read_results(path: Path) -> list[dict]:
    """The rows of ``path`` (an :data:`RESULTS_CSV` or :data:`EPISODES_CSV`) in today's
    format (:func:`ccrl.training.formats.upgrade_result_row`); none if there is no file."""
    return [upgrade_result_row(row, str(path)) for row in read_rows(path)]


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
    if key in COUNT_COLUMNS or key == FORMAT_KEY or key.startswith("reached_"):
        return int(float(value))
    number = float(value)
    return None if math.isnan(number) else number


def _row_key(row: dict) -> tuple[str, str, str]:
    """What a row is of: (policy, checkpoint, map)."""
    return str(row["policy"]), str(row["checkpoint"]), str(row["map"])


def write_results(out_dir: Path, results: list[dict], episodes: list[dict]) -> None:
    """Merge summary and per-episode rows into ``out_dir``'s three files: rows of the
    same (policy, checkpoint, map) are replaced, others kept, every row in today's format
    (``format`` :data:`~ccrl.training.formats.RESULT_ROW_FORMAT`). Concurrent calls on one
    directory (two ``ccrl-evaluate`` runs) keep both's rows (:func:`results_lock`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    new = {_row_key(row) for row in results}
    with results_lock(out_dir):  # another evaluation's read-merge-write waits for ours
        for name, rows in ((RESULTS_CSV, results), (EPISODES_CSV, episodes)):
            kept = [row for row in read_results(out_dir / name) if _row_key(row) not in new]
            write_csv(out_dir / name,
                      kept + [{**row, FORMAT_KEY: RESULT_ROW_FORMAT} for row in rows])
        merged = [{key: _json_value(key, value) for key, value in row.items()}
                  for row in read_rows(out_dir / RESULTS_CSV)]
        partial = out_dir / f"{RESULTS_JSON}.{os.getpid()}.partial"
        partial.write_text(json.dumps(merged, indent=2) + "\n")
        os.replace(partial, out_dir / RESULTS_JSON)


def evaluation_protocol(config: EvaluateConfig) -> str:
    """What makes two evaluations of one policy on one map the same test: the episodes'
    seed and settings, and every sensing override (the checkpoint's own sensing is the same
    for the same checkpoint). Recorded in each row, so that rows of another test are never
    replaced by this one's. A team's names its size (``num_robots=2``) and its robots'
    rewards unless they are the team's; one robot's names neither
    (:data:`ONE_ROBOT_SETTINGS`), as before teams."""
    episodes = dataclasses.asdict(config.eval)
    sensing = {key: value for key, _, value in describe_keys(type(config.env), config.env)
               if value is not None}
    if any(is_generated_level(spec) for spec in config.maps.test):
        sensing.update(benchmark_size=config.maps.benchmark_size,
                       benchmark_seed=config.maps.benchmark_seed)
    parts = {"seed": config.seed, **episodes, **sensing}
    # One robot's test reads as it did before teams: their settings at one robot's values
    # are left out.
    for name, default in ONE_ROBOT_SETTINGS.items():
        if name in parts and _plain_text(parts[name]) == default:
            del parts[name]
    return " ".join(f"{key}={_plain_text(value)}" for key, value in parts.items())


def _plain_text(value) -> str:
    return value.value if isinstance(value, Enum) else str(value)


def _same_test(recorded: str, protocol: str) -> bool:
    """Whether a row's ``recorded`` protocol is the test ``protocol`` describes: the same
    text, or, where it ends in :data:`~ccrl.training.formats.UNRECORDED_REST` (a row of an
    older format, which recorded only the protocol's first words), one that starts with
    what comes before that."""
    known = recorded.removesuffix(UNRECORDED_REST)
    return recorded == protocol or (known != recorded and protocol.startswith(known))


def protocol_clash(out_dir: Path, keys: list[tuple[str, str, str]], protocol: str) -> str | None:
    """Where ``out_dir``'s ``evaluation.csv`` holds a row of one of ``keys`` (policy,
    checkpoint, map) from another test than ``protocol``, which writing there would replace:
    ``"holds POLICY on MAP from another test (...)"``, else None."""
    wanted = set(keys)
    for old in read_results(out_dir / RESULTS_CSV):
        key = _row_key(old)
        if key in wanted and not _same_test(old["protocol"], protocol):
            return (f"holds {key[0]} on {key[2]} from another test "
                    f"({old['protocol']}; this one: {protocol})")
    return None
