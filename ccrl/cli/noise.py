"""``ccrl-noise CHECKPOINT ...`` (or ``python -m ccrl.cli.noise``): the noise study of :mod:`ccrl.experiments.noise`.

    ccrl-noise docs/results/paper_setting/ccppo_seed1 --frontier \\
        --maps paper/t1 paper/t2 paper/t3 paper/t4 paper/t5 --out docs/results/noise

Writes ``noise.csv``, ``noise.png`` and ``command.txt`` (this command line) into ``--out``
and prints the mean exploration rate over the maps per policy and setting.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from ccrl.env.maps import MapError, load_maps
from ccrl.experiments.evaluation_config import EpisodesConfig, PolicyKind
from ccrl.experiments.noise import (
    DROPOUTS,
    RANGE_NOISES,
    SLIPS,
    noise_study,
    one_at_a_time,
    write_study,
)
from ccrl.experiments.subjects import baseline, checkpoint_subjects
from ccrl.training.checkpoint import CheckpointError
from ccrl.training.config import TEST_MAPS, check_bounds


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ccrl-noise",
        description="Exploration rate of trained policies as lidar range noise, dropout "
                    "and odometry slip grow.")
    parser.add_argument("checkpoints", nargs="*", help="checkpoint files, run or sweep "
                        "directories (as ccrl-evaluate's checkpoint=)")
    parser.add_argument("--frontier", action="store_true", help="add the nearest-frontier "
                        "explorer, sensing with the first checkpoint's lidar (a control for "
                        "the lidar noise: it reads the map, which that leaves alone)")
    parser.add_argument("--maps", nargs="+", default=list(TEST_MAPS), metavar="MAP",
                        help="maps (default: the bundled test maps)")
    parser.add_argument("--range-noise", nargs="+", type=float, default=list(RANGE_NOISES),
                        metavar="STD", help="range noise levels, std as a fraction of max "
                        f"range (default {' '.join(map(str, RANGE_NOISES))})")
    parser.add_argument("--dropout", nargs="+", type=float, default=list(DROPOUTS),
                        metavar="P", help="dropout probabilities (default "
                        f"{' '.join(map(str, DROPOUTS))})")
    parser.add_argument("--slip", nargs="+", type=float, default=list(SLIPS), metavar="P",
                        help="odometry slip probabilities per forward move (default "
                        f"{' '.join(map(str, SLIPS))})")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per map and "
                        "setting (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument("--greedy", action="store_true", help="most likely actions")
    parser.add_argument("--out", type=Path, default=Path("noise_study"),
                        help="output directory (default ./noise_study)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1, "
                        "as ccrl-evaluate; 0: torch's default)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not args.checkpoints and not args.frontier:
        print("ccrl noise: error: give a checkpoint, --frontier or both", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        settings = one_at_a_time(args.range_noise, args.dropout, args.slip)
        load_maps(args.maps)  # a bad map fails before the first episode
        subjects = checkpoint_subjects(args.checkpoints, "cpu") if args.checkpoints else []
        if args.frontier:
            frontier = baseline(PolicyKind.frontier)
            sensing = subjects[0].sensing if subjects else frontier.sensing
            subjects.append(dataclasses.replace(frontier, sensing=sensing))
        episodes = EpisodesConfig(episodes=args.episodes, greedy=args.greedy)
        check_bounds(episodes)
    except (ValueError, CheckpointError, MapError) as error:  # ConfigError is a ValueError
        print(f"ccrl noise: error: {error}", file=sys.stderr)
        return 2
    rows = noise_study(subjects, args.maps, settings, episodes, args.seed, progress=_print)
    written = write_study(rows, args.out)
    command = shlex.join(["python", "-m", "ccrl.cli.noise", *(argv or sys.argv[1:])])
    (args.out / "command.txt").write_text(command + "\n")
    for path in (*written, args.out / "command.txt"):
        print(f"wrote {path}")
    return 0


def _print(row: dict) -> None:
    print(f"{row['policy']:<16} {row['map']:<12} range_noise={row['range_noise']:<5} "
          f"dropout={row['dropout']:<4} slip={row['odometry_slip']:<4} rate {row['explore_rate_mean']:.3f} +- "
          f"{row['explore_rate_std']:.3f}  collisions {row['collision_rate']:.2f}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
