algorithm:
  name: ccppo
  schedule: cumulative
seed: 30
device: cpu
maps:
  train:
  - train/l1_loop
  - train/l2_corridor
  - train/l3_rooms
  - train/l4_corner
  - train/l5_combination
  test:
  - test/t1_small_office
  - test/t2_warehouse
  - test/t3_maze
  - test/t4_large_hall
  - test/t5_irregular
env:
  num_envs_per_map: 4
  num_workers: 0
  max_episode_steps: 300
  num_obstacles: 4
  success_threshold: 0.99
train:
  max_steps: 300000
  rollout_steps: 256
  restart_envs_at_eval: true
  num_threads: 1
loss:
  epochs: 10
  minibatches: 8
  gamma: 0.995
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.01
  critic_coeff: 1.0
  normalize_advantage: true
  max_grad_norm: 0.5
  drac_coeff: 0.1
  compile: true
optim:
  lr: 0.0003
  eps: 1.0e-05
  weight_decay: 0.001
model:
  map_encoder: conv
  sensor_encoder: mlp
  channels:
  - 8
  - 16
  hidden_size: 32
  precision: float32
eval:
  every: 1000
  episodes: 3
  success_threshold: 1.0
curriculum:
  window: 10
  threshold: 0.95
  stop_when_converged: false
logger: csv
resume: null
progress: false
