# @package _global_
# ccrl-evaluate preset=paper: the paper's five test maps, with its sampled lidar and its
# GEM agent mark (also for the baselines, which have no checkpoint to take them from).
maps:
  test: [paper/t1, paper/t2, paper/t3, paper/t4, paper/t5]
env:
  lidar:
    model: sampled
  agent_mark: paper
