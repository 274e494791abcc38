# @package _global_
# CCPPO: stage i trains on N copies of each level 1..i (cumulative curriculum).
#
# An algorithm file is a variant: its `algorithm:` block names it and its curriculum
# schedule (a class named by Hydra's _target_, built with its other keys as arguments),
# and it may set any other key too (algorithm.learner.*, optim.*, curriculum.*, train.*,
# ...), e.g.
#   algorithm:
#     learner:
#       drac_coeff: 0.0
# Presets (preset=...) come after it and the command line wins over both. A variant of
# your own: a file like this one in a directory of yours, then
#   ccrl-train hydra.searchpath=[file://MY_CONF] algorithm=my_variant
# or no file at all: ccrl-train algorithm.name=mine algorithm.schedule._target_=my_module.MySchedule
algorithm:
  name: ccppo
  schedule:
    _target_: ccrl.training.curriculum.Cumulative
