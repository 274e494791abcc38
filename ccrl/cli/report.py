"""``ccrl-report DIR``: Table I and Figs. 4-6 of the paper from a sweep's directory."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from ccrl.env.maps import MapError
from ccrl.experiments.metrics import EMA_TAU, SAMPLE_EFFICIENCY_THRESHOLD
from ccrl.experiments.report import ReportError, report
from ccrl.training.checkpoint import CheckpointError
from ccrl.training.formats import FormatError


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ccrl-report", description="Table I and Figs. 4-6 of the paper from training runs.")
    parser.add_argument("dir", type=Path, help="a sweep (or run) directory of ccrl-train")
    parser.add_argument("--out", type=Path, help="output directory (default: DIR/report)")
    parser.add_argument("--tau", type=float, default=EMA_TAU,
                        help="EMA factor, in [0, 1) (default 0.9)")
    parser.add_argument("--threshold", type=float, default=SAMPLE_EFFICIENCY_THRESHOLD,
                        help="Table I's exploration rate, in [0, 1] (default 0.95)")
    parser.add_argument("--curve-seed", type=int, help="seed of Fig. 4(a) (default: the "
                        "smallest seed every algorithm has)")
    parser.add_argument("--test-maps", nargs="+", metavar="MAP",
                        help="maps of Fig. 5 and the generalisation table (default: those "
                        "of DIR's own evaluation file when it has one, else every map found)")
    mapping = parser.add_argument_group("mapping pictures (Fig. 6)")
    chooser = mapping.add_mutually_exclusive_group()
    chooser.add_argument("--mapping-checkpoint", help="checkpoint or run directory (default: "
                         "the first CCPPO run's, else the first run's)")
    chooser.add_argument("--mapping-policy", choices=["frontier", "random"],
                         help="draw a baseline's episode instead")
    chooser.add_argument("--no-mapping", action="store_true", help="skip the mapping pictures")
    mapping.add_argument("--mapping-robots", type=int, default=1, metavar="R",
                         help="robots of --mapping-policy's team (default 1)")
    mapping.add_argument("--maps", nargs="+", metavar="MAP",
                         help="maps to draw (default: the drawn policy's training maps, from "
                         "its checkpoint's config, and the maps of the evaluation results "
                         "found, or the test maps an older config names)")
    mapping.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    mapping.add_argument("--max-steps", type=int, default=300, help="step limit (default 300)")
    mapping.add_argument("--greedy", action="store_true", help="most likely actions")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the mapping "
                        "episodes (default 1, as ccrl-evaluate; 0: torch's default)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(format="ccrl-report: warning: %(message)s", level=logging.WARNING)
    args = _parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        written = report(args)
    except (ReportError, CheckpointError, MapError, FormatError) as error:
        print(f"ccrl-report: error: {error}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
