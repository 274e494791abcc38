# @package _global_
# CPPO: stage i trains on N*i copies of level i alone (as many envs as CCPPO).
# What an algorithm file may set: see ccppo.yaml.
algorithm:
  name: cppo
  schedule:
    _target_: ccrl.training.curriculum.Sequential
