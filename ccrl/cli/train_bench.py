"""``ccrl-bench train``: end-to-end ``ccrl-train`` throughput under each thread setting.

Each round runs the same short training (``--max-steps`` vectorised steps of CCPPO's first
stage by default, plus any ``--override``) once per thread setting, in fresh processes and
alternating, so that a drifting machine load hits every setting alike. ``--load N`` starts
N busy-loop processes for the whole measurement: the "busy machine" condition. Reported per
setting: the median over rounds of the run's own ``transitions_per_s`` (``summary.json``:
transitions over the time spent collecting, learning, evaluating and switching, the first
update's compile included) and of the steady rate without the first update, and their ratios
to the default setting's.

Settings: ``default`` (``train.num_threads=0``, :meth:`ccrl.threads.ThreadPlan.automatic`),
``one-thread`` (``train.num_threads=1``), ``all-threads`` (every core throughout, OpenMP
threads sleeping when idle) and ``all-threads-spinning`` (the same with OpenMP's spinning
wait: torch's own default, which ccrl-train used before) and ``free-cores``
(``train.free_cores=true``: the update on the cores the rest of the machine leaves idle).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from ccrl.training.outputs import read_summary

SETTINGS: dict[str, tuple[list[str], dict[str, str]]] = {
    "default": ([], {}),
    "one-thread": (["train.num_threads=1"], {}),
    "all-threads": ([f"train.num_threads={os.cpu_count()}"], {}),
    "all-threads-spinning": ([f"train.num_threads={os.cpu_count()}"],
                             {"OMP_WAIT_POLICY": "ACTIVE"}),
    "free-cores": (["train.free_cores=true"], {}),
}


def add_train_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--max-steps", type=int, default=2048,
                        help="vectorised steps per run (train.max_steps)")
    parser.add_argument("--rounds", type=int, default=2, help="runs per setting")
    parser.add_argument("--load", type=int, default=0,
                        help="busy-loop processes competing for the cores meanwhile")
    parser.add_argument("--override", action="append", default=[],
                        help="extra ccrl-train override (repeatable), e.g. preset=paper")
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    return parser


def _run_once(overrides: list[str], env: dict[str, str]) -> dict:
    with tempfile.TemporaryDirectory() as run_dir:
        command = [sys.executable, "-m", "ccrl.cli.train", "progress=false", "logger=none",
                   f"hydra.run.dir={run_dir}", *overrides]
        clean = {key: value for key, value in os.environ.items() if key != "OMP_WAIT_POLICY"}
        subprocess.run(command, env={**clean, **env}, check=True, capture_output=True)
        summary = read_summary(Path(run_dir) / "summary.json")
    seconds = summary["seconds"]
    busy = sum(value for key, value in seconds.items() if key != "first_update")
    return {"transitions_per_s": summary["transitions_per_s"],
            "steady_transitions_per_s": summary["transitions"] / (busy - seconds["first_update"]),
            "seconds": seconds}


def run_train_bench(args: argparse.Namespace) -> dict:
    base = [f"train.max_steps={args.max_steps}", *args.override]
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.load)]
    runs: dict[str, list[dict]] = {name: [] for name in args.settings}
    try:
        for _ in range(args.rounds):
            for name in args.settings:
                overrides, env = SETTINGS[name]
                runs[name].append(_run_once([*base, *overrides], env))
    finally:
        for process in load:
            process.kill()
    result = {"max_steps": args.max_steps, "overrides": args.override, "load": args.load,
              "rounds": args.rounds, "cpus": os.cpu_count(), "settings": {}}
    for name, measured in runs.items():
        result["settings"][name] = {
            key: round(statistics.median(run[key] for run in measured), 1)
            for key in ("transitions_per_s", "steady_transitions_per_s")
        }
        result["settings"][name]["runs"] = measured
    reference = result["settings"].get("default")
    if reference:
        for name, figures in result["settings"].items():
            for key in ("transitions_per_s", "steady_transitions_per_s"):
                figures[f"{key}_vs_default"] = round(figures[key] / reference[key], 3)
    return result
