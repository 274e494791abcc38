"""A pool of maps that one batched env plays: every map padded to one shape and stacked.

Each copy of an :class:`~ccrl.env.simulator.ExplorationEnv` plays one map of its pool per
episode; the env asks the pool which one at every episode start (:meth:`MapPool.draw`)
and keeps the answer per copy (``env.map_index``). A map smaller than the pool's largest
height or width sits at the top-left of the stack, so its cells keep their ``(row, col)``,
and the rest of its slot is unknown (128), outside the building. Unknown cells never count
towards the exploration rate and never become known, so the extra ones change neither the
rate, the known map and its box, nor the state built from them (the local crop reads
unknown cells beyond the map, as it would read outside its array). The one place they could
show is a beam that goes on through the outside (the sampled lidar's, through a diagonal
gap in a wall): on the map alone it ends at the edge of the map's array. The backends end
every beam at the edge of its own map's array (``extent``), so the episodes on a padded map
are exactly the episodes on the map alone.

The pool is also the map source the env reads. A :class:`MapSource` makes a pool for each
env that plays it; one that makes a fresh map per episode
(:class:`~ccrl.env.building_stream.FreshBuildings`) keeps the same tensors, of a fixed
``shape`` with one slot per copy, refills the restarting copies' slots in place in
:meth:`MapPool.draw` (``refills``) and follows the env's seed (:meth:`MapPool.reseed`).

Example:
    >>> pool = MapPool(["tiny/box", "tiny/corridor"])
    >>> pool.names, len(pool)
    (('tiny/box', 'tiny/corridor'), 2)
    >>> tuple(pool.base_grid.shape[1:]) == pool.shape
    True
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import torch

from ccrl.env.maps import FREE, UNKNOWN, GridMap, load_map, obstacle_candidates

#: What a pool is built from: map specs as :func:`~ccrl.env.maps.loading.load_map` takes them.
MapSpec = GridMap | str | os.PathLike


#: How :meth:`MapPool.draw` assigns maps to episodes: uniformly at random, or copy ``i``
#: always plays map ``i % M`` (so ``k * M`` copies give every map ``k`` episodes).
ASSIGNMENTS = ("random", "cyclic")


class MapSource(ABC):
    """What an env plays besides fixed maps: it makes each env that plays it its own pool."""

    name: str

    @abstractmethod
    def pool(self, num_envs: int, device: torch.device | str = "cpu") -> MapPool:
        """The pool an env of ``num_envs`` copies on ``device`` plays."""


def listed_cells(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(row, col)`` of a map's free cells and of its obstacle places (free cells with a
    free 3x3 neighbourhood), each in row-major order: int64 [F, 2] and [K, 2]."""
    return np.argwhere(grid == FREE), np.argwhere(obstacle_candidates(grid))


