"""Ground-truth occupancy maps: the one in-memory map type, loaders and validation.

Cell values follow the paper: free 0, unknown 128 (outside the building), occupied 255.
Arrays are indexed ``[row, column]``; row grows downwards.

A map is given either as a bundled name (``"train/l1_loop"``, see :func:`bundled_map_names`)
or as a file; the loader is chosen by suffix:

``.txt``
    ``#`` wall, ``.`` free, space or ``?`` outside; one row per line. Lines starting with
    ``;`` are comments. Blank lines at the end are ignored. A row shorter than the longest one
    is completed with outside cells, because editors drop trailing spaces; that is only an
    error ("ragged rows") when it leaves a free cell open to the outside.
``.png`` / ``.pgm``
    Read as 8-bit grayscale. With a ROS map_server ``.yaml`` (same stem beside the image, or
    given explicitly) the pixels are classified by its ``negate``, ``occupied_thresh`` and
    ``free_thresh``; without one, the pixels must be exactly 0, 128 or 255 (the paper's cell
    values).
``.yaml`` / ``.yml``
    A ROS map_server description; loads the ``image`` it names (relative to the yaml).
``.npy``
    A 2-D integer array already holding 0/128/255.

An image with a yaml can be loaded at a coarser grid than one cell per pixel: ``cell_size``
(metres) groups the pixels into cells by :func:`resample_occupancy`, using the yaml's
``resolution`` (metres per pixel), and :func:`close_building` then closes the building.

Every loaded map is validated, then cropped to the building and padded with
:data:`DEFAULT_PADDING` unknown cells on every side (callers never pad by hand). A bad map
raises :class:`MapError` with a one-line message naming the file and, where it applies, the
1-based row and column (for ``.txt`` files the row is the line of the file). The checks:
the file is readable and of a supported kind; every cell is 0/128/255 (every character or
pixel known); there is a free cell; no free cell touches an unknown cell or the array edge
through its 4 neighbours (the robot could leave the building); the free cells form one
4-connected area (otherwise part of the map can never be explored); there is room for the
random obstacles and the agent (:func:`check_room`).

Wall cells with no free cell among their 8 neighbours (the inside of walls thicker than one
cell) become unknown on load: a lidar beam stops at the first wall it meets, so such cells can
never be seen, and counting them would keep the exploration rate below 1 forever.
"""

from __future__ import annotations

import importlib.resources
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numba
import numpy as np
import torch
import yaml
from PIL import Image, UnidentifiedImageError

FREE = 0
UNKNOWN = 128
OCCUPIED = 255

#: Unknown cells added on every side on load, so that a 24x24 crop centred on any free
#: cell stays inside the array (half of the largest default crop).
DEFAULT_PADDING = 12

_CELL_VALUES = (FREE, UNKNOWN, OCCUPIED)
_TEXT_CELLS = {"#": OCCUPIED, ".": FREE, " ": UNKNOWN, "?": UNKNOWN}
_TEXT_COMMENT = ";"
_IMAGE_SUFFIXES = (".png", ".pgm")
_YAML_SUFFIXES = (".yaml", ".yml")
#: Suffixes that hold a map by themselves; a yaml is a description of an image.
_MAP_SUFFIXES = (".txt", *_IMAGE_SUFFIXES, ".npy")
_SUPPORTED_SUFFIXES = (*_MAP_SUFFIXES, *_YAML_SUFFIXES)


#: The most cells (pixels) a map file may hold, 8192 x 8192: a thousand times the largest
#: bundled map, and every env copy keeps a map of it, so a larger one fills the memory
#: long before it trains. Checked from the file's header, before its cells are read.
MAX_MAP_CELLS = 8192 * 8192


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


# --------------------------------------------------------------------------------------------
# Public entry points


