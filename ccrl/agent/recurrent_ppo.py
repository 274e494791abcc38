"""Recurrent PPO as a :class:`~ccrl.agent.learner.Learner`: the paper's encoder, then a GRU
or an LSTM, then the actor and critic heads, trained on whole env sequences.

``algorithm/learner=recurrent_ppo`` selects it; its keys (``algorithm.learner.*``,
:class:`RecurrentPPOSettings`) are PPO's plus the recurrent cell's. The network::

    map_obs, aux_obs -> the paper's encoder (ccrl.agent.models.make_agent's) -> "embedding"
    embedding, recurrent state -> GRU or LSTM (hidden_size) -> "features"
    features -> actor linear -> logits (categorical), critic linear -> state value

The cell is TorchRL's :class:`~torchrl.modules.GRUModule` / :class:`~torchrl.modules.LSTMModule`.
While acting it takes one step at a time: its state lives in the env's tensordict
(``recurrent_state``, or ``recurrent_state_h`` and ``recurrent_state_c`` for the LSTM,
``[*B, 1, hidden_size]``), put there by the cell's primer and zeroed where ``is_init``
(TorchRL's ``InitTracker``) marks an episode's first step; :meth:`RecurrentPPO.env_transforms`
gives both, fresh for each env, so the state follows the env's batch whatever a
curriculum stage's number of copies. The update runs the cell in recurrent mode
(``set_recurrent_mode``) over each env's ``train.rollout_steps`` steps: it starts from the
state stored at the sequence's first step (what the acting policy had), restarts at every
``is_init`` inside it from the state stored there (the primer's zeros), and backpropagates
through the whole sequence. Minibatches
are whole env sequences: ``minibatches`` must divide the sequences of a rollout, which it
does at every stage when it divides ``env.num_envs_per_map`` (:meth:`RecurrentPPO.check`).

There is no DrAC term: rotating the observations would need the memory rerun on the
rotated sequences, which nothing here does.

Example:
    >>> from ccrl.agent.learner import make_learner
    >>> from ccrl.agent.models import AUX_SIZE, MAP_SHAPE, NUM_ACTIONS
    >>> learner = make_learner(
    ...     {"_target_": "ccrl.agent.recurrent_ppo.RecurrentPPO", "cell": "lstm"},
    ...     model={}, optim={"lr": 3e-4, "eps": 1e-5, "weight_decay": 1e-3},
    ...     sizes={"map_shape": MAP_SHAPE, "aux_size": AUX_SIZE, "num_actions": NUM_ACTIONS})
    >>> [type(t).__name__ for t in learner.env_transforms(learner.agent)]
    ['InitTracker', 'TensorDictPrimer']
    >>> learner.state_keys
    ['recurrent_state_h', 'recurrent_state_c']
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.envs import InitTracker, Transform
from torchrl.modules import (
    ActorValueOperator,
    GRUModule,
    LSTMModule,
    ProbabilisticActor,
    ValueOperator,
    set_recurrent_mode,
)

from ccrl.agent.losses import PPODrACLoss, PPOUpdate, make_advantage
from ccrl.agent.models import AUX_KEY, FEATURES_KEY, MAP_KEY, make_agent, orthogonal_init
from ccrl.agent.ppo import PPODrAC, PPOKeys, loss_coefficients, model_arguments
from ccrl.settings import bounded, described

#: The encoder's output, the cell's input.
EMBEDDING_KEY = "embedding"
#: What TorchRL's InitTracker writes: true at an episode's first step.
IS_INIT_KEY = "is_init"


class Cell(Enum):
    """The recurrent cell: ``gru`` (one state tensor) or ``lstm`` (two)."""

    gru = "gru"
    lstm = "lstm"


CELLS = {Cell.gru: GRUModule, Cell.lstm: LSTMModule}


@dataclass
class RecurrentPPOSettings(PPOKeys):
    """The keys of :class:`RecurrentPPO`: PPO's, minibatches counted in env sequences, and
    the recurrent cell's."""

    minibatches: int = bounded(4, ge=1, help="Minibatches per epoch, each of whole env "
                                             "sequences; must divide env.num_envs_per_map")
    hidden_size: int = bounded(64, ge=1, help="Width of the recurrent cell's state")
    cell: Cell = described(Cell.gru, "Recurrent cell: gru or lstm")


def make_recurrent_agent(settings: RecurrentPPOSettings, model: Mapping[str, Any],
                         sizes: Mapping[str, Any]) -> ActorValueOperator:
    """The actor-critic of the module docstring: ``agent.module[0]`` the encoder and the
    cell, then the policy head (``logits``, ``action``, ``action_log_prob``) and the value
    head (``state_value``, ``[*B, 1]``). Initialised as :func:`~ccrl.agent.models.make_agent`
    does (orthogonal, gain 0.01 for the actor, 1.0 for the critic); the cell keeps torch's
    initialisation."""
    # The paper's encoder exactly as the feed-forward agent builds it (model.* keys,
    # precision, initialisation); that agent's heads, sized for the encoder, are dropped.
    encoder = make_agent(**model_arguments(model), **sizes).module[0].module
    cell = CELLS[settings.cell](input_size=encoder.out_features,
                                hidden_size=settings.hidden_size,
                                in_key=EMBEDDING_KEY, out_key=FEATURES_KEY)
    actor = nn.Linear(settings.hidden_size, sizes["num_actions"])
    critic = nn.Linear(settings.hidden_size, 1)
    orthogonal_init(actor, 0.01)
    orthogonal_init(critic, 1.0)
    memory = TensorDictSequential(
        TensorDictModule(encoder, in_keys=[MAP_KEY, AUX_KEY], out_keys=[EMBEDDING_KEY]), cell)
    policy_head = ProbabilisticActor(
        TensorDictModule(actor, in_keys=[FEATURES_KEY], out_keys=["logits"]),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )
    return ActorValueOperator(memory, policy_head, ValueOperator(critic, in_keys=[FEATURES_KEY]))


