"""Ground-truth occupancy maps: the one in-memory map type, loaders and validation.

Every name below is importable from ``ccrl.env.maps``; each module has one job:

- :mod:`~ccrl.env.maps.grid`: :class:`GridMap`, the cell values (free 0, unknown 128,
  occupied 255; ``[row, column]``, row growing downwards), :class:`MapError` and the
  measures of a grid (:func:`obstacle_candidates`, :func:`inner_shape`,
  :func:`explored_box`);
- :mod:`~ccrl.env.maps.checks`: what every map must be (:func:`map_from_array`,
  :func:`check_room`, :data:`MAX_MAP_CELLS`), then its crop and padding;
- :mod:`~ccrl.env.maps.formats`: the file formats (``.txt``, ``.png``/``.pgm`` with or
  without a ROS yaml, ``.yaml``, ``.npy``), their readers and :func:`map_to_text`;
- :mod:`~ccrl.env.maps.resampling`: real maps at a coarser cell size
  (:func:`resample_occupancy`, :func:`close_building`);
- :mod:`~ccrl.env.maps.loading`: a spec, a bundled name or a file, to a checked map
  (:func:`load_map`, :func:`load_maps`, :func:`bundled_map_names`, :func:`read_occupancy`,
  :func:`read_resampled`).

Each module imports only those listed before it.
"""

from ccrl.env.maps.checks import MAX_MAP_CELLS, check_room, map_from_array
from ccrl.env.maps.formats import map_to_text
from ccrl.env.maps.grid import (
    DEFAULT_PADDING,
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    MapError,
    explored_box,
    inner_shape,
    obstacle_candidates,
)
from ccrl.env.maps.loading import bundled_map_names, load_map, load_maps, read_occupancy, read_resampled
from ccrl.env.maps.resampling import ClosedBuilding, close_building, resample_building, resample_occupancy

__all__ = [
    "DEFAULT_PADDING",
    "FREE",
    "MAX_MAP_CELLS",
    "OCCUPIED",
    "UNKNOWN",
    "ClosedBuilding",
    "GridMap",
    "MapError",
    "bundled_map_names",
    "check_room",
    "close_building",
    "explored_box",
    "inner_shape",
    "load_map",
    "load_maps",
    "map_from_array",
    "map_to_text",
    "obstacle_candidates",
    "read_occupancy",
    "read_resampled",
    "resample_building",
    "resample_occupancy",
]