def load_map(
    spec: str | os.PathLike[str] | GridMap,
    *,
    yaml_path: str | os.PathLike[str] | None = None,
    padding: int = DEFAULT_PADDING,
    num_obstacles: int = 4,
    cell_size: float | None = None,
) -> GridMap:
    """Load, validate and pad one map.

    ``spec`` is a bundled name (``"train/l1_loop"``), a file path, or a :class:`GridMap`
    (returned unchanged). ``yaml_path`` gives the ROS map_server description of an image
    explicitly; without it a ``.yaml`` with the image's stem beside it is used if present.
    ``num_obstacles`` is the number of random single-cell obstacles the map must have room
    for (see :func:`check_room`). ``cell_size`` (metres, > 0) resamples the pixels to cells
    of that size by :func:`resample_occupancy` and closes the building
    (:func:`close_building`; ``ccrl-map convert`` reports what that changed); it needs a
    yaml with a ``resolution`` no coarser than the cell. ``None`` keeps one cell per pixel. Error messages of a resampled
    map give cell rows and columns and name the file with its cell size.
    """
    if isinstance(spec, GridMap):
        return spec
    if cell_size is not None and not cell_size > 0:
        raise ValueError(f"cell_size must be > 0 metres, got {cell_size}")
    path, name = _map_file(spec, yaml_path)
    cells, row_numbers, resolution = _read_cells(path, yaml_path)
    source = str(path)
    if cell_size is not None:
        cells = resample_building(cells, _cell_factor(cell_size, resolution, path)).cells
        row_numbers, source = None, f"{path} at {cell_size:g} m cells"
    return _build_map(cells, name, source, padding, num_obstacles, row_numbers)


def read_occupancy(
    spec: str | os.PathLike[str], *, yaml_path: str | os.PathLike[str] | None = None
) -> tuple[np.ndarray, float | None]:
    """The cells of a map file as read, before validation, cropping and padding, and the
    yaml's ``resolution`` (metres per pixel; ``None`` without a yaml or a valid resolution).

    For an image with a yaml these are its pixels classified 0/128/255. Raises
    :class:`MapError` for a file that cannot be read.
    """
    path, _ = _map_file(spec, yaml_path)
    cells, _, resolution = _read_cells(path, yaml_path)
    return cells, None if resolution is None else resolution.metres


def read_resampled(
    spec: str | os.PathLike[str], cell_size: float, *, yaml_path: str | os.PathLike[str] | None = None
) -> ClosedBuilding:
    """The cells a ROS map gives at ``cell_size`` metres, before validation, cropping and
    padding, with what closing the building changed (what :func:`load_map` loads)."""
    path, _ = _map_file(spec, yaml_path)
    cells, _, resolution = _read_cells(path, yaml_path)
    return resample_building(cells, _cell_factor(cell_size, resolution, path))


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
    opening = (cells == UNKNOWN) & _touches(cells == FREE)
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
        area = _reachable(left, tuple(np.argwhere(left)[0]))
        areas.append(area)
        left &= ~area
    return areas


def load_maps(
    specs: Iterable[str | os.PathLike[str] | GridMap],
    *,
    padding: int = DEFAULT_PADDING,
    num_obstacles: int = 4,
) -> list[GridMap]:
    """:func:`load_map` for each spec, in order."""
    if isinstance(specs, (str, os.PathLike, GridMap)):
        # A lone string would otherwise be loaded character by character.
        raise TypeError(f"load_maps takes a list of map specs, got a single spec {specs!r}; use load_map")
    return [load_map(spec, padding=padding, num_obstacles=num_obstacles) for spec in specs]


def bundled_map_names() -> list[str]:
    """Names of the maps shipped with the package, sorted (``"test/t1_small_office"``, ...)."""
    return sorted(_bundled_paths())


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
    return _build_map(array, name, source, padding, num_obstacles, row_numbers=None)


def obstacle_candidates(grid: np.ndarray) -> np.ndarray:
    """Bool ``[H, W]`` mask of free cells whose whole 3x3 neighbourhood is free.

    These are the cells where a random single-cell obstacle may go. Cells on the array edge
    are never candidates (their neighbourhood leaves the array), so padding does not change
    the result.
    """
    free = np.pad(np.asarray(grid) == FREE, 1, constant_values=False)
    windows = np.lib.stride_tricks.sliding_window_view(free, (3, 3))
    return windows.all(axis=(-2, -1))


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
    rows, cols = _bounding_box(np.asarray(grid) == FREE)
    return int(rows.stop - rows.start), int(cols.stop - cols.start)


def map_to_text(grid: np.ndarray) -> str:
    """The building (unknown border cropped) in the ``.txt`` format, without trailing spaces.

    Loading the result gives the same map back.
    """
    grid = np.asarray(grid)
    rows, cols = _bounding_box(grid != UNKNOWN)
    # Reversed so that the first spelling of a value wins: a space, not '?', for outside.
    to_char = {value: char for char, value in reversed(_TEXT_CELLS.items())}
    lines = ["".join(to_char[int(v)] for v in row).rstrip() for row in grid[rows, cols]]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Finding map files


