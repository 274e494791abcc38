"""Nearest-frontier exploration (Yamauchi 1997): the classical baseline for the learned policies.

A frontier cell is a known free cell with an unknown 4-neighbour. Every step the planner
runs a breadth-first search over *known free* cells (4-connected) from the agent to the
nearest frontier cell and turns the path's first move into an action of the simulator:

- the next cell is ahead: forward (1);
- it is to the left: turn left (0); to the right or behind: turn right (2);
- the agent stands on the frontier itself (its unknown neighbour is behind it, outside the
  lidar's 270 degree view): turn towards that neighbour;
- no frontier is reachable: turn right in place, which never moves the agent.

Corner frontiers, a second tier beyond Yamauchi's: the exploration rate counts wall cells
that touch free space only diagonally (the outer cell of every room corner, 0.4 to 4 % of
the cells on the bundled maps), and no frontier ever leads to them. A known free cell with
an unknown diagonal neighbour is a corner frontier; the planner heads for the nearest one
only when no ordinary frontier is reachable. Standing on it shows the diagonal cell (the
lidar's 45 and 135 degree beams pass exactly through cell corners), so the agent's own cell
is never a corner target: if a diagonal cell stays unknown there (a map whose outside
touches the inside diagonally; none of the bundled maps does), the planner moves on to the
next corner instead of waiting.

Replanning every step is what "replan when the map changes" needs: the map changes after
almost every step. The search expands the cell ahead first, then right, left and behind,
so among equally short paths it keeps the one it has turned to and never dithers.

Safety: a forward move goes only into a known free cell, and a known free cell is free in
the ground truth, so the planner never collides (random obstacles stay unknown until a beam
sees them, and the cell ahead is always in view).

Conventions (``docs/DESIGN.md``): cells free 0 / unknown 128 / occupied 255, positions
``(row, col)``, orientation 0 = +col, 1 = +row, 2 = -col, 3 = -row.

Example:
    >>> from ccrl.env.builders import make_env
    >>> env = make_env("tiny/box", num_envs=2, seed=0, keep_raw=True, success_threshold=1.0)
    >>> td = env.rollout(300, FrontierPolicy(), break_when_all_done=True,
    ...                  break_when_any_done=False)
    >>> bool((td["next", "explore_rate"][:, -1] == 1.0).all())
    True
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ccrl.env.actions import FORWARD, HEADINGS, TURN_LEFT, TURN_RIGHT
from ccrl.env.maps import FREE, UNKNOWN

_HEADING_ROW = np.array([d[0] for d in HEADINGS], dtype=np.int64)
_HEADING_COL = np.array([d[1] for d in HEADINGS], dtype=np.int64)
#: Search order of the moves, relative to the heading: ahead, right, left, behind.
_RELATIVE_ORDER = np.array([0, 1, 3, 2], dtype=np.int64)
#: Action that heads towards a move at (direction - heading) % 4: ahead, right, behind, left.
_ACTION_FOR_RELATIVE = np.array([FORWARD, TURN_RIGHT, TURN_RIGHT, TURN_LEFT], dtype=np.int64)
NO_FRONTIER = -1


def _shifted(mask: np.ndarray, d_row: int, d_col: int) -> np.ndarray:
    """``out[..., r, c] = mask[..., r + d_row, c + d_col]``, False beyond the array."""
    out = np.zeros_like(mask)
    height, width = mask.shape[-2:]
    rows_out = slice(max(-d_row, 0), height - max(d_row, 0))
    cols_out = slice(max(-d_col, 0), width - max(d_col, 0))
    rows_in = slice(max(d_row, 0), height - max(-d_row, 0))
    cols_in = slice(max(d_col, 0), width - max(-d_col, 0))
    out[..., rows_out, cols_out] = mask[..., rows_in, cols_in]
    return out


def frontier_cells(known: np.ndarray) -> np.ndarray:
    """Known free cells with an unknown 4-neighbour: bool of ``known``'s shape ``[..., H, W]``."""
    known = np.asarray(known)
    unknown = known == UNKNOWN
    near = _shifted(unknown, 1, 0) | _shifted(unknown, -1, 0)
    near |= _shifted(unknown, 0, 1) | _shifted(unknown, 0, -1)
    return (known == FREE) & near


