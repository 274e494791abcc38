"""Each training job's sampling rate over a window, from the rows its run appends.

    python docs/results/tools/job_rates.py SECONDS RUN_DIR [RUN_DIR ...]

Polls each run's metrics.csv every second for SECONDS and prints, per run, the transitions
per second between the first and the last evaluation row that appeared in the window, and
their sum for the jobs. Rows come only at evaluations, so a run needs two new rows in the
window to have a rate; timing between rows leaves out the part-interval at either end.
"""

import sys
import time
from pathlib import Path


def last_transitions(run: Path) -> int:
    with open(run / "metrics.csv") as file:
        return int(file.readlines()[-1].split(",")[1])


def main(seconds: float, runs: list[Path]) -> None:
    previous = {run: last_transitions(run) for run in runs}
    rows: dict[Path, list[tuple[float, int]]] = {run: [] for run in runs}
    end = time.time() + seconds
    while time.time() < end:
        for run in runs:
            transitions = last_transitions(run)
            if transitions != previous[run]:
                rows[run].append((time.time(), transitions))
                previous[run] = transitions
        time.sleep(1)
    total = 0.0
    for run in runs:
        if len(rows[run]) < 2:
            print(f"{run.name}: fewer than two new rows")
            continue
        (start, first), (stop, last) = rows[run][0], rows[run][-1]
        rate = (last - first) / (stop - start)
        total += rate
        print(f"{run.name}: {rate:.0f} transitions/s over {len(rows[run]) - 1} evaluation intervals")
    print(f"sum: {total:.0f} transitions/s")


if __name__ == "__main__":
    main(float(sys.argv[1]), [Path(arg) for arg in sys.argv[2:]])
