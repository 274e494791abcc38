"""PPO for a team of robots as :class:`~ccrl.agent.learner.Learner` s: MAPPO (a centralised
critic) and IPPO (each robot's own critic), every part shared over the robots.

``algorithm/learner=mappo`` or ``algorithm/learner=ippo`` selects one for a team
(``env.num_robots`` >= 2); their keys (``algorithm.learner.*``, :class:`TeamPPOSettings`) are
PPO's (:class:`~ccrl.agent.ppo.PPOKeys`). The network, one set of weights for every robot::

    ("agents", "map_obs"), ("agents", "aux_obs")  [N, R, ...]
        -> the paper's encoder, per robot (make_agent's)    -> ("agents", "features")
    features -> actor: one linear layer per robot           -> ("agents", "logits")
    features -> critic: MAPPO: each robot's value from all the robots' features
                (MultiAgentMLP, centralized=True); IPPO: from its own (centralized=False)
                                                            -> ("agents", "state_value")

The acting policy writes ``("agents", "action")`` and ``("agents", "action_log_prob")``
``[N, R]``: it samples under ``ExplorationType.RANDOM`` and takes the most likely action
under ``DETERMINISTIC``. The update is TorchRL's ``ClipPPOLoss`` with its keys set to the
``"agents"`` group, and ``GAE`` per robot on ``("next", "agents", "reward")`` after the
team's ``done`` / ``terminated`` (``[N, 1]`` at the root) are expanded to every robot
(``[N, R, 1]``), as TorchRL's MAPPO example does. A minibatch holds whole team steps (every
robot of a transition, which the centralised critic needs), drawn from the learner's own
generator (:class:`~ccrl.agent.losses.PPOUpdate`). With ``share_params`` the centralised
critic gives every robot the same value: under ``env.robot_reward=team`` every robot's
return is the same too. With ``drac_coeff`` > 0 (the default, as PPO + DrAC's) the loss
adds the DrAC rotation term over the team (:class:`TeamPPOLoss`); nothing is compiled.

Example:
    >>> from ccrl.agent.learner import make_learner
    >>> from ccrl.agent.models import AUX_SIZE, MAP_SHAPE, NUM_ACTIONS
    >>> learner = make_learner(
    ...     {"_target_": "ccrl.agent.mappo.MAPPO"},
    ...     model={}, optim={"lr": 3e-4, "eps": 1e-5, "weight_decay": 1e-3},
    ...     sizes={"map_shape": MAP_SHAPE, "aux_size": AUX_SIZE, "num_actions": NUM_ACTIONS,
    ...            "num_robots": 2})
    >>> critic = learner.agent.get_value_head().module
    >>> type(critic).__name__, critic.centralized, critic.n_agents
    ('MultiAgentMLP', True, 2)
    >>> learner.loss.ppo.tensor_keys.action
    ('agents', 'action')
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.envs import Transform
from torchrl.modules import ActorValueOperator, MultiAgentMLP, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss

from ccrl.agent.losses import PPOUpdate, make_advantage
from ccrl.agent.models import AUX_KEY, FEATURES_KEY, MAP_KEY, make_agent
from ccrl.agent.ppo import (
    PPODrAC,
    PPOKeys,
    check_minibatches,
    loss_coefficients,
    model_arguments,
)
from ccrl.env.simulator import AGENTS
from ccrl.settings import bounded

#: ClipPPOLoss's and GAE's keys, set to the robots' entries.
TEAM_KEYS = {
    "action": (AGENTS, "action"),
    "sample_log_prob": (AGENTS, "action_log_prob"),
    "value": (AGENTS, "state_value"),
    "advantage": (AGENTS, "advantage"),
    "value_target": (AGENTS, "value_target"),
    "reward": (AGENTS, "reward"),
    "done": (AGENTS, "done"),
    "terminated": (AGENTS, "terminated"),
}
#: What a minibatch needs of a rollout.
TRAIN_KEYS = ((AGENTS, MAP_KEY), (AGENTS, AUX_KEY), TEAM_KEYS["action"],
              TEAM_KEYS["sample_log_prob"], TEAM_KEYS["advantage"], TEAM_KEYS["value_target"])


@dataclass
class TeamPPOSettings(PPOKeys):
    """The keys of :class:`MAPPO` and :class:`IPPO`: PPO's; ``minibatches`` split a
    rollout's team steps (every robot of a step in one minibatch)."""

    minibatches: int = bounded(8, ge=1, help="Minibatches of team steps per epoch; must "
                                             "divide train.rollout_steps x "
                                             "env.num_envs_per_map")
    drac_coeff: float = bounded(0.1, ge=0.0, help="Weight of the DrAC rotation term (every "
                                                  "robot's state turned by one k); 0 turns "
                                                  "it off")


