# @package _global_
# ccrl-evaluate preset=generated: the generalisation benchmark (docs/GENERATOR.md). One
# held-out set per feature, each maps.benchmark_size buildings of maps.benchmark_seed (the
# training pools take seed 0, so none of these buildings was trained on), every building
# played eval.episodes times in one batched env; with the paper's sampled lidar and GEM
# agent mark, as ccrl-train preset=generated trains (also for the baselines).
maps:
  test:
    - generated:loops@0.5
    - generated:corridors@0.5
    - generated:rooms@0.5
    - generated:corners@0.5
  benchmark_size: 50
  benchmark_seed: 1
eval:
  # Episodes per building: 200 copies per set; the commands peaked at 1.4 to 1.9 GB.
  episodes: 4
env:
  lidar:
    model: sampled
  agent_mark: paper