def recurrent_cell(agent: ActorValueOperator) -> GRUModule | LSTMModule:
    """The GRU or LSTM module of a :func:`make_recurrent_agent` network."""
    return agent.module[0][1]


class SequenceLoss(PPODrACLoss):
    """Clipped PPO on ``[sequences, time]`` minibatches: the encoder and the cell run in
    recurrent mode over each sequence, then the heads and the losses of
    :class:`~ccrl.agent.losses.PPODrACLoss` (DrAC off) take the steps as flat transitions,
    so every statistic is a mean over all of them."""

    def __init__(self, agent: ActorValueOperator, **coefficients):
        super().__init__(agent, drac_coeff=0.0, **coefficients)

    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        features = self.features(batch)
        return self.heads_loss(batch.reshape(-1), features.reshape(batch.numel(), -1))

    def features(self, batch: TensorDictBase) -> torch.Tensor:
        """The cell's output over the sequences, ``[sequences, time, hidden_size]``."""
        with set_recurrent_mode(True):
            return self.encoder(batch.copy()).get(FEATURES_KEY)


class RecurrentPPO:
    """Clipped PPO with a recurrent actor-critic: GAE once per rollout, then ``epochs``
    passes of ``minibatches`` shuffled minibatches of whole env sequences, each one AdamW
    step with the gradient norm clipped. The first update compiles nothing."""

    Settings = RecurrentPPOSettings
    #: One robot (env.num_robots=1); teams train with ccrl.agent.mappo.
    teams = False
    compiles = False

    def __init__(self, agent: ActorValueOperator, settings: RecurrentPPOSettings, *,
                 optim: Mapping[str, Any], device: str | torch.device = "cpu", seed: int = 0):
        self.agent, self.optim = agent, dict(optim)
        self.epochs, self.minibatches = settings.epochs, settings.minibatches
        # The update's own draws (the minibatches' sequences): nothing else moves them.
        self.generator = torch.Generator().manual_seed(seed)
        self.loss = SequenceLoss(agent, **loss_coefficients(settings))
        # GAE in recurrent mode, as PPO + DrAC builds it (unshifted): TorchRL calls the value
        # network once on the steps and once on their "next" steps, each a [..., time]
        # sequence. The steps' pass starts from the stored state and restarts from the
        # primer's zeros at each is_init; the next steps' pass gets the root's is_init ORed
        # into its own, so each episode's run of next steps starts from the stored
        # ("next", state). Both thus give the acting policy's values step for step
        # (tests/test_recurrent_ppo.py), the true final state's at a truncation included.
        self.advantage = make_advantage(agent, gamma=settings.gamma, lmbda=settings.lmbda,
                                        bootstrap_truncation=settings.bootstrap_truncation)
        self.optimizer = torch.optim.AdamW(
            agent.parameters(), lr=optim["lr"], eps=optim["eps"],
            weight_decay=optim["weight_decay"],
            fused=torch.device(device).type in ("cpu", "cuda"),
        )
        self.state_keys = [key for key in recurrent_cell(agent).in_keys[1:]
                           if key != IS_INIT_KEY]
        self.ppo_update = PPOUpdate(
            self.loss, self.advantage, self.optimizer, epochs=settings.epochs,
            minibatches=settings.minibatches, max_grad_norm=settings.max_grad_norm,
            generator=self.generator, sequences=True,
            keys=(MAP_KEY, AUX_KEY, IS_INIT_KEY, *self.state_keys, "action",
                  "action_log_prob", "advantage", "value_target"))

    @classmethod
    def make_agent(cls, settings: RecurrentPPOSettings, model: Mapping[str, Any],
                   sizes: Mapping[str, Any]) -> ActorValueOperator:
        return make_recurrent_agent(settings, model, sizes)

    @classmethod
    def acting_policy(cls, agent: ActorValueOperator) -> TensorDictModuleBase:
        """Encoder, one step of the cell and the actor head: writes ``action``,
        ``action_log_prob`` and the next recurrent state (plus ``embedding``,
        ``features`` and ``logits``); samples under ``ExplorationType.RANDOM``, takes the
        most likely action under ``DETERMINISTIC`` (the categorical's mode)."""
        return agent.get_policy_operator()

    @classmethod
    def env_transforms(cls, agent: ActorValueOperator) -> list[Transform]:
        return [InitTracker(), recurrent_cell(agent).make_tensordict_primer()]

    @classmethod
    def check(cls, settings: RecurrentPPOSettings, *, rollout_steps: int, copies: int
              ) -> None:
        # A stage trains k levels x copies or one level x k * copies: k * copies sequences.
        if copies % settings.minibatches:
            raise ValueError(
                f"minibatches ({settings.minibatches}) must divide the env copies of a level "
                f"(env.num_envs_per_map = {copies}): a minibatch holds whole env sequences")

    def update(self, rollout: TensorDictBase) -> dict[str, float]:
        """One update from a ``[levels, copies, time]`` rollout (any leading env shape),
        minibatches of whole env sequences (:class:`~ccrl.agent.losses.PPOUpdate`); the
        mean of every loss output over its minibatches, plus ``grad_norm``."""
        with set_recurrent_mode(True):
            return self.ppo_update(rollout)

    @property
    def parameters(self) -> list[torch.Tensor]:
        return self.ppo_update.parameters

    # The optimiser's and the generator's states; on resume the config's lr, eps and
    # weight_decay win, as for PPO + DrAC.
    state_dict = PPODrAC.state_dict
    load_state_dict = PPODrAC.load_state_dict
