# A hyperparameter search with Optuna (hydra-optuna-sweeper: pip install 'ccrl[optuna]').
# Each trial is one training run; ccrl-train returns its objective= (default: the last
# evaluation's mean exploration rate), which the study maximises. The trials land in
# SWEEP_DIR/ALGO_seedS_trial<N>, the best parameters in SWEEP_DIR/optimization_results.yaml.
#
#   ccrl-train -m hydra/sweeper=tune hydra.sweeper.n_trials=30 train.max_steps=20000
#   ccrl-train -m hydra/sweeper=tune 'hydra.sweeper.params={optim.lr:tag(log,interval(1e-5,1e-3))}'
#   ccrl-train -m hydra/sweeper=tune objective=transitions hydra.sweeper.direction=minimize \
#       curriculum.stop_when_converged=true
defaults:
  - optuna

direction: maximize
study_name: ccrl
n_trials: 20
n_jobs: 1                 # trials at once; with hydra/launcher=parallel, say how many cores
sampler:
  seed: 0                 # the study's own seed: the same command proposes the same trials
# What the search varies: the PPO knobs the paper tuned by hand.
params:
  optim.lr: tag(log, interval(1e-5, 1e-3))
  algorithm.learner.clip_epsilon: interval(0.1, 0.3)
  algorithm.learner.entropy_coeff: tag(log, interval(1e-4, 1e-1))
