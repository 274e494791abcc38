algorithm:
  name: ccppo
  schedule:
    _target_: ccrl.training.curriculum.Cumulative
seed: 1
device: cpu
maps:
  train:
  - generated:loops@0.2
  - generated:corridors@0.4
  - generated:rooms@0.6
  - generated:corners@0.8
  - generated:loops+corridors+rooms+corners@1.0
  pool_size: 16
  generator_seed: 0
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
    range_noise: 0.0
    dropout: 0.0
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
  stop_when_converged: true
logger: none
resume: docs/results/generated_levels/ccppo_seed1
progress: false
objective: explore_rate
