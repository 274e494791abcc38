"""Real maps at a coarser grid: pixels grouped into cells of a chosen size, then closed.

An image with a ROS yaml can be loaded at a coarser grid than one cell per pixel:
``cell_size`` (metres) over the yaml's ``resolution`` (metres per pixel) gives the pixels
per cell side (:func:`cell_factor`), :func:`resample_occupancy` groups the pixels into
cells by where a robot one cell wide can be, and :func:`close_building` then closes the
building, so that the checks of :mod:`ccrl.env.maps.checks` pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from ccrl.env.maps.formats import Resolution
from ccrl.env.maps.grid import FREE, OCCUPIED, UNKNOWN, MapError, reachable, touches


def resample_occupancy(cells: np.ndarray, factor: float) -> np.ndarray:
    """Group ``[row, column]`` cells of 0/128/255 into coarser cells ``factor`` (>= 1) times
    as wide (pixels of ``r`` metres into cells of ``c = factor * r`` metres), by where a
    robot one cell wide can be.

    The grid starts at the array's top-left corner; coarse cell ``(i, j)`` covers fine
    coordinates ``[i, i + 1) * factor`` by ``[j, j + 1) * factor``. The robot is a square
    of ``s = ceil(factor)`` fine cells a side (the smallest whole number of pixels that is
    at least one cell wide); a *pose* is a place for it where all ``s * s`` cells under it
    are free. Each pose belongs to the coarse cell that holds its centre. Then:

    1. A coarse cell is free when it holds at least one pose and its poses form one
       4-connected set through poses of the same cell.
    2. Where two 4-adjacent free cells have no pair of adjacent poses between them, the one
       with fewer poses becomes a wall (ties: the lower or the right one).
    3. Every other cell is a wall (occupied) if it holds any free or occupied fine cell,
       else unknown.

    What this guarantees. Walls: by 1 and 2, the poses of a 4-connected area of free
    coarse cells are all connected, so free cells that a wall of any thickness separates,
    one fine cell thin included, never touch. Doors and corridors: a straight passage at
    least one cell wide (``s`` fine cells) holds a line of connected poses through it, so
    the cells along that line are free and adjacent and the passage stays open, at every
    alignment with the grid; a narrower one holds no pose and closes, as it should for a
    robot that cannot pass. A room keeps its width to within a cell, and a wall thinner
    than a cell becomes a wall cell beside the free ones (:func:`close_building` adds it
    where the free cells took the wall's own cell). The result has ``floor((n - 0.5) / factor) + 1`` rows for ``n``
    input rows, likewise columns; :func:`close_building` then makes it a valid map.
    """
    cells = np.asarray(cells)
    if cells.ndim != 2 or cells.size == 0:
        raise ValueError(f"cells must be a non-empty 2-D array, got shape {cells.shape}")
    if not factor >= 1:
        raise ValueError(f"factor must be >= 1 (cells no finer than the pixels), got {factor}")
    side = math.ceil(factor - 1e-9)
    shape = tuple(int(np.floor((n - 0.5) / factor)) + 1 for n in cells.shape)
    poses = _robot_poses(cells == FREE, side)
    # The coarse row (column) of a pose's centre, from its top row (left column) p: p + s/2.
    pose_rows = np.floor((np.arange(poses.shape[0]) + side / 2) / factor).astype(np.int64)
    pose_cols = np.floor((np.arange(poses.shape[1]) + side / 2) / factor).astype(np.int64)
    free = _cells_with_connected_poses(poses, pose_rows, pose_cols, *shape)
    touched = _blocks_holding(cells != UNKNOWN, factor)
    return np.select([free, touched], [FREE, OCCUPIED], default=UNKNOWN).astype(np.uint8)


def resample_building(cells: np.ndarray, factor: float) -> ClosedBuilding:
    """A real map's pixels as a closed building of cells ``factor`` pixels wide:
    :func:`resample_occupancy`, then :func:`close_building`."""
    return close_building(resample_occupancy(cells, factor))


@dataclass(frozen=True)
class ClosedBuilding:
    """What :func:`close_building` did to a grid of cells."""

    cells: np.ndarray
    #: 4-connected free areas turned unknown, and their cells: the robot cannot reach them.
    dropped_areas: int
    dropped_cells: int
    #: Unknown cells turned to walls where free space met unknown space or the edge.
    walls_added: int

    def summary(self) -> str:
        kept = int(np.count_nonzero(self.cells == FREE))
        parts = [f"kept the largest free area ({kept} cells)"]
        if self.dropped_areas:
            parts.append(f"dropped {self.dropped_areas} smaller free area(s) "
                         f"({self.dropped_cells} cells) that it does not reach")
        if self.walls_added:
            parts.append(f"closed the building with {self.walls_added} wall cell(s) where "
                         "free space met unknown space")
        return "; ".join(parts)


def close_building(cells: np.ndarray) -> ClosedBuilding:
    """``cells`` (0/128/255) as one closed building: the largest 4-connected free area
    kept, every other free area made unknown, and every unknown 4-neighbour of a free cell
    made a wall, the array's edge counting as unknown (the result is one cell larger on
    each side where a free cell lay on the edge). What a resampled real map needs before
    the map checks, which it then passes whenever it has room for the obstacles."""
    cells = np.asarray(cells, dtype=np.uint8)
    free = cells == FREE
    areas = _free_areas(free)
    dropped_cells = 0
    if areas:
        largest = max(areas, key=lambda area: int(area.sum()))
        dropped = free & ~largest
        dropped_cells = int(dropped.sum())
        cells = np.where(dropped, UNKNOWN, cells).astype(np.uint8)
    edge = [int(free[0].any() or free[:, 0].any()), int(free[-1].any() or free[:, -1].any())]
    cells = np.pad(cells, [edge, edge], constant_values=UNKNOWN)
    opening = (cells == UNKNOWN) & touches(cells == FREE)
    cells = np.where(opening, OCCUPIED, cells).astype(np.uint8)
    return ClosedBuilding(cells, max(len(areas) - 1, 0), dropped_cells, int(opening.sum()))


def _robot_poses(free: np.ndarray, side: int) -> np.ndarray:
    """``poses[i, j]``: the ``side x side`` square with top-left cell ``(i, j)`` is all free."""
    if free.shape[0] < side or free.shape[1] < side:
        return np.zeros((0, 0), dtype=np.bool_)
    blocked = np.pad(np.cumsum(np.cumsum(~free, axis=0), axis=1), [(1, 0), (1, 0)])
    inside = (blocked[side:, side:] - blocked[:-side, side:] - blocked[side:, :-side]
              + blocked[:-side, :-side])
    return np.ascontiguousarray(inside == 0)


def _blocks_holding(mask: np.ndarray, factor: float) -> np.ndarray:
    """Whether each coarse cell covers a true fine cell of ``mask``; a fine cell belongs to
    the coarse cell that holds its centre."""
    for axis in (0, 1):
        size = mask.shape[axis]
        block = np.floor((np.arange(size) + 0.5) / factor).astype(np.int64)
        starts = np.flatnonzero(np.diff(block, prepend=-1))  # factor >= 1: no block is empty
        mask = np.logical_or.reduceat(mask, starts, axis=axis)
    return mask


@numba.njit(cache=True, nogil=True)
def _cells_with_connected_poses(poses, pose_rows, pose_cols, rows, cols):
    """Rules 1 and 2 of :func:`resample_occupancy`: the free coarse cells."""
    height, width = poses.shape
    # Union-find over poses, joined only to neighbours in the same coarse cell (rule 1).
    parent = np.arange(height * width)

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    # Coarse neighbours with a pair of adjacent poses between them (rule 2).
    linked_right = np.zeros((rows, cols), dtype=np.bool_)
    linked_down = np.zeros((rows, cols), dtype=np.bool_)
    for i in range(height):
        for j in range(width):
            if not poses[i, j]:
                continue
            r, c = pose_rows[i], pose_cols[j]
            for di, dj in ((1, 0), (0, 1)):
                ni, nj = i + di, j + dj
                if ni >= height or nj >= width or not poses[ni, nj]:
                    continue
                nr, nc = pose_rows[ni], pose_cols[nj]
                if nr == r and nc == c:
                    a, b = root(i * width + j), root(ni * width + nj)
                    if a != b:
                        parent[a] = b
                elif nr == r:
                    linked_right[r, c] = True
                else:
                    linked_down[r, c] = True
    count = np.zeros((rows, cols), dtype=np.int64)
    first_root = np.full((rows, cols), -1, dtype=np.int64)
    split = np.zeros((rows, cols), dtype=np.bool_)
    for i in range(height):
        for j in range(width):
            if poses[i, j]:
                r, c, k = pose_rows[i], pose_cols[j], root(i * width + j)
                count[r, c] += 1
                if first_root[r, c] == -1:
                    first_root[r, c] = k
                elif first_root[r, c] != k:
                    split[r, c] = True
    free = (count > 0) & ~split
    # Rule 2: one pass suffices, since making a cell a wall never breaks another pair.
    for r in range(rows):
        for c in range(cols):
            for nr, nc, linked in ((r, c + 1, linked_right[r, c]), (r + 1, c, linked_down[r, c])):
                if nr < rows and nc < cols and free[r, c] and free[nr, nc] and not linked:
                    if count[r, c] < count[nr, nc]:
                        free[r, c] = False
                    else:
                        free[nr, nc] = False
    return free


def _free_areas(free: np.ndarray) -> list[np.ndarray]:
    """The 4-connected areas of ``free``, each as a mask."""
    areas, left = [], free.copy()
    while left.any():
        area = reachable(left, tuple(np.argwhere(left)[0]))
        areas.append(area)
        left &= ~area
    return areas


# --------------------------------------------------------------------------------------------
# Resolution: pixels to cells


def cell_factor(cell_size: float, resolution: Resolution | None, path: Path) -> float:
    """Pixels per cell side for cells of ``cell_size`` metres; integral when it nearly is,
    so that 0.15 m over 0.05 m/px (2.9999999999999996 in floating point) groups 3 pixels."""
    if resolution is None:
        raise MapError(f"{path}: a cell size needs a ROS yaml with the image's resolution (metres per pixel)")
    if resolution.value is None:
        raise MapError(f"{resolution.yaml_path}: no 'resolution' (metres per pixel), which a cell size needs")
    value = resolution.metres
    if value is None:
        raise MapError(
            f"{resolution.yaml_path}: resolution must be a positive number of metres per pixel, "
            f"got {resolution.value!r}"
        )
    factor = cell_size / value
    if abs(factor - round(factor)) < 1e-9 * factor:
        factor = float(round(factor))
    if factor < 1:
        raise MapError(
            f"{resolution.yaml_path}: cell size {cell_size:g} m is finer than the map's resolution "
            f"{value:g} m per pixel; use a cell size of at least {value:g} m"
        )
    return factor
