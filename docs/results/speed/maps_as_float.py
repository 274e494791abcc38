"""The update with the uint8 maps turned to float once per rollout, against ccrl's update,
which turns each minibatch's maps to float inside the encoder; alternating in one process.

    python docs/results/speed/maps_as_float.py COPIES ROUNDS

Two learners from the default config (eager loss, so that neither waits for a compile),
built from one seed, each given the same rollout of COPIES copies of ``train/l1_loop``
(256 steps, the initial policy): one as collected (``map_obs`` uint8), one with
``map_obs`` and ``("next", "map_obs")`` already divided by 255 in float32, as the encoder
would. Prints whether their weights are still identical after every round, each round's
update times and the per-round ratios (uint8 / float: above 1 means converting once is
faster). Round 0 warms up, untimed.
"""

import statistics
import sys
import time

import torch

from ccrl.env.builders import make_env
from ccrl.training.config import load_config
from ccrl.training.loop import make_learner_for


def maps_as_float(rollout):
    rollout = rollout.clone()
    for key in ("map_obs", ("next", "map_obs")):
        rollout.set(key, rollout.get(key).float().mul_(1 / 255))
    return rollout


def main(copies: int, rounds: int) -> None:
    torch.set_num_threads(1)
    config = load_config(["algorithm.learner.compile=false"])
    learners = {}
    for name in ("uint8", "float"):
        torch.manual_seed(0)
        learners[name] = make_learner_for(config)
    env = make_env("train/l1_loop", copies, seed=0)
    with torch.no_grad():
        rollout = env.rollout(256, learners["uint8"].agent.get_policy_operator(),
                              break_when_any_done=False)
    inputs = {"uint8": rollout.clone, "float": lambda: maps_as_float(rollout)}
    seconds = {name: [] for name in learners}
    for round_ in range(rounds + 1):
        for name, learner in learners.items():
            data = inputs[name]()
            start = time.perf_counter()
            learner.update(data)
            if round_:
                seconds[name].append(time.perf_counter() - start)
    same = all(torch.equal(a, b) for a, b in zip(learners["uint8"].agent.parameters(),
                                                  learners["float"].agent.parameters()))
    print(f"{copies} copies, {rollout.numel()} transitions; weights identical: {same}")
    for name, times in seconds.items():
        print(name, [round(t, 3) for t in times])
    ratios = [a / b for a, b in zip(seconds["uint8"], seconds["float"])]
    print("uint8 / float per round", [round(r, 3) for r in ratios],
          "median", round(statistics.median(ratios), 3))


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
