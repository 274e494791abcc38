"""TorchRL's GymEnv over ``ccrl/Exploration-v0`` reads ``explore_rate`` from ``info``."""

import torch
from torchrl.envs import default_info_dict_reader
from torchrl.envs.libs.gym import GymEnv

import ccrl  # noqa: F401  (registers the id)
from ccrl.env.gym import ENV_ID


def test_torchrl_gymenv_reads_explore_rate():
    env = GymEnv(ENV_ID, map="tiny/box")
    env.set_info_dict_reader(default_info_dict_reader(["explore_rate"]))
    env.set_seed(0)
    rollout = env.rollout(20)
    rates = rollout["next", "explore_rate"]
    assert rates.dtype == torch.float32 and ((rates > 0) & (rates <= 1)).all()
    assert (rates.diff() >= 0).all()  # the explored share never shrinks within an episode
