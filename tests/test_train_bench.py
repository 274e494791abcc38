"""ccrl-bench train's run of the authors' loop: what it runs, where, and its errors (a
stand-in script takes the authors' place); its ratios between settings."""

import argparse
import json
import sys

import pytest

from ccrl.cli import train_bench
from ccrl.cli.train_bench import _authors_script, _run_authors

RECORDER = """
import json, os, sys
json.dump({"argv": sys.argv[1:], "cwd": os.getcwd(),
           "folders": sorted(os.listdir("."))}, open(os.environ["RECORD"], "w"))
"""


def _checkout(tmp_path, body: str):
    script = tmp_path / "code" / "train" / "CCPPO_main.py"
    script.parent.mkdir(parents=True)
    script.write_text(body)
    return tmp_path / "code"


def test_the_authors_loop_runs_on_the_cpu_for_the_same_steps_in_a_scratch_directory(tmp_path):
    record = tmp_path / "record.json"
    script = _authors_script(_checkout(tmp_path, RECORDER))
    result = _run_authors(script, sys.executable, 4000, {"RECORD": str(record)})
    seen = json.loads(record.read_text())
    assert seen["argv"] == ["--device", "cpu", "--save_model", "false",
                            "--max_train_steps", "4000"]
    # Its outputs go to the folders it expects, in a scratch directory of its own.
    assert seen["folders"] == ["data_train", "model"]
    assert str(tmp_path) not in seen["cwd"]
    assert result["wall_s"] >= 0


def test_a_checkout_without_the_script_is_a_one_line_error_naming_it(tmp_path):
    with pytest.raises(SystemExit, match=r"^--authors-code .*: no train/CCPPO_main\.py there"):
        _authors_script(tmp_path)


def test_a_failing_authors_loop_is_a_one_line_error_with_its_last_words(tmp_path):
    script = _authors_script(_checkout(
        tmp_path, "import sys\nprint('Traceback ...', file=sys.stderr)\n"
                  "print(\"ModuleNotFoundError: No module named 'gym'\", file=sys.stderr)\n"
                  "sys.exit(1)\n"))
    with pytest.raises(SystemExit, match=r"the authors' loop failed .*No module named 'gym'$"):
        _run_authors(script, sys.executable, 10, {})


def test_a_settings_speedup_is_the_median_of_its_per_round_ratios(monkeypatch):
    # Round by round the default took 10, 20, 30 s and the other setting 5, 40, 30 s:
    # per-round ratios 2, 0.5 and 1 (median 1), where the medians' ratio would be 2/3.
    walls = {"default": iter([10.0, 20.0, 30.0]), "concurrent-eval": iter([5.0, 40.0, 30.0])}

    def run_once(overrides, env):
        name = "concurrent-eval" if "eval.concurrent=true" in overrides else "default"
        return {"transitions_per_s": 100.0, "steady_transitions_per_s": 120.0,
                "wall_s": next(walls[name]), "seconds": {}}

    monkeypatch.setattr(train_bench, "_run_once", run_once)
    args = train_bench.add_train_args(argparse.ArgumentParser()).parse_args(
        ["--rounds", "3", "--settings", "default", "concurrent-eval"])
    result = train_bench.run_train_bench(args)["settings"]
    assert result["concurrent-eval"]["speedup_vs_default"] == 1.0
    assert result["default"]["speedup_vs_default"] == 1.0
    assert result["concurrent-eval"]["wall_s"] == 30.0
