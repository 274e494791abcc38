"""ccrl: cumulative curriculum reinforcement learning for autonomous exploration, on TorchRL."""

from ccrl.threads import prefer_passive_openmp_wait

prefer_passive_openmp_wait()  # before anything loads torch (and with it OpenMP)

import gymnasium  # noqa: E402

__version__ = "0.1.0"

if "ccrl/Exploration-v0" not in gymnasium.registry:
    gymnasium.register(id="ccrl/Exploration-v0", entry_point="ccrl.env.gym:ExplorationGymEnv",
                       max_episode_steps=None)
