"""Greedy multi-robot frontier exploration: the classical baseline for a team.

Explore-Bench's multi-robot greedy baseline on :mod:`ccrl.env.frontier`'s planner. Every
step the robots of a copy plan in index order, each with the one-robot breadth-first search
from its own pose over known free cells:

- a robot heads for the nearest frontier cell that no lower-index teammate has claimed this
  step, and claims it: a claim takes the target's whole frontier (its 8-connected run of
  frontier cells, Yamauchi's frontier region), so that two robots head for different
  openings rather than for two cells of one;
- the same for corner frontiers (:mod:`ccrl.env.frontier`'s second tier), when no
  unclaimed ordinary frontier is reachable;
- a robot with no unclaimed frontier of either tier takes the nearest claimed one (ordinary
  first), else turns right in place.

Teammates block: their cells are not passable for the search (a path never leads through
one), and a robot whose next cell is a teammate's or the cell a lower-index teammate moves
into this step turns right instead of moving. The simulator's teammate collisions (a move
into a teammate's cell, two moves into one cell) therefore never happen, and the
one-robot planner's safety (a forward move goes only into a known free cell) gives the
rest: the team never collides.

Replanned every step, as the one-robot planner is; with one robot it acts exactly as
:class:`~ccrl.env.frontier.FrontierPolicy` (no claims, no teammates).

Example:
    >>> from ccrl.env.simulator import ExplorationEnv
    >>> env = ExplorationEnv("tiny/box", 2, num_robots=2, seed=0, success_threshold=1.0)
    >>> td = env.rollout(300, TeamFrontierPolicy(), break_when_all_done=True,
    ...                  break_when_any_done=False)
    >>> bool((td["next", "explore_rate"][:, -1] == 1.0).all())
    True
    >>> bool(td["next", "agents", "collision"].any())
    False
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ccrl.env.actions import FORWARD, TURN_RIGHT
from ccrl.env.frontier import (
    _HEADING_COL,
    _HEADING_ROW,
    NO_FRONTIER,
    _action_towards,
    _mark_frontiers,
    _search,
)
from ccrl.env.maps import FREE
from ccrl.env.simulator import AGENTS


@numba.njit(cache=True, nogil=True)
def _label_regions(mask, labels, queue):
    """Numbers the 8-connected regions of ``mask`` [H, W] into ``labels`` (0, 1, ...; -1
    off the mask) by flood fill; returns how many there are."""
    height, width = mask.shape
    labels[:] = -1
    count = 0
    for start in range(height * width):
        if not mask[start // width, start % width] or labels[start // width, start % width] >= 0:
            continue
        labels[start // width, start % width] = count
        queue[0] = start
        head, tail = 0, 1
        while head < tail:
            cell = queue[head]
            head += 1
            r, c = cell // width, cell % width
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    nr, nc = r + dr, c + dc
                    if 0 <= nr < height and 0 <= nc < width and mask[nr, nc] \
                            and labels[nr, nc] < 0:
                        labels[nr, nc] = count
                        queue[tail] = nr * width + nc
                        tail += 1
        count += 1
    return count


@numba.njit(cache=True, nogil=True)
def _claim(labels, claimed, target, width):
    """Marks the region of ``target`` (a flat index) claimed."""
    claimed[labels[target // width, target % width]] = True


@numba.njit(cache=True, nogil=True)
def _unclaimed(mask, labels, claimed, out):
    """``out`` = the cells of ``mask`` whose region is not claimed."""
    height, width = mask.shape
    for r in range(height):
        for c in range(width):
            out[r, c] = mask[r, c] and not claimed[labels[r, c]]


@numba.njit(cache=True, nogil=True)
def _team_target(known, passable, frontier, corners, frontier_labels, corner_labels,
                 frontier_claimed, corner_claimed, available, row, col, heading, parent,
                 queue):
    """The target of one robot (a flat index, or NO_FRONTIER), claiming its region: the
    nearest unclaimed frontier, unclaimed corner frontier, claimed frontier, claimed
    corner frontier, in that order."""
    width = known.shape[1]
    _unclaimed(frontier, frontier_labels, frontier_claimed, available)
    target = _search(passable, available, row, col, heading, False, parent, queue)
    if target != NO_FRONTIER:
        _claim(frontier_labels, frontier_claimed, target, width)
        return target
    _unclaimed(corners, corner_labels, corner_claimed, available)
    target = _search(passable, available, row, col, heading, True, parent, queue)
    if target != NO_FRONTIER:
        _claim(corner_labels, corner_claimed, target, width)
        return target
    target = _search(passable, frontier, row, col, heading, False, parent, queue)
    if target == NO_FRONTIER:
        target = _search(passable, corners, row, col, heading, True, parent, queue)
    return target


@numba.njit(cache=True, nogil=True)
def _plan_team(known, frontier, corners, position, orientation, actions, targets):
    """One action and target per robot of every copy (see the module docstring):
    ``position`` [N, R, 2], ``orientation`` [N, R]; writes ``actions`` and ``targets``
    (flat cell index, NO_FRONTIER for none) [N, R]."""
    copies, height, width = known.shape
    robots = position.shape[1]
    parent = np.empty(height * width, dtype=np.int64)
    queue = np.empty(height * width, dtype=np.int64)
    frontier_labels = np.empty((height, width), dtype=np.int64)
    corner_labels = np.empty((height, width), dtype=np.int64)
    available = np.empty((height, width), dtype=np.bool_)
    moving_into = np.empty(robots, dtype=np.int64)
    for n in range(copies):
        regions = _label_regions(frontier[n], frontier_labels, queue)
        frontier_claimed = np.zeros(max(regions, 1), dtype=np.bool_)
        regions = _label_regions(corners[n], corner_labels, queue)
        corner_claimed = np.zeros(max(regions, 1), dtype=np.bool_)
        passable = known[n] == FREE
        for i in range(robots):
            passable[position[n, i, 0], position[n, i, 1]] = False
        for i in range(robots):
            row, col, heading = position[n, i, 0], position[n, i, 1], orientation[n, i]
            moving_into[i] = NO_FRONTIER
            # Its own cell is not passable either: the search starts there all the same.
            target = _team_target(known[n], passable, frontier[n], corners[n],
                                  frontier_labels, corner_labels, frontier_claimed,
                                  corner_claimed, available, row, col, heading, parent, queue)
            targets[n, i] = target
            if target == NO_FRONTIER:
                actions[n, i] = TURN_RIGHT
                continue
            action = _action_towards(known[n], parent, row, col, heading, target)
            if action == FORWARD:
                ahead = (row + _HEADING_ROW[heading]) * width + col + _HEADING_COL[heading]
                blocked = False
                for j in range(i):
                    blocked |= moving_into[j] == ahead
                if blocked:  # a lower-index teammate moves there this step
                    action = TURN_RIGHT
                else:
                    moving_into[i] = ahead
            actions[n, i] = action


def team_frontier_plan(known: np.ndarray, position: np.ndarray, orientation: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Greedy team actions and targets for a batch: ``known`` uint8 [N, H, W], ``position``
    int [N, R, 2] (row, col), ``orientation`` int [N, R]. Returns the actions, int64
    [N, R] (0 left, 1 forward, 2 right), and each robot's target cell, int64 [N, R, 2]
    (row, col; -1 where a robot has none)."""
    known = np.ascontiguousarray(known, dtype=np.uint8)
    position = np.ascontiguousarray(position, dtype=np.int64)
    actions = np.empty(position.shape[:2], dtype=np.int64)
    targets = np.empty(position.shape[:2], dtype=np.int64)
    frontier, corners = np.empty(known.shape, dtype=np.bool_), np.empty(known.shape, dtype=np.bool_)
    _mark_frontiers(known, frontier, corners)
    _plan_team(known, frontier, corners, position,
               np.ascontiguousarray(orientation, dtype=np.int64), actions, targets)
    width = known.shape[-1]
    cells = np.stack([targets // width, targets % width], axis=-1)
    cells[targets == NO_FRONTIER] = -1
    return actions, cells


class TeamFrontierPolicy(TensorDictModuleBase):
    """The greedy team explorer as a TensorDict policy, like a multi-agent actor.

    Reads ``known_map`` uint8 [*B, H, W], ``("agents", "position")`` long [*B, R, 2] and
    ``("agents", "orientation")`` long [*B, R] (a team's simulator keys: keep them with
    ``make_env(..., keep_raw=True)``) and writes ``("agents", "action")`` long [*B, R].
    Deterministic; it holds no parameters.
    """

    in_keys = ["known_map", (AGENTS, "position"), (AGENTS, "orientation")]
    out_keys = [(AGENTS, "action")]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        known = tensordict.get("known_map")
        position = tensordict.get((AGENTS, "position"))
        batch, robots = known.shape[:-2], position.shape[-2]
        actions, _ = team_frontier_plan(
            known.reshape(-1, *known.shape[-2:]).cpu().numpy(),
            position.reshape(-1, robots, 2).cpu().numpy(),
            tensordict.get((AGENTS, "orientation")).reshape(-1, robots).cpu().numpy(),
        )
        tensordict.set((AGENTS, "action"),
                       torch.from_numpy(actions).reshape(*batch, robots).to(known.device))
        return tensordict