@lru_cache(maxsize=1)
def _bundled_dir() -> Path:
    try:
        root = importlib.resources.files("ccrl.bundled_maps")
    except ModuleNotFoundError:
        root = None
    # Only a real directory can be globbed and handed to Pillow; zipped installs fall through.
    if isinstance(root, Path) and root.is_dir():
        return root
    return Path(__file__).resolve().parent.parent / "maps"


@lru_cache(maxsize=1)
def _bundled_paths() -> dict[str, Path]:
    root = _bundled_dir()
    paths = {}
    for path in sorted(root.rglob("*")):
        if path.is_file() and path.suffix.lower() in _MAP_SUFFIXES:
            paths[path.relative_to(root).with_suffix("").as_posix()] = path
    return paths


def _resolve(spec: str | os.PathLike[str]) -> tuple[Path, str]:
    """(file, map name): bundled names win for suffix-less strings, as no map file lacks a suffix."""
    if isinstance(spec, str) and spec in _bundled_paths():
        return _bundled_paths()[spec], spec
    try:
        path = Path(spec)
    except TypeError:
        raise TypeError(f"a map spec is a bundled name, a path or a GridMap, got {spec!r}") from None
    # A name such as heldout/corridors-d0.8-s7-0000 has no file suffix, only a dot in it.
    if isinstance(spec, str) and path.suffix.lower() not in _SUPPORTED_SUFFIXES \
            and not path.exists():
        raise MapError(f"{spec}: no such map file or bundled map (bundled: {', '.join(bundled_map_names())})")
    return path, path.stem


def _map_file(spec: str | os.PathLike[str], yaml_path: str | os.PathLike[str] | None) -> tuple[Path, str]:
    """(existing map file of a supported kind, map name)."""
    path, name = _resolve(spec)
    suffix = path.suffix.lower()
    if yaml_path is not None and suffix not in _IMAGE_SUFFIXES:
        raise MapError(f"{path}: a yaml description applies only to {'/'.join(_IMAGE_SUFFIXES)} images")
    if suffix not in _SUPPORTED_SUFFIXES:
        raise MapError(
            f"{path}: unsupported map file suffix {repr(suffix) if suffix else '(none)'}; "
            f"supported: {', '.join(_SUPPORTED_SUFFIXES)}"
        )
    if not path.is_file():
        raise MapError(f"{path}: no such map file")
    return path, name


def _sidecar_yaml(image_path: Path) -> Path | None:
    for suffix in _YAML_SUFFIXES:
        candidate = image_path.with_suffix(suffix)
        if candidate.is_file():
            return candidate
    return None


# --------------------------------------------------------------------------------------------
# File readers: each returns the raw cell array (before validation)


def _read_cells(
    path: Path, yaml_path: str | os.PathLike[str] | None
) -> tuple[np.ndarray, list[int] | None, _Resolution | None]:
    """The raw cell array of a map file, for text the file line of each cell row, and the
    yaml's resolution where there is a yaml."""
    suffix = path.suffix.lower()
    if suffix == ".txt":
        return (*_read_text(path), None)
    if suffix == ".npy":
        return _read_npy(path), None, None
    if suffix in _YAML_SUFFIXES:
        description = _read_ros_yaml(path)
        if "image" not in description:
            raise MapError(f"{path}: the yaml names no 'image'")
        cells = _read_ros_image(_image_named_by(description, path), description, path)
        return cells, None, _Resolution(description.get("resolution"), path)
    yaml_path = _sidecar_yaml(path) if yaml_path is None else Path(yaml_path)
    if yaml_path is None:
        return _read_plain_image(path), None, None
    description = _read_ros_yaml(yaml_path)
    if "image" in description and _image_named_by(description, yaml_path).resolve() != path.resolve():
        raise MapError(f"{yaml_path}: names image {description['image']!r}, not {path.name!r} that it came with")
    return _read_ros_image(path, description, yaml_path), None, _Resolution(description.get("resolution"), yaml_path)