def corner_frontier_cells(known: np.ndarray) -> np.ndarray:
    """Known free cells with an unknown diagonal neighbour that are not frontier cells
    (so both cells between them are known walls): bool ``[..., H, W]``."""
    known = np.asarray(known)
    unknown = known == UNKNOWN
    near = _shifted(unknown, 1, 1) | _shifted(unknown, 1, -1)
    near |= _shifted(unknown, -1, 1) | _shifted(unknown, -1, -1)
    return (known == FREE) & near & ~frontier_cells(known)


@numba.njit(cache=True, nogil=True)
def _mark_frontiers(known, frontier, corners):
    """:func:`frontier_cells` and :func:`corner_frontier_cells` of ``known`` [N, H, W] into
    ``frontier`` and ``corners``, in one pass (a third of a planning step in numpy)."""
    copies, height, width = known.shape
    for n in range(copies):
        for r in range(height):
            for c in range(width):
                frontier[n, r, c] = corners[n, r, c] = False
                if known[n, r, c] != FREE:
                    continue
                side = diagonal = False
                for dr in range(-1, 2):
                    for dc in range(-1, 2):
                        nr, nc = r + dr, c + dc
                        if (dr or dc) and 0 <= nr < height and 0 <= nc < width \
                                and known[n, nr, nc] == UNKNOWN:
                            if dr == 0 or dc == 0:
                                side = True
                            else:
                                diagonal = True
                frontier[n, r, c] = side
                corners[n, r, c] = diagonal and not side


@numba.njit(cache=True, nogil=True)
def _search(passable, targets, row, col, heading, skip_start, parent, queue):
    """BFS from (row, col) over ``passable`` cells to the nearest ``targets`` cell (the
    start itself excluded when ``skip_start``).

    Fills ``parent`` (flat index of each reached cell's predecessor, -2 for the start,
    -1 unreached) and returns the target's flat index, or NO_FRONTIER.
    """
    height, width = passable.shape
    parent[:] = -1
    start = row * width + col
    parent[start] = -2
    queue[0] = start
    head, tail = 0, 1
    while head < tail:
        cell = queue[head]
        head += 1
        r, c = cell // width, cell % width
        if targets[r, c] and not (skip_start and cell == start):
            return cell
        for k in range(4):
            direction = (heading + _RELATIVE_ORDER[k]) % 4
            nr, nc = r + _HEADING_ROW[direction], c + _HEADING_COL[direction]
            if 0 <= nr < height and 0 <= nc < width and passable[nr, nc]:
                neighbour = nr * width + nc
                if parent[neighbour] == -1:
                    parent[neighbour] = cell
                    queue[tail] = neighbour
                    tail += 1
    return NO_FRONTIER


@numba.njit(cache=True, nogil=True)
def _target(known, frontier, corners, row, col, heading, parent, queue):
    """The nearest frontier cell, else the nearest corner frontier other than the agent's."""
    passable = known == FREE
    target = _search(passable, frontier, row, col, heading, False, parent, queue)
    if target == NO_FRONTIER:
        target = _search(passable, corners, row, col, heading, True, parent, queue)
    return target


@numba.njit(cache=True, nogil=True)
def _action_towards(known, parent, row, col, heading, target):
    """The action of a robot at (row, col) facing ``heading`` towards ``target`` (a flat
    index that the last :func:`_search` reached, its path in ``parent``): the first step
    of the path, or, standing on the target, facing its unknown neighbour."""
    height, width = known.shape
    start = row * width + col
    direction = -1
    if target == start:
        # Standing on the frontier: face the unknown neighbour (only behind is unseen).
        for d in range(4):
            nr, nc = row + _HEADING_ROW[d], col + _HEADING_COL[d]
            if 0 <= nr < height and 0 <= nc < width and known[nr, nc] == UNKNOWN:
                direction = d
                break
    else:
        step = target
        while parent[step] != start:
            step = parent[step]
        d_row, d_col = step // width - row, step % width - col
        for d in range(4):
            if _HEADING_ROW[d] == d_row and _HEADING_COL[d] == d_col:
                direction = d
    return _ACTION_FOR_RELATIVE[(direction - heading) % 4]


