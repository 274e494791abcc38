# Runs every sweep job as a SLURM job (hydra-submitit-launcher: pip install 'ccrl[slurm]').
#   ccrl-train -m hydra/launcher=slurm hydra.launcher.partition=cpu seed=1,11,30,80,90 \
#       algorithm=ccppo,cppo,ppo preset=paper resume=auto hydra.sweep.dir=/shared/ccrl_sweep
# One job per run; give it the cores its threads use (train.num_threads) and a time limit;
# a preempted or timed-out run continues from its checkpoint when the same command runs
# again with resume=auto.
defaults:
  - submitit_slurm

partition: null          # the SLURM partition (queue)
timeout_min: 1440        # the job's wall-clock limit, minutes
cpus_per_task: 2         # cores per run; set train.num_threads to match
gpus_per_node: 0         # GPUs per run (device=cuda needs 1)
mem_gb: 8                # memory per run
tasks_per_node: 1
nodes: 1
array_parallelism: 64    # at most this many runs at once
