"""Stable-Baselines3 out of the box: the paper's encoder as an SB3 features extractor.

SB3's default ``MultiInputPolicy`` reads the uint8 ``map_obs`` of ``ccrl/Exploration-v0`` as an
image and runs its NatureCNN on it, which needs at least 36x36 pixels; the state maps are
24x24. :class:`ExplorationExtractor` runs :class:`~ccrl.agent.models.ConvMapEncoder` and
:class:`~ccrl.agent.models.MLPSensorEncoder` instead, and :func:`policy_kwargs` makes the rest
of the policy the paper's: linear actor and critic heads on the shared features.

Needs ``pip install 'ccrl[sb3]'``. Example::

    import gymnasium as gym
    from stable_baselines3 import PPO
    import ccrl  # registers the id
    from ccrl.agent.sb3 import policy_kwargs

    model = PPO("MultiInputPolicy", gym.make("ccrl/Exploration-v0", map="tiny/box"),
                policy_kwargs=policy_kwargs())
    model.learn(10_000)
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from gymnasium import spaces

from ccrl.agent.models import (
    AUX_KEY,
    MAP_KEY,
    ConvMapEncoder,
    ExplorationEncoder,
    MLPSensorEncoder,
)

try:
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
except ImportError as error:  # SB3 is an optional extra
    raise ImportError("ccrl.agent.sb3 needs Stable-Baselines3: pip install 'ccrl[sb3]'") from error


class ExplorationExtractor(BaseFeaturesExtractor):
    """The paper's shared encoder over SB3's observation dict: ``[B, features_dim]``, the map
    features then the sensor features, sized from ``observation_space`` (``map_obs`` Box
    ``(C, H, W)``, ``aux_obs`` Box ``(A,)``).

    SB3 hands it the maps as floats already divided by 255 (its ``normalize_images=True``,
    which :func:`policy_kwargs` pins), which ConvMapEncoder takes as they are; SB3's
    orthogonal initialisation (gain sqrt(2) for the extractor) is the paper's.
    """

    def __init__(self, observation_space: spaces.Dict, channels: Sequence[int] = (8, 16),
                 hidden_size: int = 32):
        map_shape = observation_space[MAP_KEY].shape
        aux_size = observation_space[AUX_KEY].shape[-1]
        encoder = ExplorationEncoder(
            ConvMapEncoder(map_shape=map_shape, channels=channels, hidden_size=hidden_size),
            MLPSensorEncoder(aux_size=aux_size, hidden_size=hidden_size),
        )
        super().__init__(observation_space, features_dim=encoder.out_features)
        # Weights stay contiguous: SB3's orthogonal init views them flat (channels-last fails).
        self.encoder = encoder

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.encoder(observations[MAP_KEY], observations[AUX_KEY])


def policy_kwargs(**overrides) -> dict:
    """``policy_kwargs`` for ``PPO("MultiInputPolicy", env, policy_kwargs=...)`` (or A2C):
    the :class:`ExplorationExtractor` shared by actor and critic, no hidden layers after it
    (``net_arch=[]``: linear heads, as the paper) and SB3's own division of the maps by 255.
    ``overrides`` replace entries, e.g. ``features_extractor_kwargs={"hidden_size": 64}``."""
    return {
        "features_extractor_class": ExplorationExtractor,
        "net_arch": [],
        "normalize_images": True,  # ConvMapEncoder scales only uint8 input; SB3 casts to float
        **overrides,
    }
