"""Reading what older versions of ccrl wrote: every file ccrl reads back carries a
``format`` number (:data:`FORMAT_KEY`), and one function per kind of file brings an older
one to today's layout as it is read, so the rest of ccrl reads one layout only. A file of
a newer format than this ccrl knows is a one-line :class:`FormatError` naming the file.

Checkpoints (``checkpoints/last.pt``, :func:`upgrade_checkpoint`):

1. (no ``format`` key) the loss keys under ``config["loss"]``, the optimiser's state under
   ``"optimizer"``; the oldest name their curriculum schedule (``"cumulative"``) where
   today's configs give its ``_target_``.
2. the learner's keys under ``config["algorithm"]["learner"]`` with its ``_target_``
   (:mod:`ccrl.agent.learner`), its state under ``"learner"``.

Result rows (the rows of ``evaluation.csv`` and ``evaluation_episodes.csv``, which
:mod:`ccrl.experiments.results_store` writes together, :func:`upgrade_result_row`). The
number is a column: the store merges the rows of many evaluations, and so of several
versions, into one file.

1. (no ``protocol``) the test a row comes from is recorded only by its ``eval_seed`` and,
   in ``evaluation.csv``, ``episodes``: the first two words of every protocol.
2. ``protocol`` names the test (:func:`ccrl.experiments.results_store.evaluation_protocol`):
   ``key=value`` words, ``seed`` and ``episodes`` first. A row upgraded from format 1 holds
   the words it recorded and then :data:`UNRECORDED_REST`, which stands for any others.
   Rows written before the ``format`` column have ``protocol`` to tell them by.

Summaries (``summary.json``, :func:`upgrade_summary`):

1. (no ``converged``) ``finished``: whether the last stage converged; ``stopped_by``: the
   stop signal's name (the oldest lack it and ``explore_rate``). An upgraded one has
   ``ended`` the signal's name, else None (the file does not say why the run ended), and
   ``wall_s`` None.
2. ``converged`` where format 1 has ``finished``; ``ended``: why the run ended, ``budget``,
   ``converged`` or the signal's name; ``wall_s``: the process's wall clock. Summaries
   written before the ``format`` key have ``converged`` to tell them by.

Example:
    >>> old = {"agent": {}, "optimizer": {"state": {}}, "config": {
    ...     "algorithm": {"name": "ppo", "schedule": "none"}, "loss": {"epochs": 4}}}
    >>> new = upgrade_checkpoint(old, "last.pt")
    >>> new["format"], new["learner"], new["config"]["algorithm"]["learner"]["epochs"]
    (2, {'optimizer': {'state': {}}}, 4)
    >>> new["config"]["algorithm"]["schedule"]
    {'_target_': 'ccrl.training.curriculum.NoCurriculum'}
    >>> row = upgrade_result_row({"policy": "frontier", "checkpoint": "", "map": "t1",
    ...                           "eval_seed": "0", "episodes": "20"}, "evaluation.csv")
    >>> row["protocol"], row["format"]
    ('seed=0 episodes=20 ...', 2)
    >>> summary = upgrade_summary({"vector_step": 8, "finished": True}, "summary.json")
    >>> summary["converged"], summary["ended"], "finished" in summary
    (True, None, False)
"""

from __future__ import annotations

import contextlib
import dataclasses

from ccrl.agent.learner import DEFAULT_TARGET, learner_class, learner_node
from ccrl.settings import ConfigError
from ccrl.training.curriculum import SCHEDULE_NAMES

#: The key of a format number: in a checkpoint, a summary and a result row's column.
FORMAT_KEY = "format"
#: The formats ccrl writes today: :func:`ccrl.training.checkpoint.save_checkpoint`'s
#: callers, the results store and :func:`ccrl.training.outputs.write_summary`.
CHECKPOINT_FORMAT = 2
RESULT_ROW_FORMAT = 2
SUMMARY_FORMAT = 2
#: The last word of the protocol of a row that recorded only its first words: any others.
UNRECORDED_REST = "..."
#: The first words of every protocol, and the columns that recorded them in format 1.
_RECORDED_BEFORE_PROTOCOL = (("seed", "eval_seed"), ("episodes", "episodes"))
#: The columns a result row of any format is named by (what the store merges on).
_RESULT_ROW_IDS = ("policy", "checkpoint", "map")


class FormatError(ValueError):
    """A file of a format this version cannot read; the message is one line."""


def _version(found, today: int, kind: str, source: str) -> int:
    """``found`` (a format number; text in a CSV file) as a number no newer than ``today``;
    else a :class:`FormatError` naming ``source``."""
    version = int(found) if isinstance(found, str) and found.isdigit() else found
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise FormatError(f"{source}: {kind} format {found!r} is not a format number")
    if version > today:
        raise FormatError(f"{source}: {kind} format {version} is newer than this ccrl "
                          f"reads ({today}); upgrade ccrl")
    return version


def upgrade_checkpoint(state: dict, source: str) -> dict:
    """``state`` (a loaded checkpoint) in today's format; ``source`` names it in the
    :class:`FormatError` of a checkpoint from a newer ccrl."""
    version = _version(state.get(FORMAT_KEY, 1), CHECKPOINT_FORMAT, "checkpoint", source)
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
    state[FORMAT_KEY] = 2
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


def upgrade_result_row(row: dict, source: str) -> dict:
    """``row`` (of ``evaluation.csv`` or ``evaluation_episodes.csv``, as the CSV reader gives
    it) in today's format; ``source`` names its file in the :class:`FormatError` of a row
    from a newer ccrl, or of a row that names no policy, checkpoint or map."""
    missing = [key for key in _RESULT_ROW_IDS if row.get(key) is None]
    if missing:
        raise FormatError(f"{source}: not a ccrl results file (a row without {missing[0]!r})")
    found = row.get(FORMAT_KEY)
    if found in (None, ""):  # written before the format column: its columns tell
        version = 2 if row.get("protocol") else 1
    else:
        version = _version(found, RESULT_ROW_FORMAT, "result row", source)
    row = dict(row)
    if version < 2:
        row["protocol"] = _recorded_protocol(row)
    row[FORMAT_KEY] = RESULT_ROW_FORMAT
    return row


def _recorded_protocol(row: dict) -> str:
    """Format 1 to 2: the protocol's first words as far as ``row`` recorded them, then
    :data:`UNRECORDED_REST` (``"seed=0 episodes=20 ..."``; ``"..."`` for a row that
    recorded neither)."""
    words = []
    for key, column in _RECORDED_BEFORE_PROTOCOL:
        if row.get(column) in (None, ""):
            break
        words.append(f"{key}={int(float(row[column]))}")
    return " ".join([*words, UNRECORDED_REST])


def upgrade_summary(summary: dict, source: str) -> dict:
    """``summary`` (a loaded ``summary.json``) in today's format; ``source`` names the file
    in the :class:`FormatError` of a summary from a newer ccrl, or of one that is not a
    JSON object."""
    if not isinstance(summary, dict):
        raise FormatError(f"{source}: not a run summary (not a JSON object)")
    found = summary.get(FORMAT_KEY)
    if found is None:  # written before the format key: its keys tell
        version = 2 if "converged" in summary else 1
    else:
        version = _version(found, SUMMARY_FORMAT, "summary", source)
    summary = dict(summary)
    if version < 2:
        summary["converged"] = summary.pop("finished", None)
        summary.setdefault("stopped_by", None)
        summary.setdefault("explore_rate", None)
        summary.update(ended=summary["stopped_by"], wall_s=None)
    summary[FORMAT_KEY] = SUMMARY_FORMAT
    return summary
