# MAPPO (ccrl.agent.mappo.MAPPO) for a team of robots (env.num_robots >= 2): the paper's
# encoder and a categorical actor shared over the robots, and a centralised critic (every
# robot's value from all the robots' features); PPO's keys and DrAC's. Its keys, with their
# defaults and descriptions, are in that class's Settings; `ccrl-train --help
# algorithm/learner=mappo` lists them as algorithm.learner.*, e.g.
#   ccrl-train env.num_robots=2 algorithm/learner=mappo algorithm.learner.epochs=4
_target_: ccrl.agent.mappo.MAPPO