@numba.njit(cache=True, nogil=True)
def _plan(known, frontier, corners, position, orientation, actions):
    """One action per copy towards its nearest frontier (see the module docstring)."""
    copies, height, width = known.shape
    parent = np.empty(height * width, dtype=np.int64)
    queue = np.empty(height * width, dtype=np.int64)
    for n in range(copies):
        row, col, heading = position[n, 0], position[n, 1], orientation[n]
        target = _target(known[n], frontier[n], corners[n], row, col, heading, parent, queue)
        if target == NO_FRONTIER:
            actions[n] = TURN_RIGHT
            continue
        actions[n] = _action_towards(known[n], parent, row, col, heading, target)


def frontier_actions(known: np.ndarray, position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """Nearest-frontier actions for a batch: ``known`` uint8 [N, H, W], ``position`` int
    [N, 2] (row, col), ``orientation`` int [N]; returns int64 [N] (0 left, 1 forward, 2 right).
    """
    known = np.ascontiguousarray(known, dtype=np.uint8)
    actions = np.empty(len(known), dtype=np.int64)
    frontier, corners = np.empty(known.shape, dtype=np.bool_), np.empty(known.shape, dtype=np.bool_)
    _mark_frontiers(known, frontier, corners)
    _plan(known, frontier, corners,
          np.ascontiguousarray(position, dtype=np.int64),
          np.ascontiguousarray(orientation, dtype=np.int64), actions)
    return actions


def nearest_frontier_path(known: np.ndarray, position, orientation: int = 0) -> np.ndarray:
    """The planner's path on one known map [H, W]: int64 [L + 1, 2] cells (row, col) from
    the agent's cell to the nearest frontier (else corner frontier) cell, both included;
    [0, 2] when none is reachable. ``orientation`` only breaks ties between equally short
    paths.
    """
    known = np.asarray(known, dtype=np.uint8)
    height, width = known.shape
    parent = np.empty(height * width, dtype=np.int64)
    queue = np.empty(height * width, dtype=np.int64)
    row, col = (int(v) for v in position)
    target = _target(known, frontier_cells(known), corner_frontier_cells(known), row, col,
                     int(orientation), parent, queue)
    if target == NO_FRONTIER:
        return np.zeros((0, 2), dtype=np.int64)
    cells = [target]
    while parent[cells[-1]] != -2:
        cells.append(parent[cells[-1]])
    return np.array([divmod(int(c), width) for c in reversed(cells)], dtype=np.int64)


class FrontierPolicy(TensorDictModuleBase):
    """The nearest-frontier explorer as a TensorDict policy, like the learned actor.

    Reads ``known_map`` uint8 [*B, H, W], ``position`` long [*B, 2] and ``orientation``
    long [*B] (the simulator's keys: use ``make_env(..., keep_raw=True)``) and writes
    ``action`` long [*B]. Deterministic; it holds no parameters.
    """

    in_keys = ["known_map", "position", "orientation"]
    out_keys = ["action"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if "position" not in tensordict.keys() and "agents" in tensordict.keys():
            raise ValueError("FrontierPolicy plans for one robot; these entries are a team's "
                             "(env.num_robots > 1, robots under 'agents'): use "
                             "env.num_robots=1")
        known = tensordict.get("known_map")
        batch = known.shape[:-2]
        actions = frontier_actions(
            known.reshape(-1, *known.shape[-2:]).cpu().numpy(),
            tensordict.get("position").reshape(-1, 2).cpu().numpy(),
            tensordict.get("orientation").reshape(-1).cpu().numpy(),
        )
        tensordict.set("action", torch.from_numpy(actions).reshape(batch).to(known.device))
        return tensordict
