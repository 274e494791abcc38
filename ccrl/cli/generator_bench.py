"""``ccrl-bench generator``: how many checked buildings a second the generator gives.

For each difficulty it times :func:`~ccrl.env.buildings.generate_buildings` (``--count``
buildings of all four features: drawing, the map checks and the frontier check), and then
the frontier check alone on those buildings two ways, in alternating rounds: as the
generator runs it (the planner on the bare simulator) and as a TorchRL rollout of
:class:`~ccrl.env.frontier.FrontierPolicy` on ``make_env`` (the route the check took
before; the same episodes, which ``check_speedup`` is measured against). The last line
printed is one JSON object.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from ccrl.env.builders import make_env
from ccrl.env.buildings import BuildingSpec, frontier_explore_rates, generate_buildings
from ccrl.env.frontier import FrontierPolicy


def add_generator_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Options of ``ccrl-bench generator``."""
    parser.add_argument("--difficulties", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    parser.add_argument("--count", type=int, default=20, help="buildings per difficulty")
    parser.add_argument("--rounds", type=int, default=3,
                        help="alternating rounds of the two check routes")
    parser.add_argument("--seed", type=int, default=0, help="generator seed")
    return parser


def rollout_check(building, spec: BuildingSpec, seed: int):
    """The frontier check's rates through a TorchRL rollout on ``make_env``."""
    env = make_env(building, spec.check_episodes, seed=seed, keep_raw=True,
                   max_steps=spec.max_steps, num_obstacles=spec.num_obstacles,
                   success_threshold=spec.min_explore_rate)
    with torch.no_grad():
        rollout = env.rollout(spec.max_steps, FrontierPolicy(), break_when_any_done=False,
                              break_when_all_done=True)
    return rollout["next", "explore_rate"][:, -1].reshape(-1).numpy()


def _seconds(check, buildings, spec) -> float:
    started = time.perf_counter()
    for seed, building in enumerate(buildings):
        check(building, spec, seed)
    return time.perf_counter() - started


def run_generator_bench(args) -> dict:
    generate_buildings(BuildingSpec(), 1, seed=args.seed + 1)  # compiles the kernels
    result = {}
    for difficulty in args.difficulties:
        spec = BuildingSpec(difficulty=difficulty)
        started = time.perf_counter()
        buildings = generate_buildings(spec, args.count, seed=args.seed)
        generated = time.perf_counter() - started
        bare, rollout = [], []
        for _ in range(args.rounds):
            bare.append(_seconds(frontier_explore_rates, buildings, spec))
            rollout.append(_seconds(rollout_check, buildings, spec))
        result[f"d={difficulty:g}"] = {
            "maps_per_s": round(args.count / generated, 2),
            "checks_per_s": round(args.count / statistics.median(bare), 2),
            "rollout_checks_per_s": round(args.count / statistics.median(rollout), 2),
            "check_speedup": round(statistics.median(r / b for r, b in zip(rollout, bare)), 2),
        }
    return result
