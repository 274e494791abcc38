"""The paper's actor-critic network, as TensorDict modules.

Input keys (from :func:`ccrl.env.builders.make_env`): ``"map_obs"`` uint8 ``[*B, 2, 24, 24]``
(channel 0 the global exploration map, channel 1 the local egocentric map, cell values
0..255) and ``"aux_obs"`` float32 ``[*B, 32]`` (31 lidar readings in [0, 1], then
orientation / 4). Any leading batch shape ``*B`` works: rollouts are ``[maps, copies]``,
training batches ``[transitions]``.

The default network (``docs/DESIGN.md``)::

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
    >>> ActingPolicy(agent)(td.exclude("action"))["action"].shape
    torch.Size([4])
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs.utils import exploration_type
from torchrl.modules import ActorValueOperator, ProbabilisticActor, ValueOperator

from ccrl.agent.chunks import in_chunks
from ccrl.agent.pooling import max_pool2_relu
from ccrl.env.simulator import AGENTS
from ccrl.env.transforms import rotate_state

MAP_KEY, AUX_KEY, FEATURES_KEY = "map_obs", "aux_obs", "features"
#: The paper's sizes, for a network built without an env at hand; training and evaluation
#: size theirs from the env's specs (:func:`sizes_from_specs`).
NUM_ACTIONS = 3
MAP_SHAPE = (2, 24, 24)
AUX_SIZE = 32


def sizes_from_specs(observation_spec: Composite, action_spec: TensorSpec) -> dict:
    """``map_shape``, ``aux_size`` and ``num_actions`` of :func:`make_agent` read from an
    env's specs, as TorchRL's PPO example sizes its networks: a sensor with more beams or
    a larger state needs no change here. A team's env (its states and actions under
    ``"agents"``, ``[N, R, ...]``) adds ``num_robots``, R, for the team learners of
    :mod:`ccrl.agent.mappo`."""
    if MAP_KEY in observation_spec.keys():
        return {
            "map_shape": tuple(observation_spec[MAP_KEY].shape[-3:]),
            "aux_size": observation_spec[AUX_KEY].shape[-1],
            "num_actions": action_spec.space.n,
        }
    robots = observation_spec[AGENTS]
    return {
        "map_shape": tuple(robots[MAP_KEY].shape[-3:]),
        "aux_size": robots[AUX_KEY].shape[-1],
        "num_actions": action_spec[AGENTS, "action"].space.n,
        "num_robots": robots.shape[-1],
    }


class ConvMapEncoder(nn.Module):
    """Two conv + max-pool blocks and a linear layer over the ``[C, H, W]`` state maps.

    Takes uint8 maps (0..255) or floats already in [0, 1]; returns ``[*B, hidden_size]``.
    The convolutions run in channels-last layout: on CPU (oneDNN) that is about twice as
    fast as NCHW for these narrow layers. Each block pools before its ReLU, which equals
    ReLU then pool (ReLU is monotonic) on a quarter of the elements, and on float32 CPU
    batches the pool and ReLU are one kernel each way (:mod:`ccrl.agent.pooling`: same
    values, same gradients).

    ``grad_chunks``: where a gradient will be taken, each batch's forward and backward
    passes run in this many slices on the chunk workers (:mod:`ccrl.agent.chunks`); 1 is
    one pass.
    """

    def __init__(
        self,
        map_shape: Sequence[int] = MAP_SHAPE,
        channels: Sequence[int] = (8, 16),
        hidden_size: int = 32,
        grad_chunks: int = 1,
    ):
        super().__init__()
        self.grad_chunks = grad_chunks
        in_channels, height, width = map_shape
        first, second = channels
        self.map_shape = tuple(map_shape)
        self.conv1 = nn.Conv2d(in_channels, first, kernel_size=5, padding=2)
        self.conv2 = nn.Conv2d(first, second, kernel_size=3)
        self.out_shape = (second, (height // 2 - 2) // 2, (width // 2 - 2) // 2)
        self.linear = nn.Linear(math.prod(self.out_shape), hidden_size)
        self.out_features = hidden_size
        # Rotating the maps must commute with every layer for forward_with_rotation.
        self.rotatable = height == width and height % 4 == 0

    def _input(self, map_obs: torch.Tensor) -> torch.Tensor:
        maps = map_obs.reshape(-1, *self.map_shape)
        if maps.dtype == torch.uint8:
            return maps.to(torch.float32, memory_format=torch.channels_last).mul_(1 / 255)
        return maps.contiguous(memory_format=torch.channels_last)

    @staticmethod
    def _blocks(maps, conv1_weight, conv1_bias, conv2_weight, conv2_bias, groups=1):
        hidden = F.conv2d(maps, conv1_weight, conv1_bias, padding=conv1_weight.shape[-1] // 2)
        hidden = max_pool2_relu(hidden)
        hidden = F.conv2d(hidden, conv2_weight, conv2_bias, groups=groups)
        return max_pool2_relu(hidden)

    @staticmethod
    def _head(blocks: torch.Tensor, linear_weight, linear_bias) -> torch.Tensor:
        # flatten() reads channels-last memory in NCHW order, as the paper's network does.
        return F.relu(F.linear(blocks.flatten(1), linear_weight, linear_bias))

    def _weights(self) -> tuple[torch.Tensor, ...]:
        return (self.conv1.weight, self.conv1.bias, self.conv2.weight, self.conv2.bias,
                self.linear.weight, self.linear.bias)

    @classmethod
    def _features(cls, maps, conv1_weight, conv1_bias, conv2_weight, conv2_bias,
                  linear_weight, linear_bias) -> tuple[torch.Tensor]:
        blocks = cls._blocks(maps, conv1_weight, conv1_bias, conv2_weight, conv2_bias)
        return (cls._head(blocks, linear_weight, linear_bias),)

    def forward(self, map_obs: torch.Tensor) -> torch.Tensor:
        (features,) = in_chunks(self._features, self.grad_chunks, self._input(map_obs),
                                *self._weights())
        return features.reshape(*map_obs.shape[:-3], -1)

    def forward_with_rotation(self, map_obs: torch.Tensor, k: int) -> torch.Tensor:
        """Features of the maps and of the maps rotated by ``k * 90`` degrees clockwise
        (as :func:`ccrl.env.transforms.rotate_state`), stacked: ``[2 * B, hidden]``, clean first.

        One pass over the unrotated maps: a convolution of rotated maps is the rotated
        convolution of the maps with the oppositely rotated filter, and 2x2 pooling of a
        square grid of even size commutes with rotation. So each layer runs the original
        and the rotated filters side by side (twice the channels, half the batch, which
        oneDNN runs faster), and only the small last feature map is rotated back.
        """
        def features(maps, weight1, bias1, weight2, bias2, linear_weight, linear_bias):
            blocks = self._blocks(
                maps,
                torch.cat([weight1, weight1.rot90(k, (-2, -1))]), bias1.repeat(2),
                torch.cat([weight2, weight2.rot90(k, (-2, -1))]), bias2.repeat(2),
                groups=2,
            )
            clean, rotated = blocks.chunk(2, dim=1)
            both = self._head(torch.cat([clean, rotated.rot90(-k, (-2, -1))]),
                              linear_weight, linear_bias)
            return both.tensor_split(2)  # one head call for both halves, as one pass had

        clean, rotated = in_chunks(features, self.grad_chunks, self._input(map_obs),
                                   *self._weights())
        return torch.cat([clean, rotated])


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
    """Map and sensor encoders side by side; their outputs concatenated, ``[*B, F]``.

    ``map_dtype`` torch.bfloat16 runs the map encoder under autocast (bf16 convolutions
    and matrix products, float32 weights and output); None keeps everything float32.
    """

    def __init__(self, map_encoder: nn.Module, sensor_encoder: nn.Module,
                 map_dtype: torch.dtype | None = None):
        super().__init__()
        self.map_encoder = map_encoder
        self.sensor_encoder = sensor_encoder
        self.map_dtype = map_dtype
        self.out_features = map_encoder.out_features + sensor_encoder.out_features

    def _maps(self, encode, map_obs: torch.Tensor, *args) -> torch.Tensor:
        if self.map_dtype is None:
            return encode(map_obs, *args)
        with torch.autocast(map_obs.device.type, dtype=self.map_dtype):
            return encode(map_obs, *args).float()

    def forward(self, map_obs: torch.Tensor, aux_obs: torch.Tensor) -> torch.Tensor:
        maps = self._maps(self.map_encoder, map_obs)
        return torch.cat([maps, self.sensor_encoder(aux_obs)], dim=-1)

    def forward_with_rotation(
        self, map_obs: torch.Tensor, aux_obs: torch.Tensor, k: int
    ) -> torch.Tensor:
        """Features of a flat batch ``[B]`` of states and of the same states rotated by
        ``k * 90`` degrees clockwise (:func:`~ccrl.env.transforms.rotate_state`): ``[2B, F]``,
        clean first. A map encoder whose ``rotatable`` is true provides its own
        ``forward_with_rotation(map_obs, k)`` (the conv encoder rotates its filters rather
        than the maps); any other gets the rotated maps in a second half-batch."""
        rotated_map, rotated_aux = rotate_state(map_obs, aux_obs, k)
        if getattr(self.map_encoder, "rotatable", False):
            maps = self._maps(self.map_encoder.forward_with_rotation, map_obs, k)
        else:
            maps = self._maps(self.map_encoder, torch.cat([map_obs, rotated_map]))
        sensors = self.sensor_encoder(torch.cat([aux_obs, rotated_aux]))
        return torch.cat([maps, sensors], dim=-1)


#: ``model.precision`` values: the dtype the map encoder computes in (None: float32).
PRECISIONS = {"float32": None, "bfloat16": torch.bfloat16}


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
    precision: str = "float32",
    grad_chunks: int = 2,
    map_shape: Sequence[int] = MAP_SHAPE,
    aux_size: int = AUX_SIZE,
    num_actions: int = NUM_ACTIONS,
) -> ActorValueOperator:
    """The actor-critic: a shared encoder writing ``"features"``, a categorical policy head
    (``"logits"``, ``"action"``, ``"action_log_prob"``) and a value head (``"state_value"``,
    ``[*B, 1]``). ``agent.get_policy_operator()`` acts, ``agent.get_value_operator()`` values.

    Map encoders are built as ``cls(map_shape=..., channels=..., hidden_size=...)``, sensor
    encoders as ``cls(aux_size=..., hidden_size=...)``; both expose ``out_features``.
    ``precision`` (:data:`PRECISIONS`) is the map encoder's compute precision;
    ``grad_chunks`` goes to a map encoder that has that attribute (:class:`ConvMapEncoder`).
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {sorted(PRECISIONS)}, got {precision!r}")
    maps = resolve(map_encoder, MAP_ENCODERS)(
        map_shape=map_shape, channels=channels, hidden_size=hidden_size
    )
    if hasattr(maps, "grad_chunks"):
        maps.grad_chunks = grad_chunks
    encoder = ExplorationEncoder(
        maps,
        resolve(sensor_encoder, SENSOR_ENCODERS)(aux_size=aux_size, hidden_size=hidden_size),
        map_dtype=PRECISIONS[precision],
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


class ActingPolicy(TensorDictModuleBase):
    """The agent's policy for collecting and evaluating: encoder, actor head and one
    categorical draw per state, in one module that shares the agent's parameters.

    Writes ``action`` and ``action_log_prob`` like ``agent.get_policy_operator()`` with
    the same distribution, at about half the cost per environment step: no intermediate
    TensorDicts or distribution objects for the few states of a step. Samples under
    ``InteractionType.RANDOM`` (the collectors' default) and takes the most likely action
    under ``MODE`` or ``DETERMINISTIC``: the process-wide interaction type, or
    :attr:`interaction` where set. The draws come from :attr:`generator` (None: torch's
    global generator).
    """

    in_keys = [MAP_KEY, AUX_KEY]
    out_keys = ["action", "action_log_prob"]

    def __init__(self, agent: ActorValueOperator):
        super().__init__()
        self.encoder = agent.module[0].module
        self.actor = agent.get_policy_head().module[0].module
        self.generator: torch.Generator | None = None
        self.interaction: InteractionType | None = None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        log_probs = self.actor(
            self.encoder(tensordict.get(MAP_KEY), tensordict.get(AUX_KEY))
        ).log_softmax(-1)
        interaction = self.interaction or exploration_type()
        if interaction in (InteractionType.MODE, InteractionType.DETERMINISTIC):
            action = log_probs.argmax(-1)
        else:
            draws = torch.multinomial(log_probs.exp().reshape(-1, log_probs.shape[-1]), 1,
                                      generator=self.generator)
            action = draws.reshape(log_probs.shape[:-1])
        tensordict.set("action", action)
        tensordict.set("action_log_prob", log_probs.gather(-1, action.unsqueeze(-1)).squeeze(-1))
        return tensordict
