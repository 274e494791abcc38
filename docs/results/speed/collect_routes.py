"""Training collection on its two reset routes, alternating in one process.

    python docs/results/speed/collect_routes.py STAGE [ROUNDS] [--profile]

Builds the paper preset's CCPPO stage STAGE (1 to 5: that many levels, 4 copies each)
twice, each a TorchRL ``Collector`` on one in-process worker per level
(``make_parallel_env``, as ``ccrl-train``'s stage envs of several levels): once on TorchRL's
masked reset (``native_autoreset=False``, as ``ccrl-train``) and once on the native
auto-reset route. Checks that the first rollout of each is the same, then times ROUNDS
rollouts of each in turn and prints every round's times and masked / native ratio. With
``--profile``, then cProfile of one more masked rollout (the 25 largest cumulative times).
"""

import cProfile
import pstats
import statistics
import sys
import time

import torch
from torchrl.collectors import Collector

from ccrl.agent.learner import with_transforms
from ccrl.env.builders import make_parallel_env
from ccrl.training.config import load_config
from ccrl.training.levels import load_levels
from ccrl.training.loop import make_curriculum, make_learner_for


def paper_stage(stage_number: int):
    """(config, maps, stage, learner, policy) of the paper preset's CCPPO stage, on one
    torch thread."""
    torch.set_num_threads(1)
    config = load_config(["preset=paper", "algorithm=ccppo"])
    maps = load_levels(config.maps.train, num_obstacles=config.env.num_obstacles,
                       max_steps=config.env.max_episode_steps,
                       pool_size=config.maps.pool_size, generator_seed=config.maps.generator_seed)
    learner = make_learner_for(config, maps[0])
    policy = learner.acting_policy(learner.agent)
    stage = make_curriculum(config, len(maps)).stages[stage_number - 1]
    return config, maps, stage, learner, policy


def collector(env, config, learner, policy) -> Collector:
    """A rollout of ``train.rollout_steps`` vectorised steps of ``env``, as training's."""
    env = with_transforms(env, learner.env_transforms(learner.agent))
    return Collector(env, policy,
                     frames_per_batch=config.train.rollout_steps * env.batch_size.numel(),
                     total_frames=-1, auto_register_policy_transforms=False)


def workers_collector(config, maps, stage, learner, policy, native_autoreset: bool = False):
    """The stage's collector on one in-process worker per level, on either reset route."""
    env = make_parallel_env([maps[level] for level in stage.levels], stage.copies,
                            config.env.settings(), num_workers=0, seed=0,
                            native_autoreset=native_autoreset)
    return collector(env, config, learner, policy)


def time_rounds(routes: dict, rounds: int) -> dict[str, list[float]]:
    """Seconds of each route's next rollout, ``rounds`` times in turn; printed per route."""
    seconds = {name: [] for name in routes}
    for _ in range(rounds):
        for name, rollouts in routes.items():
            start = time.perf_counter()
            next(rollouts)
            seconds[name].append(time.perf_counter() - start)
    for name, times in seconds.items():
        print(name, [round(t, 3) for t in times])
    return seconds


def print_ratios(seconds: dict[str, list[float]], over: str, under: str) -> None:
    ratios = [a / b for a, b in zip(seconds[over], seconds[under])]
    print(f"{over} / {under} per round", [round(r, 3) for r in ratios],
          "median", round(statistics.median(ratios), 3))


def main(stage_number: int, rounds: int, profile: bool) -> None:
    config, maps, stage, learner, policy = paper_stage(stage_number)
    routes = {name: iter(workers_collector(config, maps, stage, learner, policy, native))
              for name, native in (("masked", False), ("native", True))}
    firsts = {}
    for name, rollouts in routes.items():
        torch.manual_seed(0)  # the policy samples from torch's global generator
        firsts[name] = next(rollouts).exclude(("collector", "traj_ids"))
    same = (firsts["masked"] == firsts["native"]).all()
    print(f"stage {stage_number}: {stage.levels} x {stage.copies} copies; first rollouts "
          f"equal: {bool(same)}")
    print_ratios(time_rounds(routes, rounds), "masked", "native")
    if profile:
        profiler = cProfile.Profile()
        profiler.runcall(next, routes["masked"])
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    numbers = [arg for arg in sys.argv[1:] if arg != "--profile"]
    main(int(numbers[0]), int(numbers[1]) if len(numbers) > 1 else 6, "--profile" in sys.argv)
