"""Curriculum schedules and a run's progress through one.

Levels are indices into the ordered training maps (``maps.train``; level 0 is the easiest).
A schedule is a tuple of :class:`Stage`; the three variants of the paper differ only here:

``cumulative`` (CCPPO)
    stage i trains on ``N`` copies of each level ``0..i``.
``sequential`` (CPPO)
    stage i trains on ``N * (i + 1)`` copies of level ``i`` alone: as many envs as CCPPO.
``none`` (PPO)
    one stage, ``N`` copies of every level from the start.

Every stage evaluates the levels met so far (PPO: all of them). :class:`Curriculum` keeps
the stage, the evaluation history per level and the transitions sampled per level (a
level's counter starts when it first joins the training set and counts only the
transitions sampled on that level). It switches stages when the mean of the last
``window`` evaluations (fewer while fewer exist) of every level new in the stage is at
least ``threshold``.

Example:
    >>> stages = make_stages("cumulative", num_levels=3, copies=4)
    >>> [(s.levels, s.copies) for s in stages]
    [((0,), 4), ((0, 1), 4), ((0, 1, 2), 4)]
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
from enum import Enum


class Schedule(Enum):
    """How stages are built from the levels (member names are the config values)."""

    cumulative = "cumulative"
    sequential = "sequential"
    none = "none"


@dataclass(frozen=True)
class Stage:
    """One stage: the levels trained on, env copies per trained level, the levels that
    join here (the switch rule watches them) and the levels evaluated."""

    levels: tuple[int, ...]
    copies: int
    new_levels: tuple[int, ...]
    evaluated: tuple[int, ...]


def make_stages(schedule: Schedule | str, num_levels: int, copies: int) -> tuple[Stage, ...]:
    """The stages of ``schedule`` over ``num_levels`` levels with ``copies`` envs per level."""
    schedule = Schedule(schedule)
    if num_levels < 1 or copies < 1:
        raise ValueError(f"need at least one level and one copy, got {num_levels}, {copies}")
    if schedule is Schedule.none:
        every = tuple(range(num_levels))
        return (Stage(every, copies, every, every),)
    stages = []
    for i in range(num_levels):
        met = tuple(range(i + 1))
        if schedule is Schedule.cumulative:
            stages.append(Stage(met, copies, (i,), met))
        else:
            stages.append(Stage((i,), copies * (i + 1), (i,), met))
    return tuple(stages)


class Curriculum:
    """The position of a run in its schedule; all state is in :meth:`state_dict`."""

    def __init__(self, stages: tuple[Stage, ...], *, window: int, threshold: float):
        self.stages = stages
        self.window, self.threshold = window, threshold
        self.num_levels = 1 + max(level for stage in stages for level in stage.evaluated)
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
