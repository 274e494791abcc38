# @package _global_
# ccrl-train preset=paper: the paper's maps, its sampled lidar and its GEM agent mark.
# Every other default of ccrl-train is already the paper's (ccrl/training/config.py).
maps:
  train: [paper/l1_loop, paper/l2_corridor, paper/l3_rooms, paper/l4_corner, paper/l5_combination]
env:
  lidar:
    model: sampled
  agent_mark: paper
