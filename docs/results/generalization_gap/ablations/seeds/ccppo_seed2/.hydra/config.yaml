algorithm:
  name: ccppo
  schedule: cumulative
seed: 2
device: cpu
maps:
  train:
  - paper/l1_loop
  - paper/l2_corridor
  - paper/l3_rooms
  - paper/l4_corner
  - paper/l5_combination
  test:
  - paper/t1
  - paper/t2
  - paper/t3
  - paper/t4
  - paper/t5
env:
  num_envs_per_map: 4
  num_workers: 0
  max_episode_steps: 300
  num_obstacles: 4
  success_threshold: 0.99
  lidar:
    model: sampled
    num_beams: 31
    step_deg: 9.0
    max_range: 50.0
  agent_mark: paper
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
  bootstrap_truncation: true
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
logger: none
resume: docs/results/generalization_gap/ablations/seeds/ccppo_seed2
progress: false
