# Runs every sweep job as a local submitit job, as the SLURM launcher would on a cluster
# (hydra-submitit-launcher: pip install 'ccrl[slurm]'): a dry run of a cluster sweep.
defaults:
  - submitit_local

timeout_min: 1440
cpus_per_task: 1
gpus_per_node: 0
