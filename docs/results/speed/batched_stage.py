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
every round's rollout times and the median stage / route ratio of each route (the
helpers are ``collect_routes.py``'s).
"""

import sys

from collect_routes import collector, paper_stage, print_ratios, time_rounds, workers_collector

from ccrl.env.builders import make_env
from ccrl.env.map_pool import MapPool


def pooled_collector(config, maps, stage, learner, policy, native_autoreset: bool):
    pool = MapPool([maps[level] for level in stage.levels], assignment="cyclic")
    env = make_env(pool, stage.copies * len(stage.levels), config.env.settings(), seed=0,
                   native_autoreset=native_autoreset)
    return collector(env, config, learner, policy)


def main(stage_number: int, rounds: int) -> None:
    config, maps, stage, learner, policy = paper_stage(stage_number)
    routes = {
        "stage": iter(workers_collector(config, maps, stage, learner, policy)),
        "pool": iter(pooled_collector(config, maps, stage, learner, policy, False)),
        "pool-native": iter(pooled_collector(config, maps, stage, learner, policy, True)),
    }
    for rollouts in routes.values():  # each route's first rollout starts its workers
        first = next(rollouts)
    print(f"stage {stage_number}: {stage.levels} x {stage.copies} copies, "
          f"{first.numel()} transitions per rollout")
    seconds = time_rounds(routes, rounds)
    for name in ("pool", "pool-native"):
        print_ratios(seconds, "stage", name)


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 6)
