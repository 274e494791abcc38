"""PPO with the DrAC rotation term, on TorchRL's ``ClipPPOLoss`` and ``GAE``, and the
update that minimises it.

The agent of :func:`ccrl.agent.models.make_agent` shares one encoder between actor and critic.
:class:`PPODrACLoss` runs that encoder once per minibatch, on the clean and the rotated
states together, and hands the clean features to ``ClipPPOLoss`` whose actor and critic
are the two heads alone; the DrAC term compares the heads on the two halves (``docs/DESIGN.md``):

    coeff * ( KL(pi(.|s) detached || pi(.|rot_k(s))) + 0.5 * (V(s) detached - V(rot_k(s)))^2 )

with one ``k`` in {1, 2, 3} drawn per minibatch from the loss's own generator (``generator``;
torch's global one if None), so that nothing else a run draws moves it.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from ccrl.agent.models import make_agent
    >>> agent = make_agent()
    >>> loss = PPODrACLoss(agent)
    >>> batch = TensorDict({"map_obs": torch.zeros(8, 2, 24, 24, dtype=torch.uint8),
    ...                     "aux_obs": torch.zeros(8, 32), "action": torch.zeros(8).long(),
    ...                     "action_log_prob": torch.full((8,), -1.1),
    ...                     "advantage": torch.randn(8, 1), "value_target": torch.zeros(8, 1)},
    ...                    batch_size=[8])
    >>> sorted(k for k in loss(batch).keys() if k.startswith("loss_"))
    ['loss_critic', 'loss_drac', 'loss_entropy', 'loss_objective']
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import (
    LazyTensorStorage,
    SamplerWithoutReplacement,
    TensorDictReplayBuffer,
)
from torchrl.modules import ActorValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from ccrl.agent.models import AUX_KEY, FEATURES_KEY, MAP_KEY


class PPODrACLoss(nn.Module):
    """Clipped PPO on shared features plus the DrAC rotation-consistency term.

    Args:
        agent: the actor-critic (:func:`ccrl.agent.models.make_agent`).
        clip_epsilon, entropy_coeff, normalize_advantage: as in ``ClipPPOLoss``.
        critic_coeff: weight of ``0.5 * MSE(V, value_target)``.
        drac_coeff: weight of the DrAC term; 0 turns it off (and the rotated forward pass).
        generator: where the rotations are drawn from (None: torch's global generator).

    Reads ``map_obs``, ``aux_obs``, ``action``, ``action_log_prob``, ``advantage`` and
    ``value_target`` from a flat minibatch; returns ``loss_objective``, ``loss_critic``,
    ``loss_entropy`` and, with DrAC, ``loss_drac``, plus ClipPPOLoss's diagnostics
    (``entropy``, ``kl_approx``, ``clip_fraction``, ...). The total loss is the sum of the
    ``loss_*`` entries (:func:`total_loss`).
    """

    def __init__(
        self,
        agent: ActorValueOperator,
        *,
        clip_epsilon: float = 0.2,
        entropy_coeff: float = 0.01,
        critic_coeff: float = 1.0,
        normalize_advantage: bool = True,
        drac_coeff: float = 0.1,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        self.generator = generator
        self.encoder = agent.module[0]
        self.policy_head = agent.get_policy_head()
        self.value_head = agent.get_value_head()
        self.drac_coeff = drac_coeff
        self.ppo = ClipPPOLoss(
            self.policy_head,
            self.value_head,
            clip_epsilon=clip_epsilon,
            entropy_coeff=entropy_coeff,
            # TorchRL's "l2" is the plain squared error; the paper's value loss is half of it.
            critic_coeff=0.5 * critic_coeff,
            loss_critic_type="l2",
            normalize_advantage=normalize_advantage,
            # The heads are used as they are: no parameter copies, no functional calls.
            functional=False,
        )

    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        return self.heads_loss(batch, self.features(batch))

    def features(self, batch: TensorDictBase) -> torch.Tensor:
        """Encoder output for the minibatch, ``[B, F]``, or with DrAC ``[2B, F]``: clean,
        then rotated by one random k, from a single encoder call."""
        map_obs, aux_obs = batch.get(MAP_KEY), batch.get(AUX_KEY)
        if not self.drac_coeff:
            return self.encoder.module(map_obs, aux_obs)
        k = int(torch.randint(1, 4, (), generator=self.generator))
        return self.encoder.module.forward_with_rotation(map_obs, aux_obs, k)

    def heads_loss(self, batch: TensorDictBase, features: torch.Tensor) -> TensorDictBase:
        """The losses from the encoder output: many small ops, worth ``torch.compile``."""
        size = batch.shape[0]
        losses = self.ppo(batch.clone(False).set(FEATURES_KEY, features[:size]))
        if self.drac_coeff:
            heads = TensorDict({FEATURES_KEY: features}, batch_size=features.shape[:1])
            # torch's Categorical keeps its logits normalised: they are the log-probabilities.
            log_probs = self.policy_head.get_dist(heads).logits
            values = self.value_head(heads).get("state_value")
            target, rotated = log_probs[:size].detach(), log_probs[size:]
            kl = (target.exp() * (target - rotated)).sum(-1).mean()
            value_gap = 0.5 * (values[:size].detach() - values[size:]).pow(2).mean()
            losses.set("loss_drac", self.drac_coeff * (kl + value_gap))
        return losses


def total_loss(losses: TensorDictBase) -> torch.Tensor:
    """Sum of the ``loss_*`` entries of a loss output."""
    return sum(value for key, value in losses.items() if key.startswith("loss_"))


def make_advantage(agent: ActorValueOperator, *, gamma: float, lmbda: float,
                   bootstrap_truncation: bool = True) -> GAE:
    """GAE over ``[..., time]`` rollouts with the agent's critic.

    Bootstraps through truncation: ``("next", "terminated")`` stops the bootstrap,
    ``("next", "done")`` (terminated or truncated) only cuts the trace. The authors' code
    treats the step limit as terminal instead: ``bootstrap_truncation=False`` does the
    same, by reading ``("next", "done")`` as the terminal flag.
    """
    advantage = GAE(
        gamma=gamma,
        lmbda=lmbda,
        value_network=agent.get_value_operator(),
        average_gae=False,
        # vmap cannot carry the encoder's channels-last layout; two plain calls instead.
        deactivate_vmap=True,
    )
    if not bootstrap_truncation:
        advantage.set_keys(terminated="done")
    return advantage


#: What a minibatch needs; the rest of a rollout (next states, features) stays out of the
#: buffer.
TRAIN_KEYS = (MAP_KEY, AUX_KEY, "action", "action_log_prob", "advantage", "value_target")


class PPOUpdate:
    """One PPO update on a rollout: GAE once, then ``epochs`` passes over ``minibatches``
    shuffled minibatches, each one optimiser step with the gradient norm clipped.

    A minibatch holds flat transitions (``[B]``), or with ``sequences`` whole env sequences
    (``[B, time]``, for a recurrent loss); ``keys`` are what it keeps of the rollout.

    The rollout is ``[..., time]`` (any leading env shape); its size may change from call
    to call (a curriculum stage adds envs), the minibatch size follows it. Returns the mean
    of every loss output over the update, plus ``grad_norm``, as floats.

    The minibatches are drawn from ``generator`` (None: torch's global generator), and the
    update leaves torch's global generator as it found it: a compiled loss draws from it
    where the eager one does not, and the actions collected next draw from it too, so a
    run takes the same steps whether or not its loss is compiled.
    """

    def __init__(
        self,
        loss: PPODrACLoss,
        advantage: GAE,
        optimizer: torch.optim.Optimizer,
        *,
        epochs: int = 10,
        minibatches: int = 8,
        max_grad_norm: float = 0.5,
        generator: torch.Generator | None = None,
        keys: tuple[str, ...] = TRAIN_KEYS,
        sequences: bool = False,
    ):
        self.loss, self.advantage, self.optimizer = loss, advantage, optimizer
        self.generator, self.keys, self.sequences = generator, keys, sequences
        self.epochs, self.minibatches, self.max_grad_norm = epochs, minibatches, max_grad_norm
        self.parameters = [p for group in optimizer.param_groups for p in group["params"]]
        self.buffer: TensorDictReplayBuffer | None = None

    def _buffer_for(self, size: int) -> TensorDictReplayBuffer:
        if self.buffer is None or self.buffer.storage.max_size != size:
            self.buffer = TensorDictReplayBuffer(
                storage=LazyTensorStorage(size),
                sampler=SamplerWithoutReplacement(),
                batch_size=size // self.minibatches,
            )
            if self.generator is not None:
                self.buffer.set_rng(self.generator)
        self.buffer.empty()
        return self.buffer

    def __call__(self, rollout: TensorDictBase) -> dict[str, float]:
        if self.generator is None:
            return self._update(rollout)
        with torch.random.fork_rng(devices=_accelerators(rollout.device)):
            return self._update(rollout)

    def _update(self, rollout: TensorDictBase) -> dict[str, float]:
        with torch.no_grad():
            rollout = self.advantage(rollout)
        kept = rollout.select(*self.keys)
        items = kept.reshape(-1, kept.shape[-1]) if self.sequences else kept.reshape(-1)
        buffer = self._buffer_for(items.shape[0])
        buffer.extend(items)
        names, sums, steps = None, None, 0
        for _ in range(self.epochs):
            for batch in buffer:
                losses = self.loss(batch)
                self.optimizer.zero_grad(set_to_none=True)
                total_loss(losses).backward()
                grad_norm = nn.utils.clip_grad_norm_(self.parameters, self.max_grad_norm)
                self.optimizer.step()
                # Running sums of plain tensors: cheaper than a TensorDict per step.
                values = [value.detach() for value in losses.values()] + [grad_norm]
                if sums is None:
                    names, sums = [*losses.keys(), "grad_norm"], values
                else:
                    torch._foreach_add_(sums, values)
                steps += 1
        return {name: float(total) / steps for name, total in zip(names, sums)}


def _accelerators(device: torch.device | None) -> list[int]:
    """The CUDA devices whose generators :func:`torch.random.fork_rng` must keep too."""
    return [device.index or 0] if device is not None and device.type == "cuda" else []
