"""The table of a RUNLOG entry: where each run of a study stands, from its metrics.csv.

    python docs/results/tools/runlog_table.py STUDY_DIR

One Markdown row per ``*_seed*`` run: its last evaluation's vectorised step, transitions,
stage, and the exploration rate of each level evaluated there.
"""

import csv
import sys
from pathlib import Path


def row(run: Path) -> str:
    with open(run / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    if not rows:
        return f"| {run.name} | 0 | 0 | 1 | - |"
    last = [r for r in rows if r["vector_step"] == rows[-1]["vector_step"]]
    rates = ", ".join(f"L{r['level']} {float(r['explore_rate']):.2f}" for r in last)
    return (f"| {run.name} | {last[-1]['vector_step']} | {last[-1]['transitions']} | "
            f"{last[-1]['stage']} | {rates} |")


if __name__ == "__main__":
    print("| run | vectorised steps | transitions | stage | latest evaluation rate per level |")
    print("|---|---|---|---|---|")
    for run in sorted(Path(sys.argv[1]).glob("*_seed*")):
        if (run / "metrics.csv").is_file():
            print(row(run))
