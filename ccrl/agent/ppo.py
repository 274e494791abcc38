"""PPO with the DrAC rotation term as a :class:`~ccrl.agent.learner.Learner`: the paper's
update rule and ccrl's default ``algorithm.learner``.

Its keys (``algorithm.learner.*``, :class:`PPOSettings`) are the loss's and the update's;
the network is :func:`ccrl.agent.models.make_agent`'s, acting through
:class:`~ccrl.agent.models.ActingPolicy`; the loss and the update are
:mod:`ccrl.agent.losses`' on TorchRL's ``ClipPPOLoss`` and ``GAE``, minimised by AdamW.

Example:
    >>> from ccrl.agent.learner import make_learner
    >>> from ccrl.agent.models import AUX_SIZE, MAP_SHAPE, NUM_ACTIONS
    >>> learner = make_learner(
    ...     {"_target_": "ccrl.agent.ppo.PPODrAC"},
    ...     model={}, optim={"lr": 3e-4, "eps": 1e-5, "weight_decay": 1e-3},
    ...     sizes={"map_shape": MAP_SHAPE, "aux_size": AUX_SIZE, "num_actions": NUM_ACTIONS})
    >>> type(learner.loss.ppo).__name__, learner.optimizer.defaults["lr"]
    ('ClipPPOLoss', 0.0003)
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform

from ccrl.agent.losses import PPODrACLoss, PPOUpdate, make_advantage
from ccrl.agent.models import ActingPolicy, make_agent
from ccrl.settings import bounded, described

log = logging.getLogger(__name__)


@dataclass
class PPOKeys:
    """The keys of every PPO learner here; the defaults are the paper's (docs/DESIGN.md)."""

    epochs: int = bounded(10, ge=1, help="PPO epochs over each rollout")
    minibatches: int = bounded(8, ge=1, help="Minibatches per epoch; must divide "
                                             "train.rollout_steps x env.num_envs_per_map")
    gamma: float = bounded(0.995, ge=0.0, le=1.0, help="Discount factor")
    lmbda: float = bounded(0.95, ge=0.0, le=1.0, help="GAE lambda")
    clip_epsilon: float = bounded(0.2, gt=0.0, help="PPO clip range of the probability "
                                                    "ratio")
    entropy_coeff: float = bounded(0.01, ge=0.0, help="Weight of the entropy bonus")
    critic_coeff: float = bounded(1.0, ge=0.0, help="Weight of 0.5 * MSE(value, target)")
    normalize_advantage: bool = described(True, "Normalise the advantages of each "
                                                "minibatch")
    max_grad_norm: float = bounded(0.5, gt=0.0, help="Gradient norm clip")
    bootstrap_truncation: bool = described(
        True, "Bootstrap the value at the step limit; false treats it as terminal, as "
              "the authors' code does")


@dataclass
class PPOSettings(PPOKeys):
    """The keys of :class:`PPODrAC`: PPO's and the DrAC term's."""

    drac_coeff: float = bounded(0.1, ge=0.0, help="Weight of the DrAC rotation term; 0 "
                                                  "turns it off")
    # Measured on a 2-core CPU (docs/PERFORMANCE.md, "Learner"): the compiled loss updates
    # about 1.2x faster idle and as fast under load, after a compile of some seconds
    # before the first update (again when a stage changes the minibatch size). auto
    # compiles where inductor can: on CUDA, and on the CPU with a C++ compiler.
    compile: str = described("auto", "torch.compile the loss after the encoder (heads, "
                                     "ClipPPOLoss, DrAC): true, false, or auto (on CUDA, "
                                     "and on the CPU when a C++ compiler is installed)")


def model_arguments(model: Mapping[str, Any]) -> dict:
    """The ``model.*`` keys that :func:`~ccrl.agent.models.make_agent` takes (an enum
    precision as its value); missing keys keep its defaults."""
    arguments = {key: model[key] for key in
                 ("map_encoder", "sensor_encoder", "channels", "hidden_size", "precision",
                  "grad_chunks")
                 if key in model}
    if "precision" in arguments:
        arguments["precision"] = getattr(arguments["precision"], "value",
                                         arguments["precision"])
    return arguments


def check_minibatches(minibatches: int, samples: int, what: str) -> None:
    """ValueError (one line) where ``minibatches`` does not divide the ``samples`` (the
    ``what``: transitions, a team's steps) of a rollout per map."""
    if samples % minibatches:
        raise ValueError(
            f"minibatches ({minibatches}) must divide the {what} of a rollout per map "
            f"(train.rollout_steps x env.num_envs_per_map = {samples})")


