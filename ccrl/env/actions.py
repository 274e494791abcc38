"""The robot's actions and headings: the one place their encoding is written down.

Conventions (``docs/DESIGN.md``): orientation ``o`` 0 faces +col (right), 1 +row (down),
2 -col, 3 -row; :data:`HEADINGS` ``[o]`` is the unit step ``(d_row, d_col)`` a forward move
takes. Turning left gives ``(o + 3) % 4``, turning right ``(o + 1) % 4``. The action values
are MiniGrid's (left 0, forward 1, right 2), so a policy's ``Categorical(3)`` output is an
:class:`Action` as it stands.

Example:
    >>> NUM_ACTIONS, int(Action.FORWARD), HEADINGS[1]
    (3, 1, (1, 0))
    >>> turned(0, Action.TURN_LEFT), turned(0, Action.TURN_RIGHT)
    (3, 1)
"""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    """One step of the robot: turn in place by 90 degrees, or move one cell forward."""

    TURN_LEFT = 0
    FORWARD = 1
    TURN_RIGHT = 2


NUM_ACTIONS = len(Action)
#: The same values as plain ints, for compiled (numba) code, which reads globals as constants.
TURN_LEFT, FORWARD, TURN_RIGHT = int(Action.TURN_LEFT), int(Action.FORWARD), int(Action.TURN_RIGHT)
#: Unit step ``(d_row, d_col)`` of each orientation 0..3: +col, +row, -col, -row.
HEADINGS = ((0, 1), (1, 0), (0, -1), (-1, 0))


def turned(orientation, action):
    """The orientation after ``action`` (ints or integer tensors of one shape); a forward
    move keeps it. Left is ``(o + 3) % 4``, right ``(o + 1) % 4``."""
    turn = (action == Action.TURN_RIGHT) * 1 - (action == Action.TURN_LEFT) * 1
    return (orientation + turn) % 4
