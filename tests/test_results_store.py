"""The results store: rows merged by policy, checkpoint and map, concurrent writers,
and rows of another test never replaced."""

import csv
import json
import subprocess
import sys

import pytest
from evaluation_runs import config

from ccrl.experiments.evaluate import run
from ccrl.experiments.evaluation_config import PolicyKind
from ccrl.experiments.results_store import write_csv, write_results
from ccrl.training.config import ConfigError


def test_results_merge_by_policy_and_map(tmp_path):
    def rows(policy, value):
        return [{"policy": policy, "algorithm": policy, "seed": "", "checkpoint": "",
                 "map": "m", "eval_seed": 0, "episodes": 1, "explore_rate_mean": value}]

    write_results(tmp_path, rows("frontier", 0.5), [])
    write_results(tmp_path, rows("random", 0.1), [])
    write_results(tmp_path, rows("frontier", 0.9), [])
    summary = {row["policy"]: row["explore_rate_mean"]
               for row in json.loads((tmp_path / "evaluation.json").read_text())}
    assert summary == {"frontier": 0.9, "random": 0.1}


def test_two_runs_whose_policies_share_a_name_keep_their_rows_side_by_side(tmp_path):
    def rows(checkpoint, value):
        return [{"policy": "ccppo seed=1", "algorithm": "ccppo", "seed": 1,
                 "checkpoint": checkpoint, "map": "m", "eval_seed": 0, "episodes": 1,
                 "explore_rate_mean": value}]

    write_results(tmp_path, rows("a/last.pt", 0.5), rows("a/last.pt", 0.5))
    write_results(tmp_path, rows("b/last.pt", 0.7), rows("b/last.pt", 0.7))
    write_results(tmp_path, rows("a/last.pt", 0.6), rows("a/last.pt", 0.6))  # a again
    for name in ("evaluation.csv", "evaluation_episodes.csv"):
        with (tmp_path / name).open() as file:
            kept = {row["checkpoint"]: float(row["explore_rate_mean"])
                    for row in csv.DictReader(file)}
        assert kept == {"b/last.pt": 0.7, "a/last.pt": 0.6}


#: A process that merges ``count`` results of its own policy into ``out_dir``, one at a time.
_MERGER = """
import sys
from pathlib import Path
from ccrl.experiments.results_store import write_results
out_dir, name, count = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
sys.stdin.readline()  # both start together
for i in range(count):
    row = {"policy": f"{name}{i}", "algorithm": name, "seed": "", "checkpoint": "",
           "map": "m", "eval_seed": 0, "episodes": 1, "explore_rate_mean": 0.5}
    write_results(out_dir, [row], [row])
"""

@pytest.mark.slow
def test_evaluations_writing_into_one_out_dir_at_once_keep_each_others_rows(tmp_path):
    count = 40
    mergers = [subprocess.Popen([sys.executable, "-c", _MERGER, str(tmp_path), name,
                                 str(count)], stdin=subprocess.PIPE, text=True)
               for name in ("a", "b")]
    for merger in mergers:
        merger.stdin.write("go\n")
        merger.stdin.flush()
    for merger in mergers:
        merger.stdin.close()
        assert merger.wait(timeout=300) == 0
    expected = {f"{name}{i}" for name in ("a", "b") for i in range(count)}
    for name in ("evaluation.csv", "evaluation_episodes.csv"):
        with (tmp_path / name).open() as file:
            assert {row["policy"] for row in csv.DictReader(file)} == expected, name
    assert {row["policy"] for row in json.loads((tmp_path / "evaluation.json").read_text())
            } == expected


def test_rows_written_before_rows_named_their_test_count_their_seed_and_episodes(tmp_path):
    out = tmp_path / "out"
    run(config(policy=PolicyKind.frontier), out)
    for name in ("evaluation.csv", "evaluation_episodes.csv"):  # as older ccrl wrote them
        with (out / name).open() as file:
            rows = list(csv.DictReader(file))
        write_csv(
            out / name, [{k: v for k, v in row.items() if k != "protocol"} for row in rows])
    with pytest.raises(ConfigError, match="seed=0 episodes=4"):
        run(config(policy=PolicyKind.frontier, seed=1), out)
    run(config(policy=PolicyKind.frontier), out)  # seed 0 and 4 episodes: the same test
    with (out / "evaluation.csv").open() as file:
        assert all(row["protocol"] for row in csv.DictReader(file))
    # A row that records neither its seed nor its episode count is replaced, as before.
    write_csv(out / "evaluation.csv", [{"policy": "frontier", "checkpoint": "",
                                        "map": "tiny/box", "explore_rate_mean": 0.5}])
    run(config(policy=PolicyKind.frontier, seed=1), out)
    with (out / "evaluation.csv").open() as file:
        assert [row["eval_seed"] for row in csv.DictReader(file)] == ["1"]
