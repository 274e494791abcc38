"""Gymnasium entry point: one exploration env with the paper's state, id ``ccrl/Exploration-v0``.

For Stable-Baselines3, CleanRL or hand-written loops. It is the TorchRL env of
:func:`ccrl.env.builders.make_env` with one copy, seen through the Gymnasium API — the same
simulator and transforms, not a second implementation.

Example:
    >>> import gymnasium as gym
    >>> import ccrl  # registers the id
    >>> env = gym.make("ccrl/Exploration-v0", map="train/l1_loop")
    >>> obs, info = env.reset(seed=0)
    >>> obs["map_obs"].shape, obs["aux_obs"].shape
    ((2, 24, 24), (32,))
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from ccrl.env.actions import NUM_ACTIONS
from ccrl.env.builders import make_env

ENV_ID = "ccrl/Exploration-v0"


class ExplorationGymEnv(gym.Env):
    """Observation ``{"map_obs": uint8 (2, H, W), "aux_obs": float32 (32,)}``,
    ``Discrete(3)`` actions (0 left, 1 forward, 2 right), ``terminated`` on collision or
    success and ``truncated`` at the step limit. ``info`` carries ``explore_rate`` and
    ``collision``. Keyword arguments are :class:`~ccrl.env.settings.EnvSettings` fields.

    Seeding follows Gymnasium: ``reset(seed=s)`` plays reproducible episodes, and the
    first ``reset()`` without a seed draws one from fresh entropy, so instances (and the
    copies of ``gymnasium.make_vec``) play different episodes.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, map: str = "train/l1_loop", render_mode: str | None = None,
                 frameskip: int = 1, **env_kwargs):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        # TorchRL's GymEnv passes frameskip=1; a step here is always one action.
        if frameskip != 1:
            raise ValueError(f"frameskip must be 1 (one action per step), got {frameskip!r}")
        self.render_mode = render_mode
        if env_kwargs.get("num_robots", 1) != 1:
            raise ValueError(f"{ENV_ID} is one robot's env: env.num_robots must be 1, got "
                             f"{env_kwargs['num_robots']!r} (a team is ExplorationEnv's, "
                             f"num_robots=R)")
        self._env = make_env(map, 1, **env_kwargs)
        specs = self._env.observation_spec
        map_shape = tuple(specs["map_obs"].shape[1:])
        aux_size = specs["aux_obs"].shape[-1]
        self.observation_space = spaces.Dict(
            map_obs=spaces.Box(0, 255, map_shape, dtype=np.uint8),
            aux_obs=spaces.Box(0.0, 1.0, (aux_size,), dtype=np.float32),
        )
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._td = None
        self._seeded = False

    @staticmethod
    def _observation(td) -> dict:
        return {"map_obs": td["map_obs"][0].numpy(), "aux_obs": td["aux_obs"][0].numpy()}

    @staticmethod
    def _info(td) -> dict:
        # numpy scalars: TorchRL's info readers take their dtype.
        return {"explore_rate": np.float32(td["explore_rate"][0]),
                "collision": np.bool_(bool(td["collision"][0]))}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            # Without a seed, np_random was seeded from OS entropy by Gymnasium.
            self._env.set_seed(seed if seed is not None
                               else int(self.np_random.integers(2**31 - 1)))
            self._seeded = True
        self._td = self._env.reset()
        return self._observation(self._td), self._info(self._td)

    def step(self, action):
        if self._env.base_env._closed:
            raise RuntimeError("step() after close(): make a new env")
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        self._td["action"] = torch.tensor([self._checked(action)])
        out = self._env.step(self._td)["next"]
        self._td = out
        return (
            self._observation(out),
            float(out["reward"][0]),
            bool(out["terminated"][0]),
            bool(out["truncated"][0]),
            self._info(out),
        )

    def _checked(self, action) -> int:
        """The action as an int; anything but an integer in 0..2 is a one-line error."""
        integral = isinstance(action, (int, np.integer)) and not isinstance(action, bool)
        if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
            action, integral = action.item(), True
        if not integral or not self.action_space.contains(int(action)):
            raise ValueError(f"action must be an integer in 0..{NUM_ACTIONS - 1} "
                             f"(0 left, 1 forward, 2 right), got {action!r}")
        return int(action)

    def close(self):
        self._env.close()
        super().close()

    def render(self):
        if self.render_mode == "rgb_array":
            return self._env.base_env.render(0)
        return None
