"""Reading what older versions of ccrl wrote: every checkpoint carries a ``format`` number,
and :func:`upgrade_checkpoint` brings an older one to today's layout as it is loaded, so
the rest of ccrl reads one layout only.

Checkpoint formats:

1. (no ``format`` key) the loss keys under ``config["loss"]``, the optimiser's state under
   ``"optimizer"``; the oldest name their curriculum schedule (``"cumulative"``) where
   today's configs give its ``_target_``.
2. the learner's keys under ``config["algorithm"]["learner"]`` with its ``_target_``
   (:mod:`ccrl.agent.learner`), its state under ``"learner"``.

Example:
    >>> old = {"agent": {}, "optimizer": {"state": {}}, "config": {
    ...     "algorithm": {"name": "ppo", "schedule": "none"}, "loss": {"epochs": 4}}}
    >>> new = upgrade_checkpoint(old, "last.pt")
    >>> new["format"], new["learner"], new["config"]["algorithm"]["learner"]["epochs"]
    (2, {'optimizer': {'state': {}}}, 4)
    >>> new["config"]["algorithm"]["schedule"]
    {'_target_': 'ccrl.training.curriculum.NoCurriculum'}
"""

from __future__ import annotations

import contextlib
import dataclasses

from ccrl.agent.learner import DEFAULT_TARGET, learner_class, learner_node
from ccrl.settings import ConfigError
from ccrl.training.curriculum import SCHEDULE_NAMES

#: The format :func:`ccrl.training.checkpoint.save_checkpoint` callers write today.
CHECKPOINT_FORMAT = 2


class FormatError(ValueError):
    """A file of a format this version cannot read; the message is one line."""


def upgrade_checkpoint(state: dict, source: str) -> dict:
    """``state`` (a loaded checkpoint) in today's format; ``source`` names it in the
    :class:`FormatError` of a checkpoint from a newer ccrl."""
    version = state.get("format", 1)
    if not isinstance(version, int) or version > CHECKPOINT_FORMAT:
        raise FormatError(f"{source}: checkpoint format {version!r} is newer than this ccrl "
                          f"reads ({CHECKPOINT_FORMAT}); upgrade ccrl")
    if version < 2:
        state = _learner_from_loss(state)
    return state


def _learner_from_loss(state: dict) -> dict:
    """Format 1 to 2: the config's (:func:`upgrade_config`), and the optimiser's state
    becomes the learner's."""
    state = dict(state)
    state["config"] = upgrade_config(state.get("config") or {})
    if "optimizer" in state:
        state["learner"] = {"optimizer": state.pop("optimizer")}
    state["format"] = 2
    return state


def upgrade_config(config: dict) -> dict:
    """A training config dict as today's schema has it, whichever version wrote it (a
    checkpoint's, or a run's ``.hydra/config.yaml``): ``loss`` keys become the default
    learner's (PPO + DrAC, the only update rule before ``algorithm.learner``), a schedule
    named the old way its ``_target_``; the learner's node complete
    (:func:`ccrl.agent.learner.learner_node`) when it names a class of ccrl's."""
    config = dict(config)
    algorithm = dict(config.get("algorithm") or {})
    loss = config.pop("loss", None)
    if "learner" not in algorithm:
        keys = {spec.name for spec in
                dataclasses.fields(learner_class(DEFAULT_TARGET).Settings)}
        algorithm["learner"] = learner_node({"_target_": DEFAULT_TARGET, **{
            key: value for key, value in (loss or {}).items() if key in keys}})
    else:
        learner = algorithm["learner"]
        # Only ccrl's own classes are imported to fill a node in: a config is data.
        if isinstance(learner, dict) and str(learner.get("_target_", "")).startswith("ccrl."):
            with contextlib.suppress(ConfigError):  # the command that runs it says why
                algorithm["learner"] = learner_node(learner)
    schedule = algorithm.get("schedule")
    if isinstance(schedule, str) and schedule in SCHEDULE_NAMES:
        algorithm["schedule"] = dict(SCHEDULE_NAMES[schedule])
    config["algorithm"] = algorithm
    return config
