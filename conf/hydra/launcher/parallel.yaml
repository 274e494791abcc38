# Runs sweep jobs side by side in local processes (joblib). Pick the job count with
# hydra.launcher.n_jobs (default: one per core) and give each job its share of cores
# with train.num_threads, e.g. 16 cores: hydra.launcher.n_jobs=8 train.num_threads=2.
defaults:
  - joblib

n_jobs: -1
