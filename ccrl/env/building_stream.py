"""A generated level with a new building in every episode: the generator as an env's map source.

A fixed pool (:class:`~ccrl.env.map_pool.MapPool`) of generated buildings is what a run
trains on by default: drawn once, the same for every seed. ``FreshBuildings(spec)`` stands
in its place where a map or a pool goes (``ExplorationEnv``, ``make_env``,
``make_parallel_env``) and gives every episode of every copy a building no episode has
played before. Each env makes its own :class:`BuildingStream` from it, with one slot per
copy; when a copy restarts, its slot is refilled in place with the next building of the
stream, drawn and checked by :func:`~ccrl.env.buildings.generate_building`, so every
building still passed the map checks and the frontier check.

Seeding. The stream follows the env's seed: ``set_seed(s)`` starts the series of generator
seed ``SeedSequence((s, 2))`` at index 0 (``(s, 1)`` seeds the sensor noise). The same seed
therefore gives the same buildings in the same order, and training, which re-seeds its envs
after every evaluation, resumes exactly. A series seed is a 32-bit number far from the
small generator seeds fixed pools and held-out sets use (``maps.generator_seed=0``,
``maps.benchmark_seed=1``), so a stream meets a building of such a set only if the two
32-bit seeds collide.

The stack's shape is the largest building the spec can draw, ``(rows[1], cols[1])``: it is
first filled with a hall of that size, which no episode plays (every episode start refills
its slot). That hall has the most free cells and obstacle places any building of the size
can have, so its cell lists are long enough for every building that follows.

Example:
    >>> from ccrl.env.buildings import BuildingSpec
    >>> from ccrl.env.simulator import ExplorationEnv
    >>> env = ExplorationEnv(FreshBuildings(BuildingSpec(features=("loops",), difficulty=0.0,
    ...                                                  rows=(16, 18), cols=(16, 18))),
    ...                      num_envs=2, seed=0)
    >>> _ = env.reset(); first = env.maps.sources
    >>> _ = env.reset(); len(set(first + env.maps.sources))
    4
"""

from __future__ import annotations

import numpy as np
import torch

from ccrl.env.buildings import BuildingSpec, generate_building, render
from ccrl.env.map_pool import MapPool, MapSource, listed_cells
from ccrl.env.maps import UNKNOWN, GridMap, map_from_array


class FreshBuildings(MapSource):
    """A new building of ``spec`` in every episode (see the module docstring).

    Args:
        spec: what the buildings look like, with the obstacles and step limit they are
            checked for.
        name: what the level is called where a map's name goes (default
            ``fresh:`` and the spec's label).
    """

    def __init__(self, spec: BuildingSpec, name: str | None = None):
        self.spec = spec
        self.name = name if name is not None else f"fresh:{spec.label()}"

    def __repr__(self) -> str:
        return f"FreshBuildings({self.name!r})"

    def pool(self, num_envs: int, device: torch.device | str = "cpu") -> BuildingStream:
        return BuildingStream(self.spec, num_envs, device, self.name)


class BuildingStream(MapPool):
    """``num_slots`` slots, one per copy, each refilled with the next building of the stream
    when its copy starts an episode. ``grid_maps``, ``names`` and ``sources`` say what each
    slot holds now; ``drawn`` counts the buildings drawn since the last :meth:`reseed`."""

    refills = True

    def __init__(self, spec: BuildingSpec, num_slots: int, device: torch.device | str = "cpu",
                 name: str | None = None):
        height, width = spec.rows[1], spec.cols[1]
        hall = np.zeros((height, width), dtype=bool)
        hall[1:-1, 1:-1] = True
        placeholder = map_from_array(render(hall), "hall", "the stream's placeholder",
                                     num_obstacles=0)
        super().__init__([placeholder] * num_slots, device,
                         name=name if name is not None else f"fresh:{spec.label()}")
        self.grid_maps = list(self.grid_maps)
        self.spec = spec
        self.reseed(0)

    def reseed(self, seed: int) -> None:
        self.series = int(np.random.SeedSequence((int(seed), 2)).generate_state(1)[0])
        self.drawn = 0

    def draw(self, copies: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """Refill the slots of ``copies`` with the stream's next buildings, in copy order;
        each copy plays its own slot (``generator`` is not used: the stream has its own
        seed)."""
        for slot in copies.tolist():
            self._fill(slot, generate_building(self.spec, self.series, self.drawn))
            self.drawn += 1
        return copies.to(self.device)

    def _fill(self, slot: int, building: GridMap) -> None:
        # In place: the numba backend holds views of these tensors.
        grid = building.grid
        height, width = grid.shape
        self.base_grid[slot] = UNKNOWN
        self.base_grid[slot, :height, :width] = torch.tensor(grid)
        self.extent[slot] = torch.tensor([height, width])
        self.num_cells[slot] = building.num_cells
        for cells, counts, where in zip((self.free_cells, self.obstacle_cells),
                                        (self.free_counts, self.obstacle_counts),
                                        listed_cells(grid)):
            cells[slot, : len(where)] = torch.as_tensor(where)
            counts[slot] = len(where)
        self.grid_maps[slot] = building