def loss_coefficients(settings: PPOKeys) -> dict:
    """The clipped-PPO loss's keyword arguments of :class:`PPOKeys` (every PPO learner's)."""
    return {"clip_epsilon": settings.clip_epsilon, "entropy_coeff": settings.entropy_coeff,
            "critic_coeff": settings.critic_coeff,
            "normalize_advantage": settings.normalize_advantage}


def _compile_setting(value: Any) -> bool | str | None:
    """``compile`` as True, False or "auto" (a config gives a bool or a string); None if it
    is none of them."""
    text = str(value).lower()
    return {"true": True, "false": False, "auto": "auto"}.get(text)


def compiles(setting: Any, device: str | torch.device) -> bool:
    """Whether the loss is compiled: ``compile`` true, or auto on a CUDA device or on a
    CPU with a C++ compiler (inductor's CPU code needs one; without it a compile would
    fail and run eagerly after a wasted attempt)."""
    chosen = _compile_setting(setting)
    if chosen == "auto":
        kind = torch.device(device).type
        return kind == "cuda" or (kind == "cpu" and _has_cxx_compiler())
    return bool(chosen)


def _has_cxx_compiler() -> bool:
    return any(shutil.which(name) for name in ("c++", "g++", "clang++"))


class PPODrAC:
    """Clipped PPO plus DrAC on the paper's actor-critic: GAE once per rollout, then
    ``epochs`` passes of ``minibatches`` shuffled minibatches (:class:`PPOUpdate`)."""

    Settings = PPOSettings
    #: One robot (env.num_robots=1); teams train with ccrl.agent.mappo.
    teams = False

    def __init__(self, agent, settings: PPOSettings, *, optim: Mapping[str, Any],
                 device: str | torch.device = "cpu", seed: int = 0):
        self.agent, self.optim = agent, dict(optim)
        # The update's own draws (minibatches, DrAC rotations): nothing else moves them.
        self.generator = torch.Generator().manual_seed(seed)
        self.loss = PPODrACLoss(agent, **loss_coefficients(settings),
                                drac_coeff=settings.drac_coeff, generator=self.generator)
        self.compiles = compiles(settings.compile, device)
        if self.compiles:
            # Where compiling fails (no C++ compiler, say) run eagerly rather than stop.
            torch._dynamo.config.suppress_errors = True
            self.loss.heads_loss = torch.compile(self.loss.heads_loss)
        self.optimizer = torch.optim.AdamW(
            agent.parameters(), lr=optim["lr"], eps=optim["eps"],
            weight_decay=optim["weight_decay"],
            # One kernel for all parameters instead of one small op per tensor.
            fused=torch.device(device).type in ("cpu", "cuda"),
        )
        self.ppo_update = PPOUpdate(
            self.loss,
            make_advantage(agent, gamma=settings.gamma, lmbda=settings.lmbda,
                           bootstrap_truncation=settings.bootstrap_truncation),
            self.optimizer,
            epochs=settings.epochs,
            minibatches=settings.minibatches,
            max_grad_norm=settings.max_grad_norm,
            generator=self.generator,
        )

    @classmethod
    def make_agent(cls, settings: PPOSettings, model: Mapping[str, Any],
                   sizes: Mapping[str, Any]):
        return make_agent(**model_arguments(model), **sizes)

    @classmethod
    def acting_policy(cls, agent) -> ActingPolicy:
        return ActingPolicy(agent)

    @classmethod
    def env_transforms(cls, agent) -> list[Transform]:
        return []

    @classmethod
    def check(cls, settings: PPOSettings, *, rollout_steps: int, copies: int) -> None:
        if _compile_setting(settings.compile) is None:
            raise ValueError(f"compile must be true, false or auto, got {settings.compile!r}")
        check_minibatches(settings.minibatches, rollout_steps * copies, "transitions")

    def update(self, rollout: TensorDictBase) -> dict[str, float]:
        return self.ppo_update(rollout)

    @property
    def parameters(self) -> list[torch.Tensor]:
        return self.ppo_update.parameters

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(),
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        if "generator" in state:  # a checkpoint from before the update had its own
            self.generator.set_state(state["generator"])
        # The saved state brings back the old hyperparameters: the config's win.
        for group in self.optimizer.param_groups:
            for key in ("lr", "eps", "weight_decay"):
                if group[key] != self.optim[key]:
                    log.info("resume: optim.%s is %s now (%s in the checkpoint)", key,
                             self.optim[key], group[key])
                    group[key] = self.optim[key]