class MapPool:
    """Maps stacked for one env; ``draw`` picks one per new episode (uniformly, or by copy).

    Tensors, on ``device``, for ``M`` maps padded to ``shape`` ``(H, W)``:

    * ``base_grid`` uint8 [M, H, W]: each map's cells (free 0 / unknown 128 / occupied
      255), at the top-left, unknown beyond;
    * ``extent`` long [M, 2]: each map's own (height, width), where its beams end;
    * ``num_cells`` long [M]: free plus occupied cells, the exploration rate's denominator;
    * ``free_cells`` long [M, F, 2] and ``obstacle_cells`` long [M, K, 2]: ``(row, col)``
      of each map's free cells and of its free cells with a free 3x3 neighbourhood (where
      random obstacles may go), in row-major order, each list padded at its end;
      ``free_counts`` / ``obstacle_counts`` long [M] say how many entries are real.

    Args:
        maps: one or more maps (:class:`~ccrl.env.maps.grid.GridMap`, bundled names or files),
            loaded without an obstacle check (the env's episode generator checks each).
        device: where the tensors live (the env's device).
        name: the pool's name (default: its maps' names joined by ``+``).
        assignment: ``"random"`` (each new episode draws its map uniformly) or
            ``"cyclic"`` (copy ``i`` always plays map ``i % M``, drawing nothing): a
            balanced evaluation, where ``k * M`` copies give every map ``k`` episodes.
    """

    def __init__(self, maps: MapSpec | Sequence[MapSpec], device: torch.device | str = "cpu",
                 name: str | None = None, assignment: str = "random"):
        if assignment not in ASSIGNMENTS:
            raise ValueError(f"assignment must be one of {', '.join(ASSIGNMENTS)}, "
                             f"got {assignment!r}")
        self.assignment = assignment
        if isinstance(maps, (GridMap, str, os.PathLike)):  # one map (a string is no pool)
            maps = [maps]
        if len(maps) == 0:
            raise ValueError("a map pool needs at least one map, got none")
        self.grid_maps = tuple(load_map(spec, num_obstacles=0) for spec in maps)
        #: What the pool stands for, where a map's name would go (a training level's name).
        self.name = name if name is not None else "+".join(self.names)
        self.device = torch.device(device)
        grids = [grid_map.grid for grid_map in self.grid_maps]
        self.shape = (max(grid.shape[0] for grid in grids), max(grid.shape[1] for grid in grids))
        stack = np.full((len(grids), *self.shape), UNKNOWN, dtype=np.uint8)
        for slot, grid in zip(stack, grids):
            slot[: grid.shape[0], : grid.shape[1]] = grid
        self.base_grid = torch.as_tensor(stack, device=self.device)
        self.extent = self._long([grid.shape for grid in grids])
        self.num_cells = self._long([grid_map.num_cells for grid_map in self.grid_maps])
        free, places = zip(*(listed_cells(grid) for grid in grids))
        self.free_cells, self.free_counts = self._cell_lists(free)
        self.obstacle_cells, self.obstacle_counts = self._cell_lists(places)

    #: Whether :meth:`draw` rewrites the tensors (a map source's stream): the env then
    #: tells its dynamics, whose per-size batches follow the maps' extents.
    refills = False

    def __len__(self) -> int:
        return len(self.grid_maps)

    def __repr__(self) -> str:
        return f"MapPool({list(self.names)}, shape={self.shape})"

    @property
    def names(self) -> tuple[str, ...]:
        """The maps' names, by index (what ``map_index`` counts)."""
        return tuple(grid_map.name for grid_map in self.grid_maps)

    @property
    def sources(self) -> tuple[str, ...]:
        """Where each map came from (its file), by index."""
        return tuple(grid_map.source for grid_map in self.grid_maps)

    def draw(self, copies: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """The map the new episode of each of ``copies`` (long [n], the env's restarting
        copies) plays: long [n] indices, uniform over the pool, from ``generator`` (the
        env's episode stream). A fixed pool ignores which copies restart; a source that
        refills slots would use them, as the cyclic assignment does (``copies % M``).

        A one-map pool and a cyclic one draw nothing: their episodes take the same random
        numbers as a one-map env's.
        """
        if self.assignment == "cyclic":
            return copies.to(self.device) % len(self)
        if len(self) == 1:
            return torch.zeros(copies.numel(), dtype=torch.long, device=self.device)
        return torch.randint(len(self), (copies.numel(),), generator=generator,
                             device=self.device)

    def reseed(self, seed: int) -> None:
        """Follow the env's seed ``seed`` (``env.set_seed``). A fixed pool has no stream of
        its own: its draws come from the generator :meth:`draw` is given."""

    def listed(self, cells: torch.Tensor, counts: torch.Tensor, maps: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """The cell lists of the maps ``maps`` (long [n]): ``cells[maps]`` long [n, K, 2]
        and which of their entries are real, bool [n, K]; ``cells`` / ``counts`` are one of
        the pool's pairs (``free_cells`` / ``free_counts``, ...)."""
        real = torch.arange(cells.shape[1], device=self.device) < counts[maps].unsqueeze(-1)
        return cells[maps], real

    def _long(self, values) -> torch.Tensor:
        return torch.as_tensor(np.asarray(values), dtype=torch.long, device=self.device)

    def _cell_lists(self, lists: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-map ``(row, col)`` lists stacked as long [M, K, 2], padded with (0, 0) at
        the end (never read: callers mask by the counts), and their lengths long [M]."""
        longest = max(len(cells) for cells in lists)
        stack = np.zeros((len(lists), longest, 2), dtype=np.int64)
        for slot, cells in zip(stack, lists):
            slot[: len(cells)] = cells
        return self._long(stack), self._long([len(cells) for cells in lists])
