# @package _global_
# PPO: no curriculum; N copies of every level from the start.
# What an algorithm file may set: see ccppo.yaml.
algorithm:
  name: ppo
  schedule:
    _target_: ccrl.training.curriculum.NoCurriculum