def _read_text(path: Path) -> tuple[np.ndarray, list[int]]:
    """Cells and, for each cell row, its 1-based line in the file (comments are skipped)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise MapError(f"{path}: cannot read: {_one_line(error)}") from None
    lines = [line.rstrip("\r") for line in text.split("\n")]
    rows, row_numbers = [], []
    for line_number, line in enumerate(lines, start=1):
        if line.startswith(_TEXT_COMMENT):
            continue
        for column, char in enumerate(line, start=1):
            if char not in _TEXT_CELLS:
                raise MapError(
                    f"{path}: unknown character {char!r} at row {line_number}, column {column} (1-based); "
                    f"use '#' wall, '.' free, ' ' or '?' outside"
                )
        rows.append(line)
        row_numbers.append(line_number)
    while rows and not rows[-1]:
        rows.pop()
        row_numbers.pop()
    if not rows:
        raise MapError(f"{path}: no map rows")

    width = max(len(row) for row in rows)
    cells = np.full((len(rows), width), UNKNOWN, dtype=np.uint8)
    filled_in = np.ones_like(cells, dtype=bool)
    for index, row in enumerate(rows):
        cells[index, : len(row)] = [_TEXT_CELLS[char] for char in row]
        filled_in[index, : len(row)] = False
    _check_ragged_rows(cells, filled_in, [len(row) for row in rows], row_numbers, path)
    return cells, row_numbers


def _check_ragged_rows(
    cells: np.ndarray, filled_in: np.ndarray, lengths: list[int], row_numbers: list[int], path: Path
) -> None:
    """Fail if a cell added to complete a short row touches a free cell."""
    exposed = (cells == FREE) & _touches(filled_in)
    if not exposed.any():
        return
    row, col = np.argwhere(exposed)[0]
    height, width = cells.shape
    short = next(
        r for r, c in ((row, col + 1), (row - 1, col), (row + 1, col)) if 0 <= r < height and c < width and filled_in[r, c]
    )
    raise MapError(
        f"{path}: ragged rows: row {row_numbers[short]} has {lengths[short]} characters, fewer than the "
        f"longest row ({cells.shape[1]}), which leaves the free cell at row {row_numbers[row]}, "
        f"column {col + 1} (1-based) open to the outside"
    )


def _check_cells(path: Path, shape: Sequence[int], what: str) -> None:
    if math.prod(shape) > MAX_MAP_CELLS:
        raise MapError(f"{path}: {what} of {' x '.join(map(str, shape))} is larger than a map "
                       f"may be ({MAX_MAP_CELLS} cells, 8192 x 8192)")


def _read_npy(path: Path) -> np.ndarray:
    headers = {(1, 0): np.lib.format.read_array_header_1_0,
               (2, 0): np.lib.format.read_array_header_2_0}
    try:
        with path.open("rb") as file:
            version = np.lib.format.read_magic(file)
            shape = headers[version](file)[0] if version in headers else None
    except (OSError, ValueError) as error:
        raise MapError(f"{path}: cannot read as .npy: {_one_line(error)}") from None
    if shape is None:
        raise MapError(f"{path}: .npy format version {version} is not supported (save the "
                       "array with numpy.save)")
    _check_cells(path, shape, "an array")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise MapError(f"{path}: cannot read as .npy: {_one_line(error)}") from None


def _read_gray_image(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as image:  # reads the header only; convert() decodes
            _check_cells(path, image.size[::-1], "an image")
            if image.mode.startswith(("I", "F")):
                raise MapError(f"{path}: {image.mode} images are not supported; save it as 8-bit grayscale")
            return np.asarray(image.convert("L"))
    except (OSError, UnidentifiedImageError, Image.DecompressionBombError) as error:
        raise MapError(f"{path}: cannot read image: {_one_line(error)}") from None


def _read_plain_image(path: Path) -> np.ndarray:
    pixels = _read_gray_image(path)
    bad = ~np.isin(pixels, _CELL_VALUES)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise MapError(
            f"{path}: pixel value {pixels[row, col]} at row {row + 1}, column {col + 1} (1-based); "
            f"without a ROS .yaml beside it an image must use only 0 free, 128 unknown, 255 occupied"
        )
    return pixels


def _read_ros_yaml(path: Path) -> dict:
    try:
        description = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise MapError(f"{path}: cannot read yaml: {_one_line(error)}") from None
    if not isinstance(description, dict):
        raise MapError(f"{path}: not a ROS map_server yaml (expected a mapping)")
    missing = [key for key in ("negate", "occupied_thresh", "free_thresh") if key not in description]
    if missing:
        raise MapError(f"{path}: missing {', '.join(missing)}")
    if description["negate"] not in (0, 1):
        raise MapError(f"{path}: negate must be 0 or 1, got {description['negate']!r}")
    for key in ("occupied_thresh", "free_thresh"):
        value = description[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
            raise MapError(f"{path}: {key} must be a number in [0, 1], got {value!r}")
    if description["free_thresh"] > description["occupied_thresh"]:
        raise MapError(f"{path}: free_thresh exceeds occupied_thresh")
    if description.get("mode", "trinary") not in ("trinary", "scale"):
        raise MapError(f"{path}: mode {description['mode']!r} is not supported (use trinary)")
    return description


def _image_named_by(description: dict, yaml_path: Path) -> Path:
    image = Path(str(description["image"]))
    return image if image.is_absolute() else yaml_path.parent / image


def _read_ros_image(image_path: Path, description: dict, yaml_path: Path) -> np.ndarray:
    """Classify pixels as ROS map_server does in trinary mode (``scale`` shades become unknown)."""
    if not image_path.is_file():
        raise MapError(f"{yaml_path}: image {str(image_path)!r} not found")
    pixels = _read_gray_image(image_path).astype(np.float64)
    occupancy = pixels / 255.0 if description["negate"] else (255.0 - pixels) / 255.0
    cells = np.full(pixels.shape, UNKNOWN, dtype=np.uint8)
    cells[occupancy > description["occupied_thresh"]] = OCCUPIED
    cells[occupancy < description["free_thresh"]] = FREE
    return cells


# --------------------------------------------------------------------------------------------
# Resolution: pixels to cells


@dataclass(frozen=True)
class _Resolution:
    """A yaml's ``resolution`` entry as read (metres per pixel, unchecked) and the yaml's path."""

    value: object
    yaml_path: Path

    @property
    def metres(self) -> float | None:
        """The resolution if it is a positive number, else ``None``."""
        value = self.value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            return None
        return float(value)


def _cell_factor(cell_size: float, resolution: _Resolution | None, path: Path) -> float:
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


# --------------------------------------------------------------------------------------------
# Validation, normalisation and padding


def _build_map(
    array: np.ndarray,
    name: str,
    source: str,
    padding: int,
    num_obstacles: int,
    row_numbers: Sequence[int] | None,
) -> GridMap:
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
    leaks = free & _touches(np.pad(cells == UNKNOWN, 1, constant_values=True), padded=True)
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

    unreachable = free & ~_reachable(free, tuple(np.argwhere(free)[0]))
    if unreachable.any():
        start, lost = np.argwhere(free)[0], np.argwhere(unreachable)[0]
        raise MapError(
            f"{source}: the free cell at {where(*lost)} cannot be reached from the one at {where(*start)}; "
            f"free cells must form one 4-connected area so that the whole map can be explored"
        )

    seen_walls = (cells == OCCUPIED) & _touches(free, diagonal=True)
    cells = np.where((cells == OCCUPIED) & ~seen_walls, UNKNOWN, cells).astype(np.uint8)

    check_room(cells, num_obstacles, source)

    rows, cols = _bounding_box(cells != UNKNOWN)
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
    bad = ~np.isin(array, _CELL_VALUES)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise MapError(
            f"{source}: value {array[row, col]} at {where(row, col)}; cells must be "
            f"0 free, 128 unknown or 255 occupied"
        )
    return array.astype(np.uint8)


def _touches(mask: np.ndarray, *, padded: bool = False, diagonal: bool = False) -> np.ndarray:
    """Cells with a 4-neighbour (8 with ``diagonal``) in ``mask``.

    With ``padded`` the mask already carries a one-cell border (what lies beyond the edge).
    """
    if not padded:
        mask = np.pad(mask, 1, constant_values=False)
    windows = np.lib.stride_tricks.sliding_window_view(mask, (3, 3))
    neighbourhood = np.ones((3, 3), bool) if diagonal else np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], bool)
    neighbourhood[1, 1] = False
    return (windows & neighbourhood).any(axis=(-2, -1))


def _reachable(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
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


def _bounding_box(mask: np.ndarray) -> tuple[slice, slice]:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())
