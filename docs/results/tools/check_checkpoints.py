"""Whether each run's last checkpoint stands where its metrics.csv ends, for the RUNLOGs.

    python docs/results/tools/check_checkpoints.py STUDY_DIR...

For every ``*_seed*`` run directory under each STUDY_DIR: the checkpoint's vectorised step
and its count of metrics rows against the last row and the row count of ``metrics.csv``.
A run that stopped right after an evaluation matches (its resume repeats an uninterrupted
run exactly); one that saved updates after its last evaluation does not. Prints one line
per run and, last, how many did not match; exits 1 if any did not.
"""

import csv
import sys
from pathlib import Path

import torch


def check(run: Path) -> bool | None:
    checkpoint = run / "checkpoints" / "last.pt"
    if not checkpoint.is_file():
        print(f"{run.name}: no checkpoint")
        return None
    state = torch.load(checkpoint, weights_only=False, map_location="cpu")
    with open(run / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    step = state["counters"]["vector_step"]
    last = int(rows[-1]["vector_step"]) if rows else 0
    matches = step == last and len(state["metrics"]) == len(rows)
    print(f"{run.name}: checkpoint at {step} with {len(state['metrics'])} rows, metrics.csv "
          f"at {last} with {len(rows)}: {'matches' if matches else 'DOES NOT MATCH'}")
    return matches


if __name__ == "__main__":
    results = [check(run) for study in sys.argv[1:]
               for run in sorted(Path(study).glob("*_seed*")) if run.is_dir()]
    mismatched = sum(result is False for result in results)
    print(f"{mismatched} of {len(results)} runs do not match")
    sys.exit(1 if mismatched else 0)
