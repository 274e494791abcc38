"""A stage's training collection on one worker per level, against one batched simulator
of the whole stage, alternating in one process.

    python docs/results/speed/batched_stage.py STAGE [ROUNDS]

Builds the paper preset's CCPPO stage STAGE (1 to 5: that many levels, 4 copies each)
three ways, each a TorchRL ``Collector`` of the same rollout length and policy:

- ``stage``: one ``SerialEnv`` worker per level, each simulating its 4 copies, TorchRL's
  masked reset (``ccrl-train``'s stage envs of several levels without ``env.one_batch``);
- ``pool``: one ``ExplorationEnv`` of all the stage's copies on a cyclic ``MapPool`` of its
  levels (copy ``i`` always plays level ``i % levels``: 4 copies of each, as the stage has),
  TorchRL's masked reset;
- ``pool-native``: the same on the native auto-reset route.

The pooled envs draw every copy's episodes from one stream, so their rollouts are not the
stage's (the same curriculum, other random numbers); this measures the time only. Prints
every round's rollout times and the median stage / route ratio of each route.
"""

import statistics
import sys
import time

import torch
from torchrl.collectors import Collector

from ccrl.agent.learner import with_transforms
from ccrl.env.builders import make_env, make_parallel_env
from ccrl.env.map_pool import MapPool
from ccrl.training.config import load_config
from ccrl.training.levels import load_levels
from ccrl.training.loop import make_curriculum, make_learner_for


def workers_collector(config, maps, stage, learner, policy):
    env = make_parallel_env([maps[level] for level in stage.levels], stage.copies,
                            config.env.settings(), num_workers=0, seed=0)
    return collector(env, config, learner, policy)


def pooled_collector(config, maps, stage, learner, policy, native_autoreset: bool):
    pool = MapPool([maps[level] for level in stage.levels], assignment="cyclic")
    env = make_env(pool, stage.copies * len(stage.levels), config.env.settings(), seed=0,
                   native_autoreset=native_autoreset)
    return collector(env, config, learner, policy)


def collector(env, config, learner, policy):
    env = with_transforms(env, learner.env_transforms(learner.agent))
    return Collector(env, policy,
                     frames_per_batch=config.train.rollout_steps * env.batch_size.numel(),
                     total_frames=-1, auto_register_policy_transforms=False)


def main(stage_number: int, rounds: int) -> None:
    torch.set_num_threads(1)
    config = load_config(["preset=paper", "algorithm=ccppo"])
    maps = load_levels(config.maps.train, num_obstacles=config.env.num_obstacles,
                       max_steps=config.env.max_episode_steps,
                       pool_size=config.maps.pool_size, generator_seed=config.maps.generator_seed)
    learner = make_learner_for(config, maps[0])
    policy = learner.acting_policy(learner.agent)
    stage = make_curriculum(config, len(maps)).stages[stage_number - 1]
    routes = {
        "stage": iter(workers_collector(config, maps, stage, learner, policy)),
        "pool": iter(pooled_collector(config, maps, stage, learner, policy, False)),
        "pool-native": iter(pooled_collector(config, maps, stage, learner, policy, True)),
    }
    for rollouts in routes.values():  # each route's first rollout starts its workers
        first = next(rollouts)
    print(f"stage {stage_number}: {stage.levels} x {stage.copies} copies, "
          f"{first.numel()} transitions per rollout")
    seconds = {name: [] for name in routes}
    for _ in range(rounds):
        for name, rollouts in routes.items():
            start = time.perf_counter()
            next(rollouts)
            seconds[name].append(time.perf_counter() - start)
    for name, times in seconds.items():
        print(name, [round(t, 3) for t in times])
    for name in ("pool", "pool-native"):
        ratios = [s / p for s, p in zip(seconds["stage"], seconds[name])]
        print(f"stage / {name} per round", [round(r, 3) for r in ratios],
              "median", round(statistics.median(ratios), 3))


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 6)
