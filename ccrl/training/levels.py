"""A run's training levels: bundled or file maps, and generated levels, each a pool of
buildings that one batched env plays (``maps.train``).

A generated level, ``generated:FEATURES@DIFFICULTY`` (:func:`ccrl.env.buildings.parse_level`),
is ``maps.pool_size`` buildings drawn by :func:`ccrl.env.buildings.generate_buildings`
from ``maps.generator_seed``, each checked solvable by the frontier planner within the
run's step limit, with room for its obstacles. The pool does not depend on the run's
seed, so every run of a sweep trains on the same buildings; a held-out set for testing
takes another generator seed, with which it shares no building (``ccrl-evaluate``'s
generated sets, ``maps.benchmark_seed``, are drawn here too: :func:`generated_pool`).

With ``maps.buildings=fresh`` a generated level has no pool: every episode, in training and
in its evaluations, plays a new building of the level's spec
(:class:`~ccrl.env.building_stream.FreshBuildings`), from a stream that follows the env's
seed, so different run seeds meet different buildings and a resumed run meets the ones it
would have met.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from ccrl.env.building_stream import FreshBuildings
from ccrl.env.buildings import (
    GenerationError,
    generate_buildings,
    is_generated_level,
    parse_level,
)
from ccrl.env.map_pool import MapPool
from ccrl.env.maps import GridMap, load_map
from ccrl.settings import ConfigError

#: One curriculum level: a map, or a generated level (a pool of buildings, or a new one
#: every episode).
Level = GridMap | MapPool | FreshBuildings


def generated_pool(spec: str, *, size: int, seed: int, num_obstacles: int, max_steps: int,
                   assignment: str = "random") -> MapPool:
    """Buildings ``0 .. size - 1`` of generator seed ``seed`` for the generated level
    ``spec``, each solvable within ``max_steps`` with ``num_obstacles`` obstacles, as a
    pool named ``spec`` whose maps are assigned to episodes as ``assignment`` says
    (:class:`~ccrl.env.map_pool.MapPool`)."""
    building = parse_level(spec, num_obstacles=num_obstacles, max_steps=max_steps)
    return MapPool(generate_buildings(building, size, seed), name=spec, assignment=assignment)


def load_levels(specs: Sequence[str], *, num_obstacles: int, max_steps: int,
                pool_size: int, generator_seed: int, fresh: bool = False) -> list[Level]:
    """The levels ``specs`` name, in order (see the module docstring); ``fresh`` gives each
    generated level a new building every episode rather than a pool."""
    levels: list[Level] = []
    for spec in specs:
        if is_generated_level(spec) and fresh:
            building = parse_level(spec, num_obstacles=num_obstacles, max_steps=max_steps)
            levels.append(FreshBuildings(building, name=spec))
        elif is_generated_level(spec):
            try:
                levels.append(generated_pool(spec, size=pool_size, seed=generator_seed,
                                             num_obstacles=num_obstacles, max_steps=max_steps))
            except GenerationError as error:  # before anything ran: the command is at fault
                raise ConfigError(f"maps.train: {error}") from None
        else:
            levels.append(load_map(spec, num_obstacles=num_obstacles))
    return levels


def level_hash(level: Level) -> str | None:
    """The SHA-256 of a level's grids (shape and cells, in pool order), which a checkpoint
    records so that a resume notices an edited map file; None for fresh buildings, which
    have no fixed grid (their spec and seeds name them)."""
    if isinstance(level, FreshBuildings):
        return None
    grids = [level.grid] if isinstance(level, GridMap) else [m.grid for m in level.grid_maps]
    digest = hashlib.sha256()
    for grid in grids:
        grid = np.ascontiguousarray(grid, dtype=np.uint8)
        digest.update(repr(grid.shape).encode())
        digest.update(grid.tobytes())
    return digest.hexdigest()
