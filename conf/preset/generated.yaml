# @package _global_
# preset=generated: the paper's setting on generated buildings instead of its five maps
# for ccrl-train, and the generalisation benchmark on held-out generated buildings for
# ccrl-evaluate (what each sets lies in preset_train/generated.yaml and
# preset_evaluate/generated.yaml).
