"""``ccrl-bench train``: end-to-end ``ccrl-train`` throughput under each thread setting.

Each round runs the same short training (``--max-steps`` vectorised steps of CCPPO's first
stage by default, plus any ``--override``) once per thread setting, in fresh processes and
alternating, so that a drifting machine load hits every setting alike. ``--load N`` starts
N busy-loop processes for the whole measurement: the "busy machine" condition. Reported per
setting: the median over rounds of the run's own ``transitions_per_s`` (``summary.json``:
transitions over the time spent collecting, learning, evaluating and switching, the first
update's compile included) and of the steady rate without the first update, and their ratios
to the default setting's; ``speedup_vs_default``, the median of the per-round ratios of the
default's wall clock to the setting's (what a setting that works outside the phases, such
as ``concurrent-eval``'s evaluation thread, is judged by).

Settings: ``default`` (``train.num_threads=0``, :meth:`ccrl.threads.ThreadPlan.automatic`),
``one-thread`` (``train.num_threads=1``), ``all-threads`` (every core throughout, OpenMP
threads sleeping when idle) and ``all-threads-spinning`` (the same with OpenMP's spinning
wait: torch's own default, which ccrl-train used before), ``free-cores``
(``train.free_cores=true``: the update on the cores the rest of the machine leaves idle)
``concurrent-eval`` (the default with ``eval.concurrent=true``: each evaluation in a
thread beside the next rollout and update) and ``one-batch`` (the default with
``env.one_batch=true``: a stage's copies of every level in one batched simulator).

Against the authors' training loop (``--authors-code DIR``, a checkout of
BeamanLi/CCRL_Exploration, run by ``--authors-python``, an interpreter with its
requirements): each round also runs its ``train/CCPPO_main.py`` for the same vectorised
steps on the CPU (``--device cpu --save_model false``, its defaults otherwise: CCPPO from
level 1, 4 envs per map, 3 evaluation episodes every 1,000 steps), in a fresh scratch
directory. Both loops are then timed the same way, by the wall clock of the whole process
(start-up and the first update included): ``wall_s`` per setting and for ``authors``, and
``vs_authors``, the median of the per-round ratios of the authors' time to the setting's.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ccrl.training.outputs import read_summary

SETTINGS: dict[str, tuple[list[str], dict[str, str]]] = {
    "default": ([], {}),
    "one-thread": (["train.num_threads=1"], {}),
    "all-threads": ([f"train.num_threads={os.cpu_count()}"], {}),
    "all-threads-spinning": ([f"train.num_threads={os.cpu_count()}"],
                             {"OMP_WAIT_POLICY": "ACTIVE"}),
    "free-cores": (["train.free_cores=true"], {}),
    "concurrent-eval": (["eval.concurrent=true"], {}),
    "one-batch": (["env.one_batch=true"], {}),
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
    parser.add_argument("--authors-code", type=Path, default=None,
                        help="a checkout of the authors' code (BeamanLi/CCRL_Exploration): "
                             "also time its train/CCPPO_main.py each round")
    parser.add_argument("--authors-python", default=sys.executable,
                        help="the interpreter that runs the authors' code (with gym 0.26, "
                             "opencv, seaborn, tensorboard and numpy < 2)")
    return parser


def _authors_script(code: Path) -> Path:
    script = code / "train" / "CCPPO_main.py"
    if not script.is_file():
        raise SystemExit(f"--authors-code {code}: no train/CCPPO_main.py there (a checkout "
                         "of BeamanLi/CCRL_Exploration is expected)")
    return script


def _timed(command: list[str], **kwargs) -> tuple[subprocess.CompletedProcess, float]:
    """``subprocess.run(command, **kwargs)`` and the wall clock it took, in seconds."""
    start = time.perf_counter()
    done = subprocess.run(command, **kwargs)
    return done, time.perf_counter() - start


def _run_authors(script: Path, python: str, max_steps: int, env: dict[str, str]) -> dict:
    """One run of the authors' loop in a scratch directory (it writes ./tensorboard,
    ./data_train and ./model there); its wall clock."""
    with tempfile.TemporaryDirectory() as scratch:
        for folder in ("data_train", "model"):
            Path(scratch, folder).mkdir()
        command = [python, str(script), "--device", "cpu", "--save_model", "false",
                   "--max_train_steps", str(max_steps)]
        done, wall = _timed(command, cwd=scratch, env=env, capture_output=True, text=True)
    if done.returncode:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SystemExit(f"the authors' loop failed ({' '.join(command)}): {last}")
    return {"wall_s": round(wall, 2)}


def _run_once(overrides: list[str], env: dict[str, str]) -> dict:
    with tempfile.TemporaryDirectory() as run_dir:
        command = [sys.executable, "-m", "ccrl.cli.train", "progress=false", "logger=none",
                   f"hydra.run.dir={run_dir}", *overrides]
        clean = {key: value for key, value in os.environ.items() if key != "OMP_WAIT_POLICY"}
        _, wall = _timed(command, env={**clean, **env}, check=True, capture_output=True)
        summary = read_summary(Path(run_dir) / "summary.json")
    seconds = summary["seconds"]
    busy = sum(value for key, value in seconds.items() if key != "first_update")
    return {"transitions_per_s": summary["transitions_per_s"],
            "steady_transitions_per_s": summary["transitions"] / (busy - seconds["first_update"]),
            "wall_s": round(wall, 2), "seconds": seconds}


def run_train_bench(args: argparse.Namespace) -> dict:
    base = [f"train.max_steps={args.max_steps}", *args.override]
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.load)]
    script = None if args.authors_code is None else _authors_script(args.authors_code)
    runs: dict[str, list[dict]] = {name: [] for name in args.settings}
    authors: list[dict] = []
    try:
        for _ in range(args.rounds):
            for name in args.settings:
                overrides, env = SETTINGS[name]
                runs[name].append(_run_once([*base, *overrides], env))
            if script is not None:
                authors.append(_run_authors(script, args.authors_python, args.max_steps,
                                            dict(os.environ)))
    finally:
        for process in load:
            process.kill()
    result = {"max_steps": args.max_steps, "overrides": args.override, "load": args.load,
              "rounds": args.rounds, "cpus": os.cpu_count(), "settings": {}}
    for name, measured in runs.items():
        result["settings"][name] = {
            key: round(statistics.median(run[key] for run in measured), 1)
            for key in ("transitions_per_s", "steady_transitions_per_s", "wall_s")
        }
        if authors:
            # Per round: the two loops of a round share the machine's state.
            result["settings"][name]["vs_authors"] = round(statistics.median(
                theirs["wall_s"] / ours["wall_s"] for ours, theirs in zip(measured, authors)), 3)
        result["settings"][name]["runs"] = measured
    if authors:
        result["authors"] = {"wall_s": round(statistics.median(r["wall_s"] for r in authors), 1),
                             "runs": authors}
    reference = result["settings"].get("default")
    if reference:
        for name, figures in result["settings"].items():
            for key in ("transitions_per_s", "steady_transitions_per_s"):
                figures[f"{key}_vs_default"] = round(figures[key] / reference[key], 3)
            # Per round, as vs_authors: the default's wall clock over this setting's.
            figures["speedup_vs_default"] = round(statistics.median(
                ours["wall_s"] / theirs["wall_s"]
                for ours, theirs in zip(runs["default"], runs[name])), 3)
    return result
