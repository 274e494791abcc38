"""Training collection on its two reset routes, alternating in one process.

    python docs/results/speed/collect_routes.py STAGE [ROUNDS] [--profile]

Builds the paper preset's CCPPO stage STAGE (1 to 5: that many levels, 4 copies each) twice,
through ``ccrl.training.stage_envs.make_collector``: once as ``ccrl-train`` does (TorchRL's
masked reset, ``make_parallel_env(native_autoreset=False)``) and once on the native
auto-reset route. Checks that the first rollout of each is the same, then times ROUNDS
rollouts of each in turn and prints every round's times and masked / native ratio. With
``--profile``, then cProfile of one more masked rollout (the 25 largest cumulative times).
"""

import cProfile
import functools
import pstats
import statistics
import sys
import time

import torch

from ccrl.training import stage_envs
from ccrl.training.config import load_config
from ccrl.training.levels import load_levels
from ccrl.training.loop import make_curriculum, make_learner_for


def main(stage_number: int, rounds: int, profile: bool) -> None:
    torch.set_num_threads(1)
    config = load_config(["preset=paper", "algorithm=ccppo"])
    maps = load_levels(config.maps.train, num_obstacles=config.env.num_obstacles,
                       max_steps=config.env.max_episode_steps,
                       pool_size=config.maps.pool_size, generator_seed=config.maps.generator_seed)
    learner = make_learner_for(config, maps[0])
    policy = learner.acting_policy(learner.agent)
    stage = make_curriculum(config, len(maps)).stages[stage_number - 1]
    masked = stage_envs.make_collector(config, maps, stage, learner, policy, 0)
    real = stage_envs.make_parallel_env
    stage_envs.make_parallel_env = functools.partial(real, native_autoreset=True)
    try:
        native = stage_envs.make_collector(config, maps, stage, learner, policy, 0)
    finally:
        stage_envs.make_parallel_env = real
    routes = {"masked": iter(masked), "native": iter(native)}
    firsts = {}
    for name, rollouts in routes.items():
        torch.manual_seed(0)  # the policy samples from torch's global generator
        firsts[name] = next(rollouts).exclude(("collector", "traj_ids"))
    same = (firsts["masked"] == firsts["native"]).all()
    print(f"stage {stage_number}: {stage.levels} x {stage.copies} copies; first rollouts "
          f"equal: {bool(same)}")
    seconds = {name: [] for name in routes}
    for _ in range(rounds):
        for name, rollouts in routes.items():
            start = time.perf_counter()
            next(rollouts)
            seconds[name].append(time.perf_counter() - start)
    for name, times in seconds.items():
        print(name, [round(t, 3) for t in times])
    ratios = [m / n for m, n in zip(seconds["masked"], seconds["native"])]
    print("masked / native per round", [round(r, 3) for r in ratios],
          "median", round(statistics.median(ratios), 3))
    if profile:
        profiler = cProfile.Profile()
        profiler.runcall(next, routes["masked"])
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    numbers = [arg for arg in sys.argv[1:] if arg != "--profile"]
    main(int(numbers[0]), int(numbers[1]) if len(numbers) > 1 else 6, "--profile" in sys.argv)
