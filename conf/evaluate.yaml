# ccrl-evaluate: learned policies and baselines on the test maps (ccrl/experiments/evaluate.py).
# Every key, its default and its range are in ccrl.experiments.evaluation_config.EvaluateConfig;
# `ccrl-evaluate --cfg job` prints the composed config.
#
#   ccrl-evaluate checkpoint=outputs/multirun/SWEEP eval.episodes=20   # every run of a sweep
#   ccrl-evaluate policy=frontier                                      # baselines
#   ccrl-evaluate policy=random maps.test=[test/t3_maze,my_map.png]
#   ccrl-evaluate preset=paper policy=frontier                         # the paper's test maps
#   ccrl-evaluate preset=generated policy=frontier                     # held-out generated buildings
#   ccrl-evaluate preset=paper checkpoint=paper:ccppo                  # the authors' released networks
defaults:
  - evaluate_base
  - preset: none
  - optional preset_evaluate@_global_: ${preset}
  - ccrl_help
  - _self_

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    name: evaluate
  sweep:
    dir: outputs/evaluate/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  help:
    # Only the groups ccrl-evaluate takes (the training groups share this directory).
    template: |-
      ${hydra.help.app_name} [preset=none|paper|generated] [key=value ...]

      == Config groups (group=option) ==
      preset: none, paper, generated

      == Keys (with the values of this command line; key=value overrides one) ==
      ${ccrl.keys:}

      ${hydra.help.footer}