def make_team_agent(model: Mapping[str, Any], sizes: Mapping[str, Any], *,
                    centralized: bool) -> ActorValueOperator:
    """The actor-critic of the module docstring for teams of ``sizes["num_robots"]``:
    ``agent.module[0]`` the encoder, then the policy head (``("agents", "logits")``,
    ``("agents", "action")``, ``("agents", "action_log_prob")``) and the value head
    (``("agents", "state_value")``, ``[*B, R, 1]``). Initialised as
    :func:`~ccrl.agent.models.make_agent` does (orthogonal, gain 0.01 for the actor, 1.0
    for the critic, zero biases)."""
    num_robots = sizes["num_robots"]
    one_robot = {key: value for key, value in sizes.items() if key != "num_robots"}
    # The paper's encoder exactly as the one-robot agent builds it (model.* keys,
    # precision, initialisation); that agent's heads are dropped.
    encoder = make_agent(**model_arguments(model), **one_robot).module[0].module
    # depth 0: one linear layer, as the paper's heads.
    actor = MultiAgentMLP(encoder.out_features, sizes["num_actions"], num_robots,
                          centralized=False, share_params=True, depth=0)
    critic = MultiAgentMLP(encoder.out_features, 1, num_robots, centralized=centralized,
                           share_params=True, depth=0)
    _orthogonal_params(actor, 0.01)
    _orthogonal_params(critic, 1.0)
    common = TensorDictModule(encoder, in_keys=[(AGENTS, MAP_KEY), (AGENTS, AUX_KEY)],
                              out_keys=[(AGENTS, FEATURES_KEY)])
    policy_head = ProbabilisticActor(
        TensorDictModule(actor, in_keys=[(AGENTS, FEATURES_KEY)], out_keys=[(AGENTS, "logits")]),
        in_keys={"logits": (AGENTS, "logits")},
        out_keys=[TEAM_KEYS["action"]],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=TEAM_KEYS["sample_log_prob"],
    )
    value_head = ValueOperator(critic, in_keys=[(AGENTS, FEATURES_KEY)],
                               out_keys=[TEAM_KEYS["value"]])
    return ActorValueOperator(common, policy_head, value_head)


def _orthogonal_params(net: MultiAgentMLP, gain: float) -> None:
    """Orthogonal weights with ``gain`` and zero biases in a shared-parameter
    :class:`~torchrl.modules.MultiAgentMLP` (its layers' tensors live in ``net.params``)."""
    with torch.no_grad():
        for key, value in net.params.items(include_nested=True, leaves_only=True):
            if key[-1] == "weight":
                nn.init.orthogonal_(value, gain)
            elif key[-1] == "bias":
                value.zero_()


def expand_team_done(rollout: TensorDictBase) -> TensorDictBase:
    """``rollout`` with the team's ``("next", "done")`` and ``("next", "terminated")``
    (``[..., 1]``) copied to every robot as ``("next", "agents", KEY)`` (``[..., R, 1]``),
    where GAE per robot reads them."""
    shape = rollout.get(("next", *TEAM_KEYS["reward"])).shape
    for key in ("done", "terminated"):
        rollout.set(("next", AGENTS, key), rollout.get(("next", key)).unsqueeze(-1).expand(shape))
    return rollout


