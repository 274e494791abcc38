"""The learner seam: what training, evaluation and the benchmarks ask of an update rule.

A learner is a class named by the config node ``algorithm.learner`` (``{_target_: a
Learner class, **its keys}``), the way ``algorithm.schedule`` names a curriculum. It
declares its keys as a dataclass (:attr:`Learner.Settings`, fields made with
:func:`ccrl.settings.bounded` / :func:`~ccrl.settings.described`), builds its network,
says how that network acts in an env, and updates it from rollouts. Training
(:mod:`ccrl.training.loop`), evaluation (:mod:`ccrl.experiments.evaluate`) and the
benchmarks build it only through :func:`learner_class`, :func:`make_learner` and
:func:`make_acting`, so a learner of one's own is one module::

    ccrl-train algorithm.learner._target_=my_module.MyLearner algorithm.learner.my_key=3

PPO with DrAC (:class:`ccrl.agent.ppo.PPODrAC`) is the default.

Example:
    >>> node = learner_node({"_target_": "ccrl.agent.ppo.PPODrAC", "epochs": 4})
    >>> node["epochs"], node["minibatches"]
    (4, 8)
    >>> learner_node({"_target_": "ccrl.agent.ppo.PPODrAC", "epoch": 4})
    Traceback (most recent call last):
    ...
    ccrl.settings.ConfigError: algorithm.learner.epoch: not a key of ccrl.agent.ppo.PPODrAC (its keys: epochs, minibatches, gamma, lmbda, clip_epsilon, entropy_coeff, critic_coeff, normalize_advantage, max_grad_norm, bootstrap_truncation, drac_coeff, compile)
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Mapping
from typing import Any, ClassVar, Protocol

import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv

from ccrl.settings import ConfigError, check_bounds

#: The config key of the learner node, for messages.
KEY = "algorithm.learner"
#: The default learner.
DEFAULT_TARGET = "ccrl.agent.ppo.PPODrAC"


class Learner(Protocol):
    """An update rule and the network it trains.

    Built as ``cls(agent, settings, optim=..., device=..., seed=...)`` from the network of
    :meth:`make_agent`; ``optim`` holds the ``optim.*`` keys (``lr``, ``eps``,
    ``weight_decay``); ``seed`` seeds the learner's own random draws (minibatches, data
    augmentation), which the update takes from its own generator and checkpoints in
    :meth:`state_dict`, leaving torch's global one to the acting policy. The training loop collects with :meth:`acting_policy` of
    :attr:`agent` in envs wrapped with :meth:`env_transforms`, calls :meth:`update` once per
    rollout, and checkpoints :attr:`agent`'s weights beside :meth:`state_dict`.
    """

    #: The dataclass of the learner's keys (``algorithm.learner.*``).
    Settings: ClassVar[type]
    #: The network being trained (an ``nn.Module``; its ``state_dict`` is the checkpoint's
    #: ``"agent"``).
    agent: torch.nn.Module
    #: Whether the first update compiles (the loop announces it, or it would look hung).
    compiles: bool
    #: Whether it trains teams (``env.num_robots`` >= 2, the robots' entries under
    #: ``"agents"``) rather than one robot; a class without it trains one robot
    #: (:func:`check_team_size`).
    teams: ClassVar[bool]

    @classmethod
    def make_agent(cls, settings: Any, model: Mapping[str, Any], sizes: Mapping[str, Any]
                   ) -> torch.nn.Module:
        """The network, from the ``model.*`` keys and the env's sizes
        (:func:`ccrl.agent.models.sizes_from_specs`)."""

    @classmethod
    def acting_policy(cls, agent: torch.nn.Module) -> TensorDictModuleBase:
        """The module that acts in collection and evaluation: writes ``action`` (and
        whatever :meth:`update` reads of the acting, e.g. ``action_log_prob``); samples
        under ``ExplorationType.RANDOM``, takes the most likely action under
        ``DETERMINISTIC``."""

    @classmethod
    def env_transforms(cls, agent: torch.nn.Module) -> list[Transform]:
        """Fresh transforms that every env the policy acts in needs (a recurrent policy's
        state primer, say); most learners need none."""

    @classmethod
    def check(cls, settings: Any, *, rollout_steps: int, copies: int) -> None:
        """ValueError (one line, naming the key without its prefix) where the settings
        cannot run on rollouts of ``rollout_steps`` steps of ``copies`` env copies per
        level."""

    def update(self, rollout: TensorDictBase) -> dict[str, float]:
        """One update from a ``[..., time]`` rollout; its statistics (losses, gradient
        norm) as floats."""

    @property
    def parameters(self) -> list[torch.Tensor]:
        """The tensors the update changes (checked for NaN when an update fails)."""

    def state_dict(self) -> dict:
        """What besides the agent's weights a resumed run needs (the optimiser's state)."""

    def load_state_dict(self, state: dict) -> None: ...


#: What a class must define to be a :class:`Learner` (besides ``Settings``).
_METHODS = ("make_agent", "acting_policy", "env_transforms", "check", "update", "state_dict",
            "load_state_dict")


def learner_class(target: str) -> type:
    """The learner class an import path names; :class:`ConfigError` naming the key if it
    cannot be imported or is no :class:`Learner`."""
    module_name, _, attribute = target.replace(":", ".").rpartition(".")
    try:
        found = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError, ValueError) as error:
        raise ConfigError(f"{KEY}._target_: cannot import {target!r} "
                          f"({str(error).splitlines()[0]})") from None
    if not isinstance(found, type) or not dataclasses.is_dataclass(
            getattr(found, "Settings", None)) or not all(hasattr(found, name)
                                                          for name in _METHODS):
        raise ConfigError(f"{KEY}._target_: {target} is not a learner (a class with a "
                          "Settings dataclass, make_agent, acting_policy, env_transforms, "
                          "check, update, state_dict and load_state_dict: ccrl.agent.learner)")
    return found


#: Learners that train teams, for the message that sends a team to one.
TEAM_LEARNERS = "algorithm/learner=mappo or algorithm/learner=ippo"


def check_team_size(cls: type, num_robots: int) -> None:
    """ValueError (one line, naming ``env.num_robots`` and ``algorithm.learner``) unless the
    learner class ``cls`` trains teams of ``num_robots`` robots: one robot for a class
    whose :attr:`~Learner.teams` is false or missing, two or more for one whose is true.

    Example:
        >>> from ccrl.agent.ppo import PPODrAC
        >>> check_team_size(PPODrAC, 1)
        >>> check_team_size(PPODrAC, 2)
        Traceback (most recent call last):
        ...
        ValueError: env.num_robots=2: algorithm.learner ccrl.agent.ppo.PPODrAC trains one robot; use algorithm/learner=mappo or algorithm/learner=ippo for a team
    """
    name = f"{cls.__module__}.{cls.__qualname__}"
    if getattr(cls, "teams", False):
        if num_robots < 2:
            raise ValueError(f"env.num_robots={num_robots}: {KEY} {name} trains teams of 2 or "
                             "more robots; set env.num_robots>=2, or use "
                             "algorithm/learner=ppo for one robot")
    elif num_robots != 1:
        raise ValueError(f"env.num_robots={num_robots}: {KEY} {name} trains one robot; use "
                         f"{TEAM_LEARNERS} for a team")


def learner_settings(node: Mapping[str, Any]) -> tuple[type, Any]:
    """The class of a learner node and its settings: the node's keys over the class's
    :attr:`~Learner.Settings` defaults, type- and range-checked (:class:`ConfigError`
    naming ``algorithm.learner.KEY``)."""
    if not isinstance(node, Mapping) or not isinstance(node.get("_target_"), str):
        raise ConfigError(f"{KEY} must be {{_target_: module.Learner, ...}}, got {node!r}")
    cls = learner_class(node["_target_"])
    given = {key: value for key, value in node.items() if key != "_target_"}
    names = [spec.name for spec in dataclasses.fields(cls.Settings)]
    for key in given:
        if key not in names:
            raise ConfigError(f"{KEY}.{key}: not a key of {node['_target_']} "
                              f"(its keys: {', '.join(names)})")
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls.Settings), given)
    except OmegaConfBaseException as error:
        key = getattr(error, "full_key", "") or ""
        message = str(error).strip().splitlines()[0]
        raise ConfigError(f"{KEY}.{key}: {message}" if key else f"{KEY}: {message}") from None
    settings = OmegaConf.to_object(merged)
    check_bounds(settings, f"{KEY}.")
    return cls, settings


def learner_node(node: Mapping[str, Any]) -> dict:
    """A learner node complete: its ``_target_`` and every key of its class, the defaults
    filled in (what configs and checkpoints record)."""
    cls, settings = learner_settings(node)
    values = OmegaConf.to_container(OmegaConf.structured(settings), enum_to_str=True)
    return {"_target_": node["_target_"], **values}


def make_learner(node: Mapping[str, Any], *, model: Mapping[str, Any],
                 sizes: Mapping[str, Any], optim: Mapping[str, Any],
                 device: str | torch.device = "cpu", seed: int = 0) -> Learner:
    """The learner a node names, with a new network on ``device`` and its own draws seeded
    with ``seed``."""
    cls, settings = learner_settings(node)
    agent = cls.make_agent(settings, model, sizes).to(device)
    return cls(agent, settings, optim=optim, device=device, seed=seed)


@dataclasses.dataclass
class Acting:
    """A trained network ready to act: its policy, and the transforms of each env it acts
    in (:func:`with_transforms`)."""

    policy: TensorDictModuleBase
    learner: type
    agent: torch.nn.Module

    def env_transforms(self) -> list[Transform]:
        return self.learner.env_transforms(self.agent)

    def wrap(self, env: EnvBase) -> EnvBase:
        """``env`` with the transforms the policy needs (``env`` itself for most)."""
        return with_transforms(env, self.env_transforms())


def make_acting(node: Mapping[str, Any], *, model: Mapping[str, Any],
                sizes: Mapping[str, Any], device: str | torch.device = "cpu") -> Acting:
    """The acting side of the learner a node names: a new network in eval mode on
    ``device`` (load a checkpoint's ``"agent"`` weights into ``.agent``) and its acting
    policy. No optimiser is built."""
    cls, settings = learner_settings(node)
    agent = cls.make_agent(settings, model, sizes).to(device).eval()
    return Acting(cls.acting_policy(agent), cls, agent)


def with_transforms(env: EnvBase, transforms: list[Transform]) -> EnvBase:
    """``env`` with the learner's ``transforms`` appended (itself when there are none)."""
    return TransformedEnv(env, Compose(*transforms)) if transforms else env
