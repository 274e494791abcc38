"""Loading maps: a spec (a bundled name, a file or a :class:`GridMap`) to a checked map.

A map is given either as a bundled name (``"train/l1_loop"``, see :func:`bundled_map_names`)
or as a file; its reader is chosen by suffix (:mod:`ccrl.env.maps.formats`), an image with
a ``cell_size`` is resampled (:mod:`ccrl.env.maps.resampling`), and every map then goes
through the checks, the crop and the padding of :mod:`ccrl.env.maps.checks`. A file that
does not exist or is of no supported kind is a one-line :class:`MapError` naming it.
"""

from __future__ import annotations

import importlib.resources
import os
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path

import numpy as np

from ccrl.env.maps.checks import build_map
from ccrl.env.maps.formats import IMAGE_SUFFIXES, MAP_SUFFIXES, SUPPORTED_SUFFIXES, read_cells
from ccrl.env.maps.grid import DEFAULT_PADDING, GridMap, MapError
from ccrl.env.maps.resampling import ClosedBuilding, cell_factor, resample_building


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
    for (see :func:`~ccrl.env.maps.checks.check_room`). ``cell_size`` (metres, > 0)
    resamples the pixels to cells of that size by
    :func:`~ccrl.env.maps.resampling.resample_occupancy` and closes the building
    (:func:`~ccrl.env.maps.resampling.close_building`; ``ccrl-map convert`` reports what
    that changed); it needs a yaml with a ``resolution`` no coarser than the cell. ``None``
    keeps one cell per pixel. Error messages of a resampled map give cell rows and columns
    and name the file with its cell size.
    """
    if isinstance(spec, GridMap):
        return spec
    if cell_size is not None and not cell_size > 0:
        raise ValueError(f"cell_size must be > 0 metres, got {cell_size}")
    path, name = _map_file(spec, yaml_path)
    cells, row_numbers, resolution = read_cells(path, yaml_path)
    source = str(path)
    if cell_size is not None:
        cells = resample_building(cells, cell_factor(cell_size, resolution, path)).cells
        row_numbers, source = None, f"{path} at {cell_size:g} m cells"
    return build_map(cells, name, source, padding, num_obstacles, row_numbers)


def read_occupancy(
    spec: str | os.PathLike[str], *, yaml_path: str | os.PathLike[str] | None = None
) -> tuple[np.ndarray, float | None]:
    """The cells of a map file as read, before validation, cropping and padding, and the
    yaml's ``resolution`` (metres per pixel; ``None`` without a yaml or a valid resolution).

    For an image with a yaml these are its pixels classified 0/128/255. Raises
    :class:`MapError` for a file that cannot be read.
    """
    path, _ = _map_file(spec, yaml_path)
    cells, _, resolution = read_cells(path, yaml_path)
    return cells, None if resolution is None else resolution.metres


def read_resampled(
    spec: str | os.PathLike[str], cell_size: float, *, yaml_path: str | os.PathLike[str] | None = None
) -> ClosedBuilding:
    """The cells a ROS map gives at ``cell_size`` metres, before validation, cropping and
    padding, with what closing the building changed (what :func:`load_map` loads)."""
    path, _ = _map_file(spec, yaml_path)
    cells, _, resolution = read_cells(path, yaml_path)
    return resample_building(cells, cell_factor(cell_size, resolution, path))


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


# --------------------------------------------------------------------------------------------
# Finding map files


@lru_cache(maxsize=1)
def _bundled_dir() -> Path:
    try:
        root = importlib.resources.files("ccrl.bundled_maps")
    except ModuleNotFoundError:
        root = None
    # Only a real directory can be globbed and handed to Pillow; zipped installs fall through
    # to the maps/ folder of the source checkout (ccrl/env/maps/loading.py is four levels down).
    if isinstance(root, Path) and root.is_dir():
        return root
    return Path(__file__).resolve().parents[3] / "maps"


@lru_cache(maxsize=1)
def _bundled_paths() -> dict[str, Path]:
    root = _bundled_dir()
    paths = {}
    for path in sorted(root.rglob("*")):
        if path.is_file() and path.suffix.lower() in MAP_SUFFIXES:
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
    if isinstance(spec, str) and path.suffix.lower() not in SUPPORTED_SUFFIXES \
            and not path.exists():
        raise MapError(f"{spec}: no such map file or bundled map (bundled: {', '.join(bundled_map_names())})")
    return path, path.stem


def _map_file(spec: str | os.PathLike[str], yaml_path: str | os.PathLike[str] | None) -> tuple[Path, str]:
    """(existing map file of a supported kind, map name)."""
    path, name = _resolve(spec)
    suffix = path.suffix.lower()
    if yaml_path is not None and suffix not in IMAGE_SUFFIXES:
        raise MapError(f"{path}: a yaml description applies only to {'/'.join(IMAGE_SUFFIXES)} images")
    if suffix not in SUPPORTED_SUFFIXES:
        raise MapError(
            f"{path}: unsupported map file suffix {repr(suffix) if suffix else '(none)'}; "
            f"supported: {', '.join(SUPPORTED_SUFFIXES)}"
        )
    if not path.is_file():
        raise MapError(f"{path}: no such map file")
    return path, name
