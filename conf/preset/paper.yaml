# @package _global_
# preset=paper: the paper's own setting, for ccrl-train and ccrl-evaluate alike.
# This file only names the choice; what it sets lies in preset_train/paper.yaml and
# preset_evaluate/paper.yaml (the two commands have different keys).
