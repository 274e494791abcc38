"""Curriculum schedules and a run's progress through one.

Levels are indices into the ordered training maps (``maps.train``; level 0 is the easiest).
A schedule is any callable ``schedule(num_levels, copies)`` that returns a tuple of
:class:`Stage`; the config names it with Hydra's ``_target_`` (``algorithm.schedule``) and
:func:`make_schedule` builds it. The three variants of the paper differ only here:

:class:`Cumulative` (CCPPO, ``conf/algorithm/ccppo.yaml``)
    stage i trains on ``N`` copies of each level ``0..i``.
:class:`Sequential` (CPPO)
    stage i trains on ``N * (i + 1)`` copies of level ``i`` alone: as many envs as CCPPO.
:class:`NoCurriculum` (PPO)
    one stage, ``N`` copies of every level from the start.

A new schedule is a class like these in any importable module, named on the command line
(``algorithm.schedule._target_=my_module.MySchedule``) or in an algorithm file; its
constructor's arguments are further keys of ``algorithm.schedule``. A plain function of
``(num_levels, copies)`` works too, with ``_partial_: true`` beside its ``_target_``.

Every stage evaluates the levels met so far (PPO: all of them). :class:`Curriculum` keeps
the stage, the evaluation history per level and the transitions sampled per level (a
level's counter starts when it first joins the training set and counts only the
transitions sampled on that level). It switches stages when the mean of the last
``window`` evaluations (fewer while fewer exist) of every level new in the stage is at
least ``threshold``.

Example:
    >>> stages = make_stages(Cumulative(), num_levels=3, copies=4)
    >>> [(s.levels, s.copies) for s in stages]
    [((0,), 4), ((0, 1), 4), ((0, 1, 2), 4)]
    >>> make_schedule({"_target_": "ccrl.training.curriculum.Sequential"})
    Sequential()
    >>> curriculum = Curriculum(stages, window=2, threshold=0.9)
    >>> curriculum.count(100)              # 100 vectorised steps of stage 0
    >>> curriculum.record({0: 0.95}); curriculum.advance()
    True
    >>> curriculum.stage_index, curriculum.level_transitions
    (1, [400, 0, 0])
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from hydra.errors import InstantiationException
from hydra.utils import instantiate


@dataclass(frozen=True)
class Stage:
    """One stage: the levels trained on, env copies per trained level, the levels that
    join here (the switch rule watches them) and the levels evaluated."""

    levels: tuple[int, ...]
    copies: int
    new_levels: tuple[int, ...]
    evaluated: tuple[int, ...]


class Schedule(Protocol):
    """What ``algorithm.schedule`` builds: the stages over ``num_levels`` levels (in
    curriculum order) with ``copies`` envs per trained level (``env.num_envs_per_map``)."""

    def __call__(self, num_levels: int, copies: int) -> tuple[Stage, ...]: ...


@dataclass(frozen=True)
class Cumulative:
    """CCPPO: stage i trains on ``copies`` copies of each level ``0..i``."""

    def __call__(self, num_levels: int, copies: int) -> tuple[Stage, ...]:
        return tuple(Stage(tuple(range(i + 1)), copies, (i,), tuple(range(i + 1)))
                     for i in range(num_levels))


@dataclass(frozen=True)
class Sequential:
    """CPPO: stage i trains on ``copies * (i + 1)`` copies of level ``i`` alone."""

    def __call__(self, num_levels: int, copies: int) -> tuple[Stage, ...]:
        return tuple(Stage((i,), copies * (i + 1), (i,), tuple(range(i + 1)))
                     for i in range(num_levels))


@dataclass(frozen=True)
class NoCurriculum:
    """PPO: one stage, ``copies`` copies of every level from the start."""

    def __call__(self, num_levels: int, copies: int) -> tuple[Stage, ...]:
        every = tuple(range(num_levels))
        return (Stage(every, copies, every, every),)


#: The schedules' names in configs written before ``algorithm.schedule`` took a
#: ``_target_`` (old checkpoints), and the spec each stands for.
SCHEDULE_NAMES = {
    "cumulative": {"_target_": "ccrl.training.curriculum.Cumulative"},
    "sequential": {"_target_": "ccrl.training.curriculum.Sequential"},
    "none": {"_target_": "ccrl.training.curriculum.NoCurriculum"},
}


def make_schedule(spec: Mapping[str, Any]) -> Schedule:
    """The schedule that the config node ``spec`` (``{_target_: ..., **kwargs}``) names;
    ValueError with a one-line message if it cannot be built."""
    if not isinstance(spec, Mapping) or not isinstance(spec.get("_target_"), str):
        raise ValueError(f"must be {{_target_: module.Schedule, ...}}, got {spec!r}")
    try:
        return instantiate(spec)
    except InstantiationException as error:
        cause = error
        while cause.__cause__ is not None:  # Hydra wraps the error that says what is wrong
            cause = cause.__cause__
        raise ValueError(f"cannot build {spec['_target_']}: {cause}") from None


def make_stages(schedule: Schedule, num_levels: int, copies: int) -> tuple[Stage, ...]:
    """``schedule(num_levels, copies)``, checked: a :class:`Curriculum` can run it."""
    if num_levels < 1 or copies < 1:
        raise ValueError(f"need at least one level and one copy, got {num_levels}, {copies}")
    stages = tuple(schedule(num_levels, copies))
    if not stages or not all(isinstance(stage, Stage) for stage in stages):
        raise ValueError(f"{schedule!r} must return a non-empty tuple of Stage")
    for i, stage in enumerate(stages):
        levels = (*stage.levels, *stage.new_levels, *stage.evaluated)
        if not stage.levels or stage.copies < 1 or not all(0 <= lv < num_levels for lv in levels):
            raise ValueError(f"stage {i + 1} of {schedule!r} must train on levels in "
                             f"0..{num_levels - 1} with at least one copy, got {stage}")
        if not set(stage.new_levels) <= set(stage.evaluated):
            raise ValueError(f"stage {i + 1} of {schedule!r} must evaluate its new levels "
                             f"(the switch rule watches them), got {stage}")
    return stages


class Curriculum:
    """The position of a run in its schedule; all state is in :meth:`state_dict`."""

    def __init__(self, stages: tuple[Stage, ...], *, window: int, threshold: float):
        self.stages = stages
        self.window, self.threshold = window, threshold
        self.num_levels = 1 + max(max(stage.levels + stage.evaluated) for stage in stages)
        self.stage_index = 0
        self.history: list[list[float]] = [[] for _ in range(self.num_levels)]
        self.level_transitions = [0] * self.num_levels

    @property
    def stage(self) -> Stage:
        return self.stages[self.stage_index]

    @property
    def is_last_stage(self) -> bool:
        return self.stage_index == len(self.stages) - 1

    def count(self, vector_steps: int) -> None:
        """Adds the transitions of ``vector_steps`` steps of the current stage's envs."""
        for level in self.stage.levels:
            self.level_transitions[level] += vector_steps * self.stage.copies

    def record(self, explore_rates: Mapping[int, float]) -> None:
        """Appends one evaluation (mean exploration rate per evaluated level)."""
        for level, rate in explore_rates.items():
            self.history[level].append(float(rate))

    def windowed_mean(self, level: int) -> float | None:
        """Mean of the last ``window`` evaluations of ``level``; None before the first."""
        recent = self.history[level][-self.window:]
        return statistics.fmean(recent) if recent else None

    def stage_converged(self) -> bool:
        """Whether every level new in this stage meets the switch rule."""
        means = [self.windowed_mean(level) for level in self.stage.new_levels]
        return all(mean is not None and mean >= self.threshold for mean in means)

    def advance(self) -> bool:
        """Moves to the next stage if the current one has converged; True if it moved."""
        if self.is_last_stage or not self.stage_converged():
            return False
        self.stage_index += 1
        return True

    @property
    def finished(self) -> bool:
        """The last stage has converged: nothing left to learn in this schedule."""
        return self.is_last_stage and self.stage_converged()

    def state_dict(self) -> dict:
        return {
            "stage_index": self.stage_index,
            "history": [list(h) for h in self.history],
            "level_transitions": list(self.level_transitions),
        }

    def load_state_dict(self, state: Mapping) -> None:
        if len(state["history"]) != self.num_levels:
            raise ValueError(
                f"curriculum state has {len(state['history'])} levels, expected {self.num_levels}"
            )
        self.stage_index = int(state["stage_index"])
        self.history = [list(h) for h in state["history"]]
        self.level_transitions = list(state["level_transitions"])
