"""Compiled CPU kernels (numba) for the simulator's hot path.

They implement exactly the dynamics of the torch code in :mod:`ccrl.env.dynamics` and
:func:`ccrl.env.lidar.scan_torch` — the tests run both and compare bit for bit — but touch
each copy once per step instead of launching dozens of small tensor operations, which is
what bounds the torch path on a CPU. All arrays are numpy views of the env's tensors and
are updated in place.

Every copy plays one map of the env's pool (``map_index`` long [N] into the pool's
``extents`` long [M, 2], each map's own height and width): a beam ends at the edge of its
own map's array, so a map padded into a larger stack scans exactly as it does alone.

The per-robot arrays always carry the robot axis, ``[N, R, ...]`` (``position`` [N, R, 2],
``orientation`` and ``actions`` and ``collision`` [N, R], ``readings`` [N, R, B],
``trail`` [N, R, T, 2]; a one-robot env passes views with ``R = 1``); the known map,
its count and box are the copy's, shared by its robots. The loops over robots are inside
the kernels. A team's kernels (:func:`advance_team`, :func:`scan_team_copies`) also keep
each robot's marks: ``seen_by`` bool [N, R, H, W] (cells its beams met this episode),
``new_cells`` long [N, R] (of the last scan) and ``overlap_cells`` long [N], counted up
when a cell's second robot marks it, so no step looks at a whole map.
"""

from __future__ import annotations

import numba
import numpy as np

from ccrl.env.actions import FORWARD, HEADINGS, TURN_LEFT, TURN_RIGHT
from ccrl.env.lidar import NO_STOP
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN

_HEADING_ROW = np.array([d_row for d_row, _ in HEADINGS], dtype=np.int64)
_HEADING_COL = np.array([d_col for _, d_col in HEADINGS], dtype=np.int64)


@numba.njit(cache=True, nogil=True, inline="always")
def _scan_robot(n, i, ground_truth, known, position, orientation, rays, readings, known_cells,
                box, map_index, extents, team, marks, pending, pending_count):
    """Scan from robot ``i`` of copy ``n`` into the copy's known map, count and box.

    ``team``: also record robot ``i``'s marks (:func:`_mark`) and, instead of writing each
    newly seen cell into the known map, add it to ``pending`` (from ``pending_count`` on;
    returns the new count), which :func:`_reveal_pending` writes once every robot of the
    copy has scanned: so a cell that two robots reveal in one step is new to both. One
    robot's scan (``team`` False) writes at once and returns 0."""
    offsets, groups, lengths, distances, free_distance, max_range, stop_on_unknown = rays
    row0, col0, o = position[n, i, 0], position[n, i, 1], orientation[n, i]
    height, width = extents[map_index[n], 0], extents[map_index[n], 1]
    new_cells = 0
    top, left, bottom, right = box[n, 0], box[n, 1], box[n, 2], box[n, 3]
    for b in range(offsets.shape[1]):
        stop = NO_STOP
        reading = free_distance[o, b]
        for k in range(lengths[o, b]):
            group = groups[o, b, k]
            if group > stop:
                break
            r = row0 + offsets[o, b, k, 0]
            c = col0 + offsets[o, b, k, 1]
            if r < 0 or r >= height or c < 0 or c >= width:
                # Only a sampled beam that left the building gets here (k >= 1): it ends
                # at the last cell inside its map's array.
                reading = distances[o, b, k - 1]
                break
            truth = ground_truth[n, r, c]
            if team:
                if truth != UNKNOWN and _mark(n, i, r, c, known, marks):
                    pending[pending_count, 0], pending[pending_count, 1] = r, c
                    pending_count += 1
            elif known[n, r, c] == UNKNOWN and truth != UNKNOWN:
                known[n, r, c] = truth
                new_cells += 1
                top, bottom = min(top, r), max(bottom, r)
                left, right = min(left, c), max(right, c)
            if truth == OCCUPIED or (stop_on_unknown and truth != FREE):
                if stop == NO_STOP:
                    stop = group
                    reading = distances[o, b, k]
                else:
                    reading = min(reading, distances[o, b, k])
        readings[n, i, b] = min(reading / max_range, 1.0)
    if not team:
        known_cells[n] += new_cells
        box[n, 0], box[n, 1], box[n, 2], box[n, 3] = top, left, bottom, right
    return pending_count


