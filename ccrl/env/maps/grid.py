"""The in-memory map type, its cell values, and the masks computed on a grid.

Cell values follow the paper: free 0, unknown 128 (outside the building), occupied 255.
Arrays are indexed ``[row, column]``; row grows downwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import torch

FREE = 0
UNKNOWN = 128
OCCUPIED = 255

#: Unknown cells added on every side on load, so that a 24x24 crop centred on any free
#: cell stays inside the array (half of the largest default crop).
DEFAULT_PADDING = 12

CELL_VALUES = (FREE, UNKNOWN, OCCUPIED)


class MapError(ValueError):
    """A map file or array that cannot be used; the message is one line naming the file."""


@dataclass(frozen=True)
class GridMap:
    """A padded ground-truth grid (uint8, values 0/128/255), its name and where it came from."""

    grid: np.ndarray
    name: str
    source: str
    padding: int = DEFAULT_PADDING

    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape

    @property
    def num_cells(self) -> int:
        """Free plus occupied cells: the denominator of the exploration rate."""
        return int(np.count_nonzero(self.grid != UNKNOWN))


def obstacle_candidates(grid: np.ndarray) -> np.ndarray:
    """Bool ``[H, W]`` mask of free cells whose whole 3x3 neighbourhood is free.

    These are the cells where a random single-cell obstacle may go. Cells on the array edge
    are never candidates (their neighbourhood leaves the array), so padding does not change
    the result.
    """
    free = np.pad(np.asarray(grid) == FREE, 1, constant_values=False)
    windows = np.lib.stride_tricks.sliding_window_view(free, (3, 3))
    return windows.all(axis=(-2, -1))


def explored_box(known: torch.Tensor) -> torch.Tensor:
    """(top, left, bottom, right), inclusive, of the cells of ``known`` that are not unknown:
    long [..., 4] from uint8 [..., H, W]. The simulator keeps it up to date as
    ``explored_box``; the GEM crops to it (:mod:`ccrl.env.transforms`)."""
    map_h, map_w = known.shape[-2:]
    explored = known != UNKNOWN
    rows, cols = explored.any(-1), explored.any(-2)
    return torch.stack(
        [_first_true(rows), _first_true(cols), map_h - 1 - _first_true(rows.flip(-1)),
         map_w - 1 - _first_true(cols.flip(-1))],
        dim=-1,
    )


def _first_true(mask: torch.Tensor) -> torch.Tensor:
    return mask.byte().argmax(-1)


def inner_shape(grid: np.ndarray) -> tuple[int, int]:
    """(rows, columns) of the bounding box of the free cells: the map's size "inside" its walls."""
    rows, cols = bounding_box(np.asarray(grid) == FREE)
    return int(rows.stop - rows.start), int(cols.stop - cols.start)


# --------------------------------------------------------------------------------------------
# Masks: neighbours, 4-connected areas, bounding boxes


def touches(mask: np.ndarray, *, padded: bool = False, diagonal: bool = False) -> np.ndarray:
    """Cells with a 4-neighbour (8 with ``diagonal``) in ``mask``.

    With ``padded`` the mask already carries a one-cell border (what lies beyond the edge).
    """
    if not padded:
        mask = np.pad(mask, 1, constant_values=False)
    windows = np.lib.stride_tricks.sliding_window_view(mask, (3, 3))
    neighbourhood = np.ones((3, 3), bool) if diagonal else np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], bool)
    neighbourhood[1, 1] = False
    return (windows & neighbourhood).any(axis=(-2, -1))


def reachable(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Free cells 4-connected to ``start``: a compiled breadth-first fill, since a ROS map
    of a whole floor (2000x2000 cells) took 22 s in a Python loop."""
    return _flood_fill(np.ascontiguousarray(free, dtype=np.bool_), start[0], start[1])


@numba.njit(cache=True, nogil=True)
def _flood_fill(free, row0, col0):
    height, width = free.shape
    reached = np.zeros_like(free)
    queue = np.empty((free.sum() + 1, 2), dtype=np.int64)
    reached[row0, col0] = True
    queue[0, 0], queue[0, 1] = row0, col0
    head, tail = 0, 1
    while head < tail:
        row, col = queue[head, 0], queue[head, 1]
        head += 1
        for r, c in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
            if 0 <= r < height and 0 <= c < width and free[r, c] and not reached[r, c]:
                reached[r, c] = True
                queue[tail, 0], queue[tail, 1] = r, c
                tail += 1
    return reached


def bounding_box(mask: np.ndarray) -> tuple[slice, slice]:
    """(rows, columns) slices of the smallest box holding every true cell of ``mask``."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)