class TeamAdvantage(nn.Module):
    """TorchRL's ``GAE`` per robot (:func:`~ccrl.agent.losses.make_advantage` with the
    team keys) on a rollout whose team ``done`` is first expanded to the robots."""

    def __init__(self, agent: ActorValueOperator, *, gamma: float, lmbda: float,
                 bootstrap_truncation: bool):
        super().__init__()
        self.gae = make_advantage(agent, gamma=gamma, lmbda=lmbda)
        self.gae.set_keys(**{key: TEAM_KEYS[key] for key in (
            "advantage", "value_target", "value", "reward", "done", "terminated")})
        if not bootstrap_truncation:
            self.gae.set_keys(terminated=TEAM_KEYS["done"])

    def forward(self, rollout: TensorDictBase) -> TensorDictBase:
        return self.gae(expand_team_done(rollout))


class TeamPPOLoss(nn.Module):
    """``ClipPPOLoss`` on the team keys: the encoder runs once on a ``[B]`` minibatch of
    team steps, the heads and the losses take the robots' features ``[B, R, F]``. Every
    statistic is a mean over the minibatch's robot steps (a per-robot diagnostic, the mean
    over the robots).

    With ``drac_coeff`` > 0 it adds one robot's DrAC term (:class:`~ccrl.agent.losses.
    PPODrACLoss`) over the team: every robot's state turned by one ``k`` drawn from
    ``generator`` per minibatch (the whole team's, so that a centralised critic sees a
    turned team), the KL of each robot's clean policy to its turned one and half the
    squared gap of their values, averaged over the robot steps."""

    def __init__(self, agent: ActorValueOperator, *, clip_epsilon: float,
                 entropy_coeff: float, critic_coeff: float, normalize_advantage: bool,
                 drac_coeff: float = 0.0, generator: torch.Generator | None = None):
        super().__init__()
        self.encoder = agent.module[0]
        self.policy_head, self.value_head = agent.get_policy_head(), agent.get_value_head()
        self.drac_coeff, self.generator = drac_coeff, generator
        self.ppo = ClipPPOLoss(
            agent.get_policy_head(), agent.get_value_head(),
            clip_epsilon=clip_epsilon, entropy_coeff=entropy_coeff,
            # TorchRL's "l2" is the plain squared error; the paper's value loss is half of it.
            critic_coeff=0.5 * critic_coeff, loss_critic_type="l2",
            normalize_advantage=normalize_advantage, functional=False,
            # Each robot's advantages standardised over the minibatch, as TorchRL advises
            # for multi-agent losses.
            normalize_advantage_exclude_dims=(-2,),
        )
        self.ppo.set_keys(**{key: TEAM_KEYS[key] for key in (
            "action", "sample_log_prob", "value", "advantage", "value_target", "reward",
            "done", "terminated")})

    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        if not self.drac_coeff:
            losses = self.ppo(self.encoder(batch.copy()))
        else:
            clean, turned = self._features_with_rotation(batch)
            losses = self.ppo(batch.copy().set((AGENTS, FEATURES_KEY), clean))
        # ClipPPOLoss gives some diagnostics per robot (explained_variance, ESS): their
        # means, so that every entry is one number.
        losses = losses.apply(lambda value: value.mean() if value.ndim else value)
        if self.drac_coeff:
            losses.set("loss_drac", self.drac_coeff * self._drac(clean, turned))
        return losses

    def _features_with_rotation(self, batch: TensorDictBase):
        """Every robot's features ``[B, R, F]``, clean and turned by one random k, from one
        encoder call on the flattened robot steps."""
        maps, aux = batch.get((AGENTS, MAP_KEY)), batch.get((AGENTS, AUX_KEY))
        steps = maps.shape[:-3]
        k = int(torch.randint(1, 4, (), generator=self.generator))
        features = self.encoder.module.forward_with_rotation(
            maps.reshape(-1, *maps.shape[-3:]), aux.reshape(-1, aux.shape[-1]), k)
        clean, turned = features.unflatten(0, (2, *steps)).unbind(0)
        return clean, turned

    def _drac(self, clean: torch.Tensor, turned: torch.Tensor) -> torch.Tensor:
        both = torch.cat([clean, turned])
        heads = TensorDict({AGENTS: TensorDict({FEATURES_KEY: both}, batch_size=both.shape[:2])},
                           batch_size=both.shape[:1])
        # torch's Categorical keeps its logits normalised: they are the log-probabilities.
        log_probs = self.policy_head.get_dist(heads).logits
        values = self.value_head(heads).get(TEAM_KEYS["value"])
        size = clean.shape[0]
        target, rotated = log_probs[:size].detach(), log_probs[size:]
        kl = (target.exp() * (target - rotated)).sum(-1).mean()
        value_gap = 0.5 * (values[:size].detach() - values[size:]).pow(2).mean()
        return kl + value_gap


