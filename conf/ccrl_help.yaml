# @package hydra.help
# --help of ccrl's commands: their config groups and every key of their schema, with its
# one-line description and the value it has after the given overrides (the resolver
# ccrl.keys, ccrl/training/config.py). `--cfg job` prints the composed config itself.
app_name: ccrl-${hydra.job.name}
template: |-
  ${hydra.help.app_name} [group=option ...] [key=value ...]

  == Config groups (group=option) ==
  $APP_CONFIG_GROUPS

  == Keys (with the values of this command line; key=value overrides one) ==
  ${ccrl.keys:}

  ${hydra.help.footer}
