# PPO with the DrAC rotation term (ccrl.agent.ppo.PPODrAC), the paper's update rule and the
# default. Its keys, with their defaults and descriptions, are in that class's Settings;
# `ccrl-train --help` lists them as algorithm.learner.*, e.g.
#   ccrl-train algorithm.learner.drac_coeff=0 algorithm.learner.epochs=4
_target_: ccrl.agent.ppo.PPODrAC
