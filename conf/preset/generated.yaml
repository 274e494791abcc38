# @package _global_
# preset=generated: the paper's setting on generated buildings instead of its five maps
# (what it sets lies in preset_train/generated.yaml; ccrl-evaluate keeps its defaults).
