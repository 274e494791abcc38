# IPPO (ccrl.agent.mappo.IPPO) for a team of robots (env.num_robots >= 2): MAPPO's network
# with each robot's own critic (its value from its own features), every weight shared over
# the robots; PPO's keys and DrAC's. Its keys, with their defaults and descriptions, are in
# that class's Settings; `ccrl-train --help algorithm/learner=ippo` lists them as
# algorithm.learner.*, e.g.
#   ccrl-train env.num_robots=2 algorithm/learner=ippo algorithm.learner.epochs=4
_target_: ccrl.agent.mappo.IPPO