@numba.njit(cache=True, nogil=True, inline="always")
def _mark(n, i, r, c, known, marks):
    """Robot ``i``'s beam met cell ``(r, c)`` of copy ``n``: the first time this episode,
    mark it as seen by ``i`` and count an overlap when ``i`` is its second robot. Returns
    whether the cell is new to ``i`` this step (unknown before the step: a team's scans
    write the known map after the step's last scan)."""
    seen_by, new_cells, overlap_cells = marks
    if seen_by[n, i, r, c]:
        return False  # seen in an earlier step, or by another of i's beams in this one
    seen_by[n, i, r, c] = True
    robots = 0
    for j in range(seen_by.shape[1]):
        robots += seen_by[n, j, r, c]
    if robots == 2:
        overlap_cells[n] += 1
    if known[n, r, c] != UNKNOWN:
        return False
    new_cells[n, i] += 1
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _reveal_pending(n, ground_truth, known, known_cells, box, pending, pending_count):
    """Write the cells a team's scans of copy ``n`` found (``pending[:pending_count]``, a
    cell once per robot that found it) into its known map, count and box."""
    top, left, bottom, right = box[n, 0], box[n, 1], box[n, 2], box[n, 3]
    for p in range(pending_count):
        r, c = pending[p, 0], pending[p, 1]
        if known[n, r, c] == UNKNOWN:
            known[n, r, c] = ground_truth[n, r, c]
            known_cells[n] += 1
            top, bottom = min(top, r), max(bottom, r)
            left, right = min(left, c), max(right, c)
    box[n, 0], box[n, 1], box[n, 2], box[n, 3] = top, left, bottom, right


@numba.njit(cache=True, nogil=True, inline="always")
def _scan_team(n, ground_truth, known, position, orientation, rays, readings, known_cells, box,
               map_index, extents, marks, pending):
    """Scan from every robot of copy ``n`` of a team, recording each robot's marks: its
    new cells of this step start from zero."""
    pending_count = 0
    for i in range(position.shape[1]):
        marks[1][n, i] = 0
        pending_count = _scan_robot(n, i, ground_truth, known, position, orientation, rays,
                                    readings, known_cells, box, map_index, extents, True, marks,
                                    pending, pending_count)
    _reveal_pending(n, ground_truth, known, known_cells, box, pending, pending_count)


def pending_cells(num_robots: int, rays) -> np.ndarray:
    """The scratch list a team's scan of one copy fills (long [R * B * L, 2]: every cell
    every beam of every robot can visit)."""
    offsets = rays[0]
    return np.empty((num_robots * offsets.shape[1] * offsets.shape[2], 2), dtype=np.int64)


@numba.njit(cache=True, nogil=True)
def _no_marks():
    """Stand-ins for the marks of a team, which one robot's scan never touches."""
    return (np.zeros((0, 0, 0, 0), dtype=np.bool_), np.zeros((0, 0), dtype=np.int64),
            np.zeros(0, dtype=np.int64)), np.zeros((0, 2), dtype=np.int64)


@numba.njit(cache=True, nogil=True, parallel=False)
def scan_copies(copies, ground_truth, known, position, orientation, rays, readings, known_cells,
                box, map_index, extents):
    """Scan from every robot of each copy listed in ``copies`` (fresh episodes)."""
    marks, pending = _no_marks()
    for k in range(copies.shape[0]):
        for i in range(position.shape[1]):
            _scan_robot(copies[k], i, ground_truth, known, position, orientation, rays, readings,
                        known_cells, box, map_index, extents, False, marks, pending, 0)


@numba.njit(cache=True, nogil=True, parallel=False)
def scan_team_copies(copies, ground_truth, known, position, orientation, rays, readings,
                     known_cells, box, map_index, extents, marks, pending):
    """:func:`scan_copies` for a team, recording the marks ``(seen_by, new_cells,
    overlap_cells)`` (bool [N, R, H, W], long [N, R], long [N]) as a step's scan does."""
    for k in range(copies.shape[0]):
        _scan_team(copies[k], ground_truth, known, position, orientation, rays, readings,
                   known_cells, box, map_index, extents, marks, pending)


