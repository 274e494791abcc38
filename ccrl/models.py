"""The paper's actor-critic network, as TensorDict modules.

Input keys (from :func:`ccrl.envs.make_env`): ``"map_obs"`` uint8 ``[*B, 2, 24, 24]``
(channel 0 the global exploration map, channel 1 the local egocentric map, cell values
0..255) and ``"aux_obs"`` float32 ``[*B, 32]`` (31 lidar readings in [0, 1], then
orientation / 4). Any leading batch shape ``*B`` works: rollouts are ``[maps, copies]``,
training batches ``[transitions]``.

The default network (``FACTS.md``)::

    map_obs / 255 -> conv 5x5 (2->8, pad 2) -> ReLU -> max-pool 2
                  -> conv 3x3 (8->16)       -> ReLU -> max-pool 2 -> flatten (400)
                  -> linear 400->32 -> ReLU                          \\
    aux_obs       -> linear 32->32  -> ReLU                          -> concat (64)
    features (64) -> actor linear 64->3 (logits), critic linear 64->1 (state value)

Orthogonal initialisation, gain sqrt(2) in the encoders, 0.01 for the actor head, 1.0 for
the critic head, zero biases.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> agent = make_agent()
    >>> td = TensorDict({"map_obs": torch.zeros(4, 2, 24, 24, dtype=torch.uint8),
    ...                  "aux_obs": torch.zeros(4, 32)}, batch_size=[4])
    >>> td = agent(td)
    >>> td["action"].shape, td["action_log_prob"].shape, td["state_value"].shape
    (torch.Size([4]), torch.Size([4]), torch.Size([4, 1]))
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import ActorValueOperator, ProbabilisticActor, ValueOperator

MAP_KEY, AUX_KEY, FEATURES_KEY = "map_obs", "aux_obs", "features"
NUM_ACTIONS = 3
MAP_SHAPE = (2, 24, 24)
AUX_SIZE = 32


class ConvMapEncoder(nn.Module):
    """Two conv + max-pool blocks and a linear layer over the ``[C, H, W]`` state maps.

    Takes uint8 maps (0..255) or floats already in [0, 1]; returns ``[*B, hidden_size]``.
    The convolutions run in channels-last layout: on CPU (oneDNN) that is about twice as
    fast as NCHW for these narrow layers, with the same results.
    """

    def __init__(
        self,
        map_shape: Sequence[int] = MAP_SHAPE,
        channels: Sequence[int] = (8, 16),
        hidden_size: int = 32,
    ):
        super().__init__()
        in_channels, height, width = map_shape
        first, second = channels
        self.map_shape = tuple(map_shape)
        self.convs = nn.Sequential(
            nn.Conv2d(in_channels, first, kernel_size=5, padding=2),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(first, second, kernel_size=3),
            nn.ReLU(),
            nn.MaxPool2d(2),
        )
        conv_height, conv_width = (height // 2 - 2) // 2, (width // 2 - 2) // 2
        self.linear = nn.Sequential(
            nn.Linear(second * conv_height * conv_width, hidden_size), nn.ReLU()
        )
        self.out_features = hidden_size

    def forward(self, map_obs: torch.Tensor) -> torch.Tensor:
        batch = map_obs.shape[:-3]
        maps = map_obs.reshape(-1, *self.map_shape)
        if maps.dtype == torch.uint8:
            maps = maps.to(torch.float32, memory_format=torch.channels_last).mul_(1 / 255)
        else:
            maps = maps.contiguous(memory_format=torch.channels_last)
        # flatten() reads channels-last memory in NCHW order, as the paper's network does.
        hidden = self.linear(self.convs(maps).flatten(1))
        return hidden.reshape(*batch, -1)


class MLPSensorEncoder(nn.Module):
    """One linear layer and ReLU over the auxiliary vector: ``[*B, A] -> [*B, hidden]``."""

    def __init__(self, aux_size: int = AUX_SIZE, hidden_size: int = 32):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(aux_size, hidden_size), nn.ReLU())
        self.out_features = hidden_size

    def forward(self, aux_obs: torch.Tensor) -> torch.Tensor:
        return self.net(aux_obs)


#: Encoders selectable by name from the config (``model.map_encoder`` /
#: ``model.sensor_encoder``); any other value is read as ``"package.module:Class"``.
MAP_ENCODERS: dict[str, Callable[..., nn.Module]] = {"conv": ConvMapEncoder}
SENSOR_ENCODERS: dict[str, Callable[..., nn.Module]] = {"mlp": MLPSensorEncoder}


def resolve(name: str, registry: dict[str, Callable[..., nn.Module]]) -> Callable[..., nn.Module]:
    """An encoder class from its registry name or its ``"package.module:Class"`` path."""
    if name in registry:
        return registry[name]
    module_name, sep, attr = name.partition(":")
    if not sep:
        raise ValueError(
            f"unknown encoder {name!r}: expected one of {sorted(registry)} or 'module:Class'"
        )
    return getattr(importlib.import_module(module_name), attr)


class ExplorationEncoder(nn.Module):
    """Map and sensor encoders side by side; their outputs concatenated, ``[*B, F]``."""

    def __init__(self, map_encoder: nn.Module, sensor_encoder: nn.Module):
        super().__init__()
        self.map_encoder = map_encoder
        self.sensor_encoder = sensor_encoder
        self.out_features = map_encoder.out_features + sensor_encoder.out_features

    def forward(self, map_obs: torch.Tensor, aux_obs: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.map_encoder(map_obs), self.sensor_encoder(aux_obs)], dim=-1)


def orthogonal_init(module: nn.Module, gain: float) -> None:
    """Orthogonal weights with ``gain`` and zero biases for every conv and linear layer."""
    for layer in module.modules():
        if isinstance(layer, (nn.Linear, nn.Conv2d)):
            nn.init.orthogonal_(layer.weight, gain)
            nn.init.zeros_(layer.bias)


def make_agent(
    *,
    map_encoder: str = "conv",
    sensor_encoder: str = "mlp",
    channels: Sequence[int] = (8, 16),
    hidden_size: int = 32,
    map_shape: Sequence[int] = MAP_SHAPE,
    aux_size: int = AUX_SIZE,
    num_actions: int = NUM_ACTIONS,
) -> ActorValueOperator:
    """The actor-critic: a shared encoder writing ``"features"``, a categorical policy head
    (``"logits"``, ``"action"``, ``"action_log_prob"``) and a value head (``"state_value"``,
    ``[*B, 1]``). ``agent.get_policy_operator()`` acts, ``agent.get_value_operator()`` values.

    Map encoders are built as ``cls(map_shape=..., channels=..., hidden_size=...)``, sensor
    encoders as ``cls(aux_size=..., hidden_size=...)``; both expose ``out_features``.
    """
    encoder = ExplorationEncoder(
        resolve(map_encoder, MAP_ENCODERS)(
            map_shape=map_shape, channels=channels, hidden_size=hidden_size
        ),
        resolve(sensor_encoder, SENSOR_ENCODERS)(aux_size=aux_size, hidden_size=hidden_size),
    )
    actor = nn.Linear(encoder.out_features, num_actions)
    critic = nn.Linear(encoder.out_features, 1)
    orthogonal_init(encoder, math.sqrt(2))
    orthogonal_init(actor, 0.01)
    orthogonal_init(critic, 1.0)
    encoder.to(memory_format=torch.channels_last)

    common = TensorDictModule(encoder, in_keys=[MAP_KEY, AUX_KEY], out_keys=[FEATURES_KEY])
    policy_head = ProbabilisticActor(
        TensorDictModule(actor, in_keys=[FEATURES_KEY], out_keys=["logits"]),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )
    value_head = ValueOperator(critic, in_keys=[FEATURES_KEY])
    return ActorValueOperator(common, policy_head, value_head)
