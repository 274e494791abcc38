# @package _global_
# ccrl-train preset=generated: the paper's sensor and agent mark, and five generated levels
# in the paper's order of features (loop, corridor, rooms, corners, all four), each a pool
# of maps.pool_size buildings of rising difficulty (ccrl/training/levels.py).
maps:
  train:
    - generated:loops@0.2
    - generated:corridors@0.4
    - generated:rooms@0.6
    - generated:corners@0.8
    - generated:loops+corridors+rooms+corners@1.0
env:
  lidar:
    model: sampled
  agent_mark: paper
