# @package _global_
# No preset: ccrl's own defaults (conf/config.yaml, conf/evaluate.yaml).
