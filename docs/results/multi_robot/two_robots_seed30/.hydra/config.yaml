algorithm:
  name: ccppo
  schedule:
    _target_: ccrl.training.curriculum.Cumulative
  learner:
    _target_: ccrl.agent.mappo.MAPPO
seed: 30
device: cpu
maps:
  train:
  - paper/l1_loop
  - paper/l2_corridor
  - paper/l3_rooms
  - paper/l4_corner
  - paper/l5_combination
  pool_size: 16
  buildings: pool
  generator_seed: 0
env:
  max_episode_steps: 300
  success_threshold: 0.99
  num_obstacles: 4
  lidar:
    model: sampled
    num_beams: 31
    step_deg: 9.0
    max_range: 50.0
    range_noise: 0.0
    dropout: 0.0
  agent_mark: paper
  odometry_slip: 0.0
  num_robots: 2
  robot_reward: team
  num_envs_per_map: 4
  num_workers: 0
train:
  max_steps: 150000
  rollout_steps: 256
  restart_envs_at_eval: true
  num_threads: 1
  free_cores: false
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
  video: false
curriculum:
  window: 10
  threshold: 0.95
  stop_when_converged: false
logger: none
resume: docs/results/multi_robot/two_robots_seed30
progress: false
objective: explore_rate
