"""What every map must be: the checks a loaded map goes through, then its crop and padding.

Every loaded map, whatever its file format, is validated, then cropped to the building and
padded with :data:`~ccrl.env.maps.grid.DEFAULT_PADDING` unknown cells on every side (callers
never pad by hand). A bad map raises :class:`~ccrl.env.maps.grid.MapError` with a one-line
message naming the file and, where it applies, the 1-based row and column (for ``.txt``
files the row is the line of the file). The checks: the file holds at most
:data:`MAX_MAP_CELLS` cells (read from its header, before its cells); every cell is
0/128/255 (every character or pixel known); there is a free cell; no free cell touches an
unknown cell or the array edge through its 4 neighbours (the robot could leave the
building); the free cells form one 4-connected area (otherwise part of the map can never be
explored); there is room for the random obstacles and the agent (:func:`check_room`).
What a file of each format must hold to be read at all is checked by its reader
(:mod:`ccrl.env.maps.formats`).

Wall cells with no free cell among their 8 neighbours (the inside of walls thicker than one
cell) become unknown on load: a lidar beam stops at the first wall it meets, so such cells can
never be seen, and counting them would keep the exploration rate below 1 forever.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ccrl.env.maps.grid import (
    CELL_VALUES,
    DEFAULT_PADDING,
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    MapError,
    bounding_box,
    obstacle_candidates,
    reachable,
    touches,
)

#: The most cells (pixels) a map file may hold, 8192 x 8192: a thousand times the largest
#: bundled map, and every env copy keeps a map of it, so a larger one fills the memory
#: long before it trains. Checked from the file's header, before its cells are read.
MAX_MAP_CELLS = 8192 * 8192


def check_size(path: Path, shape: Sequence[int], what: str) -> None:
    """Raise :class:`MapError` if ``what`` (an array, an image) of ``shape`` in ``path``
    holds more than :data:`MAX_MAP_CELLS` cells; the readers call it with the header's shape."""
    if math.prod(shape) > MAX_MAP_CELLS:
        raise MapError(f"{path}: {what} of {' x '.join(map(str, shape))} is larger than a map "
                       f"may be ({MAX_MAP_CELLS} cells, 8192 x 8192)")


def map_from_array(
    array: np.ndarray,
    name: str = "array",
    source: str = "<array>",
    padding: int = DEFAULT_PADDING,
    num_obstacles: int = 4,
) -> GridMap:
    """Validate, crop and pad an in-memory ``[row, column]`` array of 0/128/255 cells.

    The same checks as for files apply; messages give 1-based rows and columns of ``array``.
    """
    return build_map(array, name, source, padding, num_obstacles, row_numbers=None)


def check_room(grid: np.ndarray, num_obstacles: int, source: str) -> None:
    """Raise :class:`MapError` unless ``num_obstacles`` random obstacles and the agent fit.

    An obstacle needs an all-free 3x3 neighbourhood and, once placed, rules out at most the 9
    candidates within Chebyshev distance 1 of it; so ``9 * (num_obstacles - 1) + 1``
    candidates guarantee room for the last one. The agent then needs one free cell left.
    """
    if num_obstacles < 0:
        raise ValueError(f"num_obstacles must be >= 0, got {num_obstacles}")
    grid = np.asarray(grid)
    free_cells = int(np.count_nonzero(grid == FREE))
    if free_cells - num_obstacles < 1:
        raise MapError(
            f"{source}: too small: {free_cells} free cells leave no room for the agent "
            f"after {num_obstacles} obstacles"
        )
    if num_obstacles == 0:
        return
    candidates = int(np.count_nonzero(obstacle_candidates(grid)))
    needed = 9 * (num_obstacles - 1) + 1
    if candidates < needed:
        raise MapError(
            f"{source}: too small for {num_obstacles} random obstacles: {candidates} free cells "
            f"with an all-free 3x3 neighbourhood, need {needed} (widen a room or use fewer obstacles)"
        )


def build_map(
    array: np.ndarray,
    name: str,
    source: str,
    padding: int,
    num_obstacles: int,
    row_numbers: Sequence[int] | None,
) -> GridMap:
    """``array`` checked, its unseen walls made unknown, cropped to the building and padded
    with ``padding`` unknown cells; messages name ``source`` and give 1-based rows and
    columns, a row as ``row_numbers[row]`` where given (the line of a text file)."""
    if padding < 0:
        raise ValueError(f"padding must be >= 0, got {padding}")

    def where(row: int, col: int) -> str:
        row_label = row_numbers[row] if row_numbers is not None else row + 1
        return f"row {row_label}, column {col + 1} (1-based)"

    cells = _as_cells(array, source, where)
    free = cells == FREE
    if not free.any():
        raise MapError(f"{source}: no free cell")

    # The padding stands for what lies beyond the array edge: outside too.
    leaks = free & touches(np.pad(cells == UNKNOWN, 1, constant_values=True), padded=True)
    if leaks.any():
        row, col = np.argwhere(leaks)[0]
        height, width = cells.shape
        for r, c in ((row - 1, col), (row, col - 1), (row, col + 1), (row + 1, col)):
            if not (0 <= r < height and 0 <= c < width):
                outside = "the map edge"
                break
            if cells[r, c] == UNKNOWN:
                outside = f"the outside cell at {where(r, c)}"
                break
        raise MapError(
            f"{source}: the free cell at {where(row, col)} touches {outside}, so the robot could leave "
            f"the building; close it with walls ({np.count_nonzero(leaks)} such free cells)"
        )

    unreachable = free & ~reachable(free, tuple(np.argwhere(free)[0]))
    if unreachable.any():
        start, lost = np.argwhere(free)[0], np.argwhere(unreachable)[0]
        raise MapError(
            f"{source}: the free cell at {where(*lost)} cannot be reached from the one at {where(*start)}; "
            f"free cells must form one 4-connected area so that the whole map can be explored"
        )

    seen_walls = (cells == OCCUPIED) & touches(free, diagonal=True)
    cells = np.where((cells == OCCUPIED) & ~seen_walls, UNKNOWN, cells).astype(np.uint8)

    check_room(cells, num_obstacles, source)

    rows, cols = bounding_box(cells != UNKNOWN)
    grid = np.pad(cells[rows, cols], padding, constant_values=UNKNOWN)
    grid = np.ascontiguousarray(grid, dtype=np.uint8)
    grid.flags.writeable = False
    return GridMap(grid=grid, name=name, source=source, padding=padding)


def _as_cells(array: np.ndarray, source: str, where) -> np.ndarray:
    """A fresh uint8 copy of ``array`` after checking its shape, dtype and values."""
    array = np.asarray(array)
    if array.ndim != 2 or array.size == 0:
        raise MapError(f"{source}: a map must be a non-empty 2-D array, got shape {array.shape}")
    if array.dtype.kind not in "ui":
        raise MapError(f"{source}: a map must hold integers 0/128/255, got dtype {array.dtype}")
    bad = ~np.isin(array, CELL_VALUES)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise MapError(
            f"{source}: value {array[row, col]} at {where(row, col)}; cells must be "
            f"0 free, 128 unknown or 255 occupied"
        )
    return array.astype(np.uint8)