class MAPPO:
    """Clipped PPO for a team, the critic centralised: GAE per robot once per rollout, then
    ``epochs`` passes of ``minibatches`` shuffled minibatches of team steps, each one AdamW
    step with the gradient norm clipped."""

    Settings = TeamPPOSettings
    #: It trains teams (env.num_robots >= 2), not one robot.
    teams = True
    compiles = False
    #: Every robot's value from all the robots' features.
    centralized_critic = True

    def __init__(self, agent: ActorValueOperator, settings: TeamPPOSettings, *,
                 optim: Mapping[str, Any], device: str | torch.device = "cpu", seed: int = 0):
        self.agent, self.optim = agent, dict(optim)
        # The update's own draws (the minibatches, DrAC's turns): nothing else moves them.
        self.generator = torch.Generator().manual_seed(seed)
        self.loss = TeamPPOLoss(agent, **loss_coefficients(settings),
                                drac_coeff=settings.drac_coeff, generator=self.generator)
        self.advantage = TeamAdvantage(agent, gamma=settings.gamma, lmbda=settings.lmbda,
                                       bootstrap_truncation=settings.bootstrap_truncation)
        self.optimizer = torch.optim.AdamW(
            agent.parameters(), lr=optim["lr"], eps=optim["eps"],
            weight_decay=optim["weight_decay"],
            fused=torch.device(device).type in ("cpu", "cuda"),
        )
        self.ppo_update = PPOUpdate(
            self.loss, self.advantage, self.optimizer, epochs=settings.epochs,
            minibatches=settings.minibatches, max_grad_norm=settings.max_grad_norm,
            generator=self.generator, keys=TRAIN_KEYS)

    @classmethod
    def make_agent(cls, settings: TeamPPOSettings, model: Mapping[str, Any],
                   sizes: Mapping[str, Any]) -> ActorValueOperator:
        if sizes.get("num_robots", 1) < 2:
            raise ValueError(f"{cls.__name__} needs a team's sizes (num_robots >= 2), got "
                             f"{dict(sizes)}")
        return make_team_agent(model, sizes, centralized=cls.centralized_critic)

    @classmethod
    def acting_policy(cls, agent: ActorValueOperator) -> TensorDictModuleBase:
        """Encoder and actor head: writes ``("agents", "action")`` and
        ``("agents", "action_log_prob")`` (plus the features and logits)."""
        return agent.get_policy_operator()

    @classmethod
    def env_transforms(cls, agent: ActorValueOperator) -> list[Transform]:
        return []

    @classmethod
    def check(cls, settings: TeamPPOSettings, *, rollout_steps: int, copies: int) -> None:
        check_minibatches(settings.minibatches, rollout_steps * copies, "team steps")

    def update(self, rollout: TensorDictBase) -> dict[str, float]:
        """One update from a ``[..., time]`` rollout of team steps; the mean of every loss
        output over its minibatches, plus ``grad_norm``."""
        return self.ppo_update(rollout)

    @property
    def parameters(self) -> list[torch.Tensor]:
        return self.ppo_update.parameters

    # The optimiser's and the generator's states; on resume the config's lr, eps and
    # weight_decay win, as for PPO + DrAC.
    state_dict = PPODrAC.state_dict
    load_state_dict = PPODrAC.load_state_dict


class IPPO(MAPPO):
    """:class:`MAPPO` with each robot's own critic: its value from its own features only
    (the weights still shared over the robots)."""

    centralized_critic = False