@numba.njit(cache=True, nogil=True, inline="always")
def _blocked(n, i, actions, ground_truth, position, orientation):
    """Whether robot ``i``'s forward move collides: its target cell is not free, a teammate
    stands on it, or a teammate moves into it too (all from the poses before the step)."""
    r = position[n, i, 0] + _HEADING_ROW[orientation[n, i]]
    c = position[n, i, 1] + _HEADING_COL[orientation[n, i]]
    if ground_truth[n, r, c] != FREE:
        return True
    for j in range(actions.shape[1]):
        if j == i:
            continue
        if position[n, j, 0] == r and position[n, j, 1] == c:
            return True
        if (actions[n, j] == FORWARD and position[n, j, 0] + _HEADING_ROW[orientation[n, j]] == r
                and position[n, j, 1] + _HEADING_COL[orientation[n, j]] == c):
            return True
    return False


@numba.njit(cache=True, nogil=True, inline="always")
def _move(n, actions, ground_truth, position, orientation, step_count, trail, collision):
    """Turn or move every robot of copy ``n`` at once (a move that collides,
    :func:`_blocked`, leaves the robot in place) and record the trails."""
    max_steps = trail.shape[2] - 1
    robots = actions.shape[1]
    # Every collision first, from the poses before the step: the moves are simultaneous.
    for i in range(robots):
        collision[n, i] = actions[n, i] == FORWARD and _blocked(
            n, i, actions, ground_truth, position, orientation)
    step_count[n] += 1
    t = min(step_count[n], max_steps)
    for i in range(robots):
        o = orientation[n, i]
        a = actions[n, i]
        if a == FORWARD:
            if not collision[n, i]:
                position[n, i, 0] += _HEADING_ROW[o]
                position[n, i, 1] += _HEADING_COL[o]
        elif a == TURN_LEFT:
            orientation[n, i] = (o + 3) % 4
        elif a == TURN_RIGHT:
            orientation[n, i] = (o + 1) % 4
        trail[n, i, t, 0] = position[n, i, 0]
        trail[n, i, t, 1] = position[n, i, 1]


@numba.njit(cache=True, nogil=True, parallel=False)
def advance(actions, ground_truth, known, position, orientation, step_count, trail, rays,
            readings, known_cells, box, map_index, extents, collision):
    """One step of every copy, its robots all at once (:func:`_move`), then a scan, robot
    by robot, into the copy's one known map (beams pass teammates: any order will do)."""
    marks, pending = _no_marks()
    for n in range(actions.shape[0]):
        _move(n, actions, ground_truth, position, orientation, step_count, trail, collision)
        for i in range(actions.shape[1]):
            _scan_robot(n, i, ground_truth, known, position, orientation, rays, readings,
                        known_cells, box, map_index, extents, False, marks, pending, 0)


@numba.njit(cache=True, nogil=True, parallel=False)
def advance_team(actions, ground_truth, known, position, orientation, step_count, trail, rays,
                 readings, known_cells, box, map_index, extents, collision, teammate_collision,
                 marks, pending):
    """:func:`advance` for a team: also each robot's teammate collision (a collision into
    a free cell, so a teammate's) and its marks (:func:`scan_team_copies`)."""
    for n in range(actions.shape[0]):
        _move(n, actions, ground_truth, position, orientation, step_count, trail, collision)
        for i in range(actions.shape[1]):
            # A colliding robot stayed: its target is still ahead of it.
            o = orientation[n, i]
            teammate_collision[n, i] = collision[n, i] and ground_truth[
                n, position[n, i, 0] + _HEADING_ROW[o], position[n, i, 1] + _HEADING_COL[o]] == FREE
        _scan_team(n, ground_truth, known, position, orientation, rays, readings, known_cells,
                   box, map_index, extents, marks, pending)


@numba.njit(cache=True, nogil=True, inline="always")
def _pick_allowed(allowed, draw):
    """Index of the ``floor(draw * count)``-th True entry (see :func:`ccrl.env.episodes.pick_allowed`)."""
    count = 0
    for i in range(allowed.shape[0]):
        count += allowed[i]
    rank = min(np.int64(draw * count), count - 1)
    for i in range(allowed.shape[0]):
        if allowed[i]:
            if rank == 0:
                return i
            rank -= 1
    return 0


