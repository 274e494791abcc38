# Recurrent PPO (ccrl.agent.recurrent_ppo.RecurrentPPO): the paper's encoder, a GRU or an
# LSTM, then the actor and critic heads, trained on whole env sequences; no DrAC. Its keys,
# with their defaults and descriptions, are in that class's Settings; `ccrl-train --help
# algorithm/learner=recurrent_ppo` lists them as algorithm.learner.*, e.g.
#   ccrl-train algorithm/learner=recurrent_ppo algorithm.learner.cell=lstm algorithm.learner.hidden_size=128
_target_: ccrl.agent.recurrent_ppo.RecurrentPPO
