# ccrl-train: the paper's curriculum training (CCPPO by default).
# Every key, its default (the paper's value), its range and its description are in
# ccrl/training/config.py (env.*: ccrl/env/settings.py); `ccrl-train --help` lists them, `ccrl-train --cfg job` prints
# the composed config. An algorithm file (conf/algorithm/) may set any key; presets come
# after it, the command line last.
#
#   ccrl-train algorithm=ppo seed=11
#   ccrl-train -m seed=1,11,30,80,90 algorithm=ccppo,cppo,ppo            # the paper's sweep
#   ccrl-train -m hydra/launcher=parallel train.num_threads=1 seed=1,11,30,80,90 \
#       algorithm=ccppo,cppo,ppo                                          # one job per core
#   ccrl-train preset=paper                # the paper's maps, lidar and agent mark
#   ccrl-train algorithm.schedule._target_=my_module.MySchedule  # a schedule of your own
#   ccrl-train algorithm/learner=ppo algorithm.learner.epochs=4  # the update rule and its keys
defaults:
  - base_config
  - algorithm: ccppo
  - algorithm/learner: ppo
  - preset: none
  - optional preset_train@_global_: ${preset}
  - ccrl_help
  - _self_

hydra:
  # ccrl-train writes .hydra/ itself once the run has passed its checks (ccrl/cli/train.py,
  # _record_config): Hydra would write it first, and a refused command would rewrite it.
  output_subdir: null
  run:
    dir: outputs/${algorithm.name}/${now:%Y-%m-%d_%H-%M-%S}_seed${seed}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    # ALGO_seedS, then the job's other swept values (ccrl-train puts only those in
    # override_dirname), e.g. ccppo_seed1_optim.lr@0.001; a search's trials
    # (hydra/sweeper=tune) get _trial<N> instead: they share the seed.
    subdir: ${algorithm.name}_seed${seed}${ccrl.job:${hydra.job.override_dirname},${hydra.sweeper._target_}}${ccrl.trial:${hydra.sweeper._target_},${hydra.job.num}}
  job_logging:
    formatters:
      simple:
        # The run's name in every line: a parallel sweep's jobs share one terminal.
        format: "[%(asctime)s][${algorithm.name}_seed${seed}${ccrl.job:${hydra.job.override_dirname},${hydra.sweeper._target_}}][%(levelname)s] - %(message)s"
    loggers:
      # TorchRL's INFO lines ("Initialized LazyTensorStorage ...") are chatter; its
      # warnings go through the run's own handlers (console and train.log).
      torchrl:
        level: WARNING
        propagate: true