@numba.njit(cache=True, nogil=True)
def start_episodes(copies, map_index, base_grids, obstacle_cells, obstacle_counts, free_cells,
                   free_counts, draws, num_obstacles, ground_truth, known, position, orientation,
                   step_count, trail, known_cells, box):
    """Fresh episodes for ``copies``, each on its map ``map_index[n]`` of the pool (the
    :class:`~ccrl.env.map_pool.MapPool` tensors; only the first ``counts[m]`` entries of a
    map's cell lists are real): each obstacle on a uniformly drawn candidate whose 3x3
    neighbourhood is still free, then each robot in turn on a uniformly drawn free cell no
    robot before it took, heading drawn too; ``draws`` float64 [count, num_obstacles + 2R]
    (the obstacles', then a start cell and a heading per robot). The caller scans
    afterwards."""
    for k in range(copies.shape[0]):
        n = copies[k]
        m = map_index[n]
        candidates = obstacle_cells[m, : obstacle_counts[m]]
        free = free_cells[m, : free_counts[m]]
        ground_truth[n] = base_grids[m]
        known[n] = UNKNOWN
        allowed = np.ones(candidates.shape[0], dtype=np.bool_)
        for j in range(num_obstacles):
            chosen = _pick_allowed(allowed, draws[k, j])
            r, c = candidates[chosen, 0], candidates[chosen, 1]
            ground_truth[n, r, c] = OCCUPIED
            for q in range(candidates.shape[0]):
                if abs(candidates[q, 0] - r) <= 1 and abs(candidates[q, 1] - c) <= 1:
                    allowed[q] = False
        still_free = np.empty(free.shape[0], dtype=np.bool_)
        for q in range(free.shape[0]):
            still_free[q] = ground_truth[n, free[q, 0], free[q, 1]] == FREE
        for i in range(position.shape[1]):
            start = _pick_allowed(still_free, draws[k, num_obstacles + 2 * i])
            still_free[start] = False
            r, c = free[start, 0], free[start, 1]
            position[n, i, 0], position[n, i, 1] = r, c
            orientation[n, i] = np.int64(draws[k, num_obstacles + 2 * i + 1] * 4)
            trail[n, i, 0, 0], trail[n, i, 0, 1] = r, c
            if i == 0:
                box[n, 0], box[n, 1], box[n, 2], box[n, 3] = r, c, r, c
            else:
                box[n, 0], box[n, 1] = min(box[n, 0], r), min(box[n, 1], c)
                box[n, 2], box[n, 3] = max(box[n, 2], r), max(box[n, 3], c)
        known_cells[n] = 0
        step_count[n] = 0


# -- the size-adaptive state (see ccrl.env.transforms for the definitions and the torch path) --
@numba.njit(cache=True, inline="always")
def _resize_index(i, extent, size, centred):
    if not centred:
        return i * extent // size
    nearer = min(i, size - 1 - i)
    near = ((2 * nearer + 1) * extent) // (2 * size)
    return near if 2 * i <= size - 1 else extent - 1 - near


@numba.njit(cache=True, inline="always")
def _scaled_index(offset, extent, size):
    doubled = 2 * offset + 1
    if doubled < extent:
        index = (doubled * size) // (2 * extent)
    else:
        index = size - 1 - ((2 * extent - doubled) * size) // (2 * extent)
    return max(0, min(size - 1, index))


@numba.njit(cache=True, inline="always")
def _mark_index(offset, extent, size, paper):
    if paper and extent > 1:
        return (offset * size) // (extent - 1)
    return _scaled_index(offset, extent, size)


@numba.njit(cache=True, inline="always")
def _explored_crop(n, known, box, centred, gem):
    """``gem`` uint8 [H, W] <- copy ``n``'s explored box resized, 255 explored, 0 not."""
    height, width = gem.shape
    top, left = box[n, 0], box[n, 1]
    box_h, box_w = box[n, 2] - top + 1, box[n, 3] - left + 1
    gem_cols = np.empty(width, dtype=np.int64)
    for j in range(width):
        gem_cols[j] = left + _resize_index(j, box_w, width, centred)
    for i in range(height):
        src_r = top + _resize_index(i, box_h, height, centred)
        for j in range(width):
            gem[i, j] = 255 if known[n, src_r, gem_cols[j]] != UNKNOWN else 0


