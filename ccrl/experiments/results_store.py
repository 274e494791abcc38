"""The results store: an evaluation's rows in a directory's ``evaluation.csv`` (one row
per policy and map), ``evaluation.json`` (the same rows) and ``evaluation_episodes.csv``
(one row per episode), merged with the rows already there.

Rows of the same policy, checkpoint and map are replaced, others kept; evaluations
writing into one directory at once take its lock in turn (:func:`results_lock`). Each row
names its test in ``protocol`` (:func:`evaluation_protocol`), so that a row of another
test is never replaced (:func:`protocol_clash`). Files are written beside their place and
renamed into it, so a reader never meets half a file.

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
from ccrl.experiments.metrics import REACH_THRESHOLDS
from ccrl.settings import describe_keys

RESULTS_CSV, RESULTS_JSON, EPISODES_CSV = (
    "evaluation.csv", "evaluation.json", "evaluation_episodes.csv")
#: The lock file that evaluations writing into one directory take in turn.
RESULTS_LOCK = ".ccrl-evaluate.lock"
#: Columns that name a result row; the metrics follow them.
ID_COLUMNS = ("policy", "algorithm", "seed", "checkpoint", "map")
COUNT_COLUMNS = ("eval_seed", "episodes", "episode", "benchmark_seed", "buildings", "sets")
#: The metrics of each row of :data:`EPISODES_CSV`, after its ids.
EPISODE_METRICS = ("explore_rate", *(f"steps_{t}" for t in REACH_THRESHOLDS), "path_length",
                   "collision", "length")


def read_rows(path: Path) -> list[dict]:
    """The rows of the CSV file ``path`` as dicts of text; none if there is no file."""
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
            kept = [row for row in read_rows(out_dir / name) if _row_key(row) not in new]
            write_csv(out_dir / name, kept + rows)
        merged = [{key: _json_value(key, value) for key, value in row.items()}
                  for row in read_rows(out_dir / RESULTS_CSV)]
        partial = out_dir / f"{RESULTS_JSON}.{os.getpid()}.partial"
        partial.write_text(json.dumps(merged, indent=2) + "\n")
        os.replace(partial, out_dir / RESULTS_JSON)


def evaluation_protocol(config: EvaluateConfig) -> str:
    """What makes two evaluations of one policy on one map the same test: the episodes'
    seed and settings, and every sensing override (the checkpoint's own sensing is the same
    for the same checkpoint). Recorded in each row, so that rows of another test are never
    replaced by this one's."""
    episodes = dataclasses.asdict(config.eval)
    sensing = {key: value for key, _, value in describe_keys(type(config.env), config.env)
               if value is not None}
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
    for old in read_rows(out_dir / RESULTS_CSV):
        key = _row_key(old)
        if key in wanted and not _same_test(old, protocol):
            return (f"holds {key[0]} on {key[2]} from another test "
                    f"({_row_protocol(old)}; this one: {protocol})")
    return None
