"""The results store: rows merged by policy, checkpoint and map, concurrent writers,
and rows of another test never replaced."""

import csv
import json
import re
import subprocess
import sys

import pytest
from evaluation_runs import config

from ccrl.experiments.evaluate import run
from ccrl.experiments.evaluation_config import PolicyKind
from ccrl.experiments.results_store import protocol_clash, write_csv, write_results
from ccrl.training.config import ConfigError
from ccrl.training.formats import RESULT_ROW_FORMAT, FormatError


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
        write_csv(out / name, [{k: v for k, v in row.items() if k not in ("protocol", "format")}
                               for row in rows])
    with pytest.raises(ConfigError, match=r"another test \(seed=0 episodes=4 \.\.\.; this"):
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


def test_every_row_is_written_in_todays_format(tmp_path):
    row = {"policy": "frontier", "algorithm": "frontier", "seed": "", "checkpoint": "",
           "map": "m", "eval_seed": 0, "protocol": "seed=0 episodes=1", "episodes": 1,
           "explore_rate_mean": 0.5}
    write_results(tmp_path, [row], [{**row, "episode": 0}])
    for name in ("evaluation.csv", "evaluation_episodes.csv"):
        with (tmp_path / name).open() as file:
            assert [r["format"] for r in csv.DictReader(file)] == [str(RESULT_ROW_FORMAT)]
    assert json.loads((tmp_path / "evaluation.json").read_text())[0]["format"] == \
        RESULT_ROW_FORMAT


def test_a_file_of_rows_of_two_formats_merges_each_by_its_own_test(tmp_path):
    ids = {"algorithm": "frontier", "seed": "", "checkpoint": "", "eval_seed": "0"}
    # Format 1 (no protocol, no format) beside format 2 (a protocol, no format column yet).
    first = {"policy": "frontier", **ids, "map": "a", "episodes": "4", "explore_rate_mean": "0.1"}
    second = {"policy": "frontier", **ids, "map": "b", "protocol": "seed=0 episodes=4 greedy=True",
              "episodes": "4", "explore_rate_mean": "0.2"}
    write_csv(tmp_path / "evaluation.csv", [first, second])
    write_csv(tmp_path / "evaluation_episodes.csv",
              [{**row, "episode": "0"} for row in (first, second)])
    keys = [("frontier", "", "a"), ("frontier", "", "b")]
    # The first row's test is all protocols that start with its seed and episodes; the
    # second's exactly its own.
    assert protocol_clash(tmp_path, keys, "seed=0 episodes=4 greedy=True") is None
    assert "frontier on b" in protocol_clash(tmp_path, keys, "seed=0 episodes=4 greedy=False")
    assert "frontier on a from another test (seed=0 episodes=4 ...;" in protocol_clash(
        tmp_path, keys[:1], "seed=1 episodes=4 greedy=True")

    new = {"policy": "frontier", **ids, "map": "a", "protocol": "seed=0 episodes=4 greedy=True",
           "episodes": 4, "explore_rate_mean": 0.3}
    write_results(tmp_path, [new], [{**new, "episode": 0}])
    for name in ("evaluation.csv", "evaluation_episodes.csv"):
        with (tmp_path / name).open() as file:
            rows = {row["map"]: row for row in csv.DictReader(file)}
        assert {row["format"] for row in rows.values()} == {str(RESULT_ROW_FORMAT)}, name
        assert (rows["a"]["explore_rate_mean"], rows["b"]["explore_rate_mean"]) == ("0.3", "0.2")
        assert rows["b"]["protocol"] == "seed=0 episodes=4 greedy=True"
    assert {row["map"]: row["format"] for row in json.loads(
        (tmp_path / "evaluation.json").read_text())} == {"a": 2, "b": 2}


def test_a_file_with_a_row_of_a_newer_format_is_refused_naming_it(tmp_path):
    write_csv(tmp_path / "evaluation.csv", [{"policy": "frontier", "checkpoint": "", "map": "a",
                                             "format": RESULT_ROW_FORMAT + 1}])
    row = {"policy": "random", "checkpoint": "", "map": "a", "protocol": "seed=0 episodes=1"}
    with pytest.raises(FormatError, match=f"^{re.escape(str(tmp_path / 'evaluation.csv'))}: "
                       "result row format "):
        write_results(tmp_path, [row], [])
    with pytest.raises(FormatError, match="newer than this ccrl reads"):
        protocol_clash(tmp_path, [("random", "", "a")], "seed=0 episodes=1")