@numba.njit(cache=True, inline="always")
def _local_crop(n, known, row0, col0, lem):
    """``lem`` uint8 [H, W] <- copy ``n``'s known map around ``(row0, col0)``."""
    height, width = lem.shape
    map_h, map_w = known.shape[1], known.shape[2]
    for i in range(height):
        lem_r = row0 - height // 2 + i
        for j in range(width):
            lem_c = col0 - width // 2 + j
            inside = 0 <= lem_r < map_h and 0 <= lem_c < map_w
            lem[i, j] = known[n, lem_r, lem_c] if inside else UNKNOWN


@numba.njit(cache=True, inline="always")
def _mark_corner(n, row, col, box, height, width, mark, paper_mark):
    """Top-left output cell of the ``mark``-wide block that marks cell ``(row, col)`` of
    copy ``n`` in its GEM (it may lie outside: the block is cut at the edges)."""
    top, left = box[n, 0], box[n, 1]
    box_h, box_w = box[n, 2] - top + 1, box[n, 3] - left + 1
    return (_mark_index(row - top, box_h, height, paper_mark) - mark // 2,
            _mark_index(col - left, box_w, width, paper_mark) - mark // 2)


@numba.njit(cache=True, inline="always")
def _fill_block(gem, corner_r, corner_c, mark, value):
    height, width = gem.shape
    for i in range(max(corner_r, 0), min(corner_r + mark, height)):
        for j in range(max(corner_c, 0), min(corner_c + mark, width)):
            gem[i, j] = value


@numba.njit(cache=True, nogil=True, parallel=False)
def size_adaptive_state(known, position, box, mark, centred, paper_mark, out):
    """``out`` uint8 [N, 2, H, W] <- GEM (channel 0) and LEM (channel 1) of every copy."""
    height, width = out.shape[2], out.shape[3]
    for n in range(known.shape[0]):
        _explored_crop(n, known, box, centred, out[n, 0])
        _local_crop(n, known, position[n, 0], position[n, 1], out[n, 1])
        corner_r, corner_c = _mark_corner(n, position[n, 0], position[n, 1], box, height, width,
                                          mark, paper_mark)
        _fill_block(out[n, 0], corner_r, corner_c, mark, 128)


@numba.njit(cache=True, nogil=True, parallel=False)
def size_adaptive_team_state(known, position, box, mark, centred, paper_mark, teammate_mark,
                             out):
    """``out`` uint8 [N, R, 2, H, W] <- each robot's GEM and LEM (``position`` [N, R, 2]):
    the copy's GEM with the robot's own mark (128) over its teammates' (``teammate_mark``),
    and the LEM around the robot with its teammates' cells marked."""
    height, width = out.shape[3], out.shape[4]
    robots = position.shape[1]
    corners = np.empty((robots, 2), dtype=np.int64)
    for n in range(known.shape[0]):
        _explored_crop(n, known, box, centred, out[n, 0, 0])
        for i in range(1, robots):
            out[n, i, 0] = out[n, 0, 0]
        for i in range(robots):
            corners[i, 0], corners[i, 1] = _mark_corner(n, position[n, i, 0], position[n, i, 1],
                                                        box, height, width, mark, paper_mark)
        for i in range(robots):
            for j in range(robots):
                if j != i:
                    _fill_block(out[n, i, 0], corners[j, 0], corners[j, 1], mark, teammate_mark)
            _fill_block(out[n, i, 0], corners[i, 0], corners[i, 1], mark, 128)  # on top
            _local_crop(n, known, position[n, i, 0], position[n, i, 1], out[n, i, 1])
            for j in range(robots):
                r = position[n, j, 0] - position[n, i, 0] + height // 2
                c = position[n, j, 1] - position[n, i, 1] + width // 2
                if j != i and 0 <= r < height and 0 <= c < width:
                    out[n, i, 1, r, c] = teammate_mark
