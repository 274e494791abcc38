"""ccrl: cumulative curriculum reinforcement learning for autonomous exploration, on TorchRL."""

import multiprocessing

from ccrl.threads import prefer_passive_openmp_wait

prefer_passive_openmp_wait()  # before anything loads torch (and with it OpenMP)

# Importing torchrl sets the process's start method to spawn when none is set yet; a
# Gymnasium user's async vector env (a script without a main guard) expects the
# platform's default, so it is put back. TorchRL's own workers (ParallelEnv) still spawn:
# they ask for a spawn context while the start method is unset.
_start_method = multiprocessing.get_start_method(allow_none=True)
import torchrl  # noqa: E402, F401

multiprocessing.set_start_method(_start_method, force=True)
del _start_method

import gymnasium  # noqa: E402

__version__ = "0.1.0"

if "ccrl/Exploration-v0" not in gymnasium.registry:
    gymnasium.register(id="ccrl/Exploration-v0", entry_point="ccrl.env.gym:ExplorationGymEnv",
                       max_episode_steps=None)
