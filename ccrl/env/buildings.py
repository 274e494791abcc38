"""Seeded procedural buildings: as many training maps as wanted, each with the paper's
features and each explored by the frontier planner before it is handed out.

The paper trains on five drawn levels, one per feature and one combining them (its Fig.
2a). This module draws new buildings with any combination of those features:

``loops``
    A way round: two corridors between the same two wings, a second door in a room's
    wall, or (with neither corridors nor rooms) a block of wall in the middle of a hall.
    The free area then has a hole, which it never has otherwise.
``corridors``
    The building is two or three wings (halls) joined through the outside by straight
    corridors ``corridor_width`` cells wide, as in the paper's level 2.
``rooms``
    The wings are divided into rooms by one-cell walls, each wall with a door
    ``door_width`` cells wide that leaves wall on both sides of it (recursive division).
``corners``
    Dead ends and blind corners: one to three blind corridors ``corridor_width`` wide
    leading out of the wings, and, wherever a room leaves them space (3 free cells all
    round), straight or L-shaped walls standing out of a wall.

``difficulty`` in [0, 1] scales them together: the building grows towards the top of the
size range, and there are more rooms, loops, standing walls and dead ends, and longer
corridors.

How a building is drawn. Everything is decided on a mask of free cells; walls are derived
at the end (every other cell that touches a free cell, diagonally included, is wall, the
rest is outside), so a free cell never touches the outside. The layout is built with
wings stacked along the rows and then turned or mirrored at random. Every step that adds a
wall or a passage checks the room it needs first (a standing wall keeps 3 free cells
around it, a dead end keeps a wall between itself and every other free cell), so the free
cells stay one connected area and only ``loops`` makes a hole.

The guarantee. Each drawn building is validated as every loaded map is
(:func:`~ccrl.env.maps.checks.map_from_array`: one connected area, closed walls, room for
``num_obstacles`` random obstacles), then played by the nearest-frontier planner
(:class:`~ccrl.env.frontier.FrontierPolicy`) in ``check_episodes`` episodes with random
obstacles and start poses; the building is kept only if the *smallest* exploration rate
reached within ``max_steps`` steps is at least ``min_explore_rate``. A drawing that fails
any of this, or where a requested feature found no room, is thrown away and drawn again
from the next derived seed, so the functions return only buildings that pass. The same
``(spec, seed, index)`` always gives the same building; its source says so
(``generated:loops+rooms,d=0.5,seed=3,index=0``).

Cells are free 0 / unknown 128 / occupied 255, indexed ``[row, col]`` (docs/DESIGN.md).

Example:
    >>> spec = BuildingSpec(features=("loops", "rooms"), difficulty=0.3)
    >>> building = generate_building(spec, seed=3)
    >>> building.source
    'generated:loops+rooms,d=0.3,seed=3,index=0'
    >>> generate_building(spec, seed=3).grid.tobytes() == building.grid.tobytes()
    True
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from ccrl.env.frontier import frontier_actions
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN, GridMap, MapError, map_from_array
from ccrl.env.simulator import ExplorationEnv

FEATURES = ("loops", "corridors", "rooms", "corners")

#: Smallest interior (free rows or columns) of a wing.
_MIN_WING = 5
#: Rows between two wings (their walls included), at least: the shortest corridor.
_MIN_GAP = 4
#: Free cells kept around a standing wall on every side, so that the passages it leaves are
#: wider than a door and it never closes off a pocket.
_SPUR_CLEARANCE = 3
#: Tries at placing each standing wall or dead end before giving up on it.
_PLACEMENT_TRIES = 40


@dataclass(frozen=True)
class BuildingSpec:
    """What kind of buildings to draw. Sizes are in cells, walls included.

    ``features`` is any subset of :data:`FEATURES` (stored in that order; empty gives a
    plain hall). ``rows`` and ``cols`` are inclusive ranges of the size of the area the
    building is drawn in (outside beside a narrower wing or past a dead end can leave the
    building's own bounding box a few cells smaller).
    ``num_obstacles``, ``max_steps``, ``min_explore_rate`` and ``check_episodes`` define
    the solvability check (module docstring); ``max_draws`` bounds the redraws of one
    building before :func:`generate_building` gives up.
    """

    features: tuple[str, ...] = FEATURES
    difficulty: float = 0.5
    rows: tuple[int, int] = (20, 30)
    cols: tuple[int, int] = (20, 30)
    corridor_width: int = 3
    door_width: int = 2
    num_obstacles: int = 4
    max_steps: int = 300
    min_explore_rate: float = 0.95
    check_episodes: int = 4
    max_draws: int = 50

    def __post_init__(self):
        features = (self.features,) if isinstance(self.features, str) else tuple(self.features)
        unknown = sorted(set(features) - set(FEATURES))
        if unknown:
            raise ValueError(f"unknown building feature(s) {', '.join(map(repr, unknown))}; "
                             f"choose from {', '.join(FEATURES)}")
        object.__setattr__(self, "features", tuple(f for f in FEATURES if f in features))
        if not 0 <= self.difficulty <= 1:
            raise ValueError(f"difficulty must be in [0, 1], got {self.difficulty}")
        for name in ("rows", "cols"):
            low, high = getattr(self, name)
            if not 12 <= low <= high:
                raise ValueError(f"{name} must be a range low-high with 12 <= low <= high, "
                                 f"got {low}-{high}")
            object.__setattr__(self, name, (int(low), int(high)))
        for name in ("corridor_width", "door_width", "max_steps", "check_episodes", "max_draws"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.num_obstacles < 0:
            raise ValueError(f"num_obstacles must be >= 0, got {self.num_obstacles}")
        if not 0 < self.min_explore_rate <= 1:
            raise ValueError(f"min_explore_rate must be in (0, 1], got {self.min_explore_rate}")

    def has(self, feature: str) -> bool:
        return feature in self.features

    def label(self) -> str:
        """Features, difficulty and every field that differs from the default: with a seed
        and an index, what it takes to draw a building again."""
        parts = ["+".join(self.features) or "hall", f"d={self.difficulty:g}"]
        for spec in dataclasses.fields(self):
            value = getattr(self, spec.name)
            if spec.name in ("features", "difficulty") or value == spec.default:
                continue
            shown = "-".join(map(str, value)) if isinstance(value, tuple) else value
            parts.append(f"{spec.name}={shown}")
        return ",".join(parts)


#: How a map list names a generated level: ``generated:FEATURES@DIFFICULTY``, features
#: joined by ``+`` (``generated:loops+rooms@0.5``; ``generated:hall@0`` for none).
LEVEL_PREFIX = "generated:"


def is_generated_level(spec) -> bool:
    """Whether a map spec names a generated level rather than a map."""
    return isinstance(spec, str) and spec.startswith(LEVEL_PREFIX)


def parse_level(spec: str, **fields) -> BuildingSpec:
    """The :class:`BuildingSpec` a generated level names (:data:`LEVEL_PREFIX`), with
    ``fields`` (``num_obstacles``, ``max_steps``, ...) for the rest. A malformed level is a
    one-line ``ValueError`` naming it."""
    body = spec.removeprefix(LEVEL_PREFIX)
    features, at, difficulty = body.partition("@")
    try:
        if not at:
            raise ValueError("no @DIFFICULTY")
        chosen = () if features == "hall" else tuple(features.split("+"))
        return BuildingSpec(features=chosen, difficulty=float(difficulty), **fields)
    except ValueError as error:
        raise ValueError(f"generated level {spec!r}: {error}; write "
                         f"{LEVEL_PREFIX}FEATURE+FEATURE@DIFFICULTY with features from "
                         f"{', '.join(FEATURES)} (or hall) and a difficulty in [0, 1]") from None


class GenerationError(RuntimeError):
    """No building passed the checks within ``max_draws`` draws; the message is one line."""


def generate_building(spec: BuildingSpec, seed: int, index: int = 0) -> GridMap:
    """Building ``index`` of ``seed``: drawn, validated and explored by the frontier planner.

    Draw ``k`` (from 0) uses ``numpy.random.default_rng([seed, index, k])``; the first that
    passes is returned (module docstring). Raises :class:`GenerationError` after
    ``spec.max_draws`` failed draws.
    """
    source = f"generated:{spec.label()},seed={seed},index={index}"
    name = f"{'+'.join(spec.features) or 'hall'}-d{spec.difficulty:g}-s{seed}-{index:04d}"
    for draw in range(spec.max_draws):
        rng = np.random.default_rng([seed, index, draw])
        free = draw_free_cells(spec, rng)
        if free is None:
            continue
        try:
            building = map_from_array(render(free), name, source,
                                      num_obstacles=spec.num_obstacles)
        except MapError:
            continue
        if frontier_explore_rates(building, spec, seed=int(rng.integers(2**31))).min() \
                >= spec.min_explore_rate:
            return building
    raise GenerationError(f"{source}: no building passed the checks in {spec.max_draws} draws; "
                          f"widen the size range or lower the difficulty")


def generate_buildings(spec: BuildingSpec, count: int, seed: int) -> list[GridMap]:
    """Buildings ``0 .. count - 1`` of ``seed`` (:func:`generate_building`). Two seeds give
    different buildings at every index, so seed 0 for training and 1 for testing share none."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    return [generate_building(spec, seed, index) for index in range(count)]


def frontier_explore_rates(building: GridMap, spec: BuildingSpec, seed: int) -> np.ndarray:
    """Exploration rate the frontier planner reaches in each of ``spec.check_episodes``
    episodes (random obstacles and start, ``spec.max_steps`` steps): float [episodes].

    The episodes are those of ``make_env(building, spec.check_episodes, seed=seed)`` played
    by :class:`~ccrl.env.frontier.FrontierPolicy` until every copy is done, but stepped on
    the bare simulator: the planner reads the simulator's own tensors, so neither the state
    transforms nor TorchRL's rollout bookkeeping run (they were two thirds of a check's
    time). A finished copy steps on without a restart; nothing it does reaches the others,
    since steps draw no random numbers, so every first episode is as in the rollout.
    """
    simulator = ExplorationEnv(building, spec.check_episodes, seed=seed,
                               max_steps=spec.max_steps, num_obstacles=spec.num_obstacles,
                               success_threshold=spec.min_explore_rate)
    simulator.reset()
    final = torch.zeros(spec.check_episodes)
    finished = torch.zeros(spec.check_episodes, dtype=torch.bool)
    while not finished.all():
        actions = frontier_actions(simulator.known.numpy(), simulator.position.numpy(),
                                   simulator.orientation.numpy())
        step = simulator._step(TensorDict(action=torch.from_numpy(actions)))
        ends = step["done"].reshape(-1) & ~finished
        final[ends] = step["explore_rate"][ends]
        finished |= ends
    return final.numpy()


def render(free: np.ndarray) -> np.ndarray:
    """Cells of a free-cell mask: free, wall where a non-free cell touches a free one
    (diagonally included), outside elsewhere. uint8 [H, W]."""
    padded = np.pad(free, 1)
    near_free = np.lib.stride_tricks.sliding_window_view(padded, (3, 3)).any(axis=(-2, -1))
    return np.select([free, near_free], [FREE, OCCUPIED], default=UNKNOWN).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# Drawing the free cells


@dataclass(frozen=True)
class _Rect:
    """Inclusive cell bounds of a free rectangle."""

    top: int
    left: int
    bottom: int
    right: int

    @property
    def height(self) -> int:
        return self.bottom - self.top + 1

    @property
    def width(self) -> int:
        return self.right - self.left + 1

    def cells(self) -> tuple[slice, slice]:
        return slice(self.top, self.bottom + 1), slice(self.left, self.right + 1)


def draw_free_cells(spec: BuildingSpec, rng: np.random.Generator) -> np.ndarray | None:
    """The free cells of one drawing, bool [H, W], or ``None`` when a requested feature
    found no room (the caller draws again)."""
    # Built with the wings stacked along the rows; a transposed drawing takes its row count
    # from the column range, so the turned result still fits the spec's ranges.
    transpose = bool(rng.integers(2))
    rows_range, cols_range = (spec.cols, spec.rows) if transpose else (spec.rows, spec.cols)
    height = _size_in(rows_range, spec.difficulty, rng)
    width = _size_in(cols_range, spec.difficulty, rng)
    free = np.zeros((height, width), dtype=bool)
    layout = _Layout(spec, rng, free)
    if not layout.build():
        return None
    if transpose:
        free = free.T
    if rng.integers(2):
        free = free[::-1]
    if rng.integers(2):
        free = free[:, ::-1]
    return np.ascontiguousarray(free)


def _size_in(bounds: tuple[int, int], difficulty: float, rng: np.random.Generator) -> int:
    """A size around the point ``difficulty`` of the way up the range, spread over a quarter
    of the range either side."""
    low, high = bounds
    centre, spread = low + difficulty * (high - low), 0.25 * (high - low)
    return int(round(rng.uniform(max(low, centre - spread), min(high, centre + spread))))


class _Layout:
    """One drawing in progress: carves ``free`` in place, feature by feature."""

    def __init__(self, spec: BuildingSpec, rng: np.random.Generator, free: np.ndarray):
        self.spec, self.rng, self.free = spec, rng, free
        self.d = spec.difficulty
        self.walls: list[tuple[np.ndarray, np.ndarray]] = []  # (rows, cols) of division walls

    def count(self, at_easiest: int, at_hardest: int) -> int:
        """A count that grows linearly with difficulty, rounded up or down at random."""
        base = at_easiest + self.d * (at_hardest - at_easiest)
        return max(at_easiest, int(round(base + self.rng.uniform(-0.5, 0.5))))

    def build(self) -> bool:
        spec = self.spec
        wings = self.lay_out_wings()
        if wings is None:
            return False
        for wing in wings:
            self.free[wing.cells()] = True
        loops_by_corridors = spec.has("loops") and spec.has("corridors")
        for upper, lower in zip(wings, wings[1:]):
            if not self.join(upper, lower, 2 if loops_by_corridors else 1):
                return False
        if spec.has("rooms"):
            extra_doors = self.count(1, 3) if spec.has("loops") and not spec.has("corridors") else 0
            if not self.divide(wings, self.count(2, 7), extra_doors):
                return False
        elif spec.has("loops") and not spec.has("corridors"):
            if not self.add_island(max(wings, key=lambda w: w.height * w.width)):
                return False
        if spec.has("corners"):
            if self.add_dead_ends(wings, self.count(1, 3)) == 0:
                return False
            self.add_standing_walls(self.count(1, 5))  # where rooms leave space for them
        return True

    # -- wings and corridors ---------------------------------------------------------------

    def lay_out_wings(self) -> list[_Rect] | None:
        """Wing interiors from top to bottom, with outside between them; with ``corners`` an
        outside margin at the bottom or top is left for dead ends."""
        height, width = self.free.shape
        rng, spec = self.rng, self.spec
        wings = 1
        if spec.has("corridors"):
            wings = 3 if rng.random() < self.d - 0.3 else 2
        gaps = [self.count(_MIN_GAP, _MIN_GAP + 7) for _ in range(wings - 1)]
        margin = self.count(4, 7) if spec.has("corners") else 0
        spare = (height - 2) - margin - sum(gaps) - wings * _MIN_WING
        # Too little height: shorter corridors first, then one wing fewer.
        while spare < 0 and max(gaps, default=_MIN_GAP) > _MIN_GAP:
            gaps[gaps.index(max(gaps))] -= 1
            spare += 1
        if spare < 0 and wings == 3:
            wings, spare = 2, spare + _MIN_WING + gaps.pop()
        if spare < 0:
            return None
        # The spare rows go to the wings at random.
        extra = np.bincount(rng.integers(wings, size=spare), minlength=wings)
        top = 1 + (margin if rng.integers(2) else 0)
        rects = []
        full_width = int(rng.integers(wings))
        for wing in range(wings):
            # The other wings may be narrower, so the outline varies; this one keeps the
            # building as wide as drawn.
            inset = [0, 0]
            if wing != full_width:
                slack = max(0, width - 2 - max(spec.corridor_width + 6, 8))
                inset = [int(rng.integers(0, slack // 3 + 1)) for _ in range(2)]
            bottom = top + _MIN_WING + int(extra[wing]) - 1
            rects.append(_Rect(top, 1 + inset[0], bottom, width - 2 - inset[1]))
            top = bottom + 1 + (gaps[wing] if wing < wings - 1 else 0)
        return rects

    def join(self, upper: _Rect, lower: _Rect, corridors: int) -> bool:
        """Straight corridors from ``upper`` down to ``lower``. Two make a loop round the
        outside between them: they stay at least 3 cells apart (two walls and outside)."""
        w = self.spec.corridor_width
        left, right = max(upper.left, lower.left), min(upper.right, lower.right) - w + 1
        starts = []
        for _ in range(_PLACEMENT_TRIES):
            if len(starts) == corridors:
                break
            start = int(self.rng.integers(left, right + 1)) if right >= left else None
            if start is not None and all(abs(start - s) >= w + 3 for s in starts):
                starts.append(start)
        if len(starts) < corridors:
            return False
        for start in starts:
            self.free[upper.bottom + 1:lower.top, start:start + w] = True
        return True

    # -- rooms -----------------------------------------------------------------------------

    def divide(self, wings: list[_Rect], splits: int, extra_doors: int) -> bool:
        """Recursive division: ``splits`` times, the largest room that still can be split
        gets a wall across it with one door, then ``extra_doors`` walls get a second door."""
        door = self.spec.door_width
        smallest = max(4, door + 2)  # a room's free side; a wall's span leaves wall by its door
        rooms = list(wings)
        for _ in range(splits):
            splittable = [r for r in rooms if max(r.height, r.width) >= 2 * smallest + 1
                          and min(r.height, r.width) >= door + 2]
            if not splittable:
                break
            weights = np.array([r.height * r.width for r in splittable], dtype=float)
            room = splittable[int(self.rng.choice(len(splittable), p=weights / weights.sum()))]
            halves = self.split(room, smallest)
            if halves is not None:
                rooms.remove(room)
                rooms.extend(halves)
        if not self.walls:
            return False
        opened = 0
        for wall in self.rng.permutation(len(self.walls)):
            if opened == extra_doors:
                break
            opened += self.open_second_door(*self.walls[wall])
        return opened == extra_doors

    def split(self, room: _Rect, smallest: int) -> tuple[_Rect, _Rect] | None:
        """A wall across the longer side of ``room`` (a random one when square) with a door;
        the wall may not end on a door of the walls around the room."""
        across_rows = room.height > room.width or (room.height == room.width
                                                   and bool(self.rng.integers(2)))
        if across_rows:  # a horizontal wall at row ``at``
            choices = [at for at in range(room.top + smallest, room.bottom - smallest + 1)
                       if not self.free[at, room.left - 1] and not self.free[at, room.right + 1]]
        else:
            choices = [at for at in range(room.left + smallest, room.right - smallest + 1)
                       if not self.free[room.top - 1, at] and not self.free[room.bottom + 1, at]]
        if not choices:
            return None
        at = int(self.rng.choice(choices))
        if across_rows:
            line = (np.full(room.width, at), np.arange(room.left, room.right + 1))
            halves = (_Rect(room.top, room.left, at - 1, room.right),
                      _Rect(at + 1, room.left, room.bottom, room.right))
        else:
            line = (np.arange(room.top, room.bottom + 1), np.full(room.height, at))
            halves = (_Rect(room.top, room.left, room.bottom, at - 1),
                      _Rect(room.top, at + 1, room.bottom, room.right))
        self.free[line] = False
        door = self.spec.door_width
        start = int(self.rng.integers(1, len(line[0]) - door))  # wall on both sides of it
        self.free[line[0][start:start + door], line[1][start:start + door]] = True
        self.walls.append(line)
        return halves

    def open_second_door(self, rows: np.ndarray, cols: np.ndarray) -> bool:
        """A second door in a division wall, where both of its sides are free (not where
        another wall meets it) and with at least 2 wall cells between it and any door."""
        door = self.spec.door_width
        across = (1, 0) if rows[0] == rows[-1] else (0, 1)  # the wall's normal
        free = self.free
        solid = ~free[rows, cols]
        open_both_sides = (free[rows + across[0], cols + across[1]]
                           & free[rows - across[0], cols - across[1]])
        starts = [s for s in range(2, len(rows) - door - 1)
                  if solid[s - 2:s + door + 2].all() and open_both_sides[s:s + door].all()]
        if not starts:
            return False
        start = int(self.rng.choice(starts))
        free[rows[start:start + door], cols[start:start + door]] = True
        return True

    # -- islands, dead ends and standing walls ---------------------------------------------

    def add_island(self, wing: _Rect) -> bool:
        """A block of wall inside ``wing`` with at least 3 free cells all round it."""
        margins = []
        for size in (wing.height, wing.height, wing.width, wing.width):
            widest = (size - 3) // 2
            if widest < 3:
                return False
            margins.append(int(self.rng.integers(3, widest + 1)))
        top, bottom, left, right = margins
        self.free[wing.top + top:wing.bottom - bottom + 1,
                  wing.left + left:wing.right - right + 1] = False
        return True

    def add_dead_ends(self, wings: list[_Rect], wanted: int) -> int:
        """Up to ``wanted`` blind corridors out of the wings into the outside, each as long as
        drawn or shorter where that does not fit (at least 3 cells); returns how many found
        room. A dead end keeps a wall between itself and every other free cell."""
        w = self.spec.corridor_width
        placed = 0
        for _ in range(_PLACEMENT_TRIES * wanted):
            if placed == wanted:
                break
            wing = wings[int(self.rng.integers(len(wings)))]
            d_row, d_col = ((1, 0), (-1, 0), (0, 1), (0, -1))[int(self.rng.integers(4))]
            # The wing's edge cells the dead end leaves from, along the side it faces.
            if d_row:
                start = int(self.rng.integers(wing.left, max(wing.left, wing.right - w + 1) + 1))
                edge = (np.full(w, wing.bottom if d_row > 0 else wing.top),
                        np.arange(start, start + w))
            else:
                start = int(self.rng.integers(wing.top, max(wing.top, wing.bottom - w + 1) + 1))
                edge = (np.arange(start, start + w),
                        np.full(w, wing.right if d_col > 0 else wing.left))
            if edge[0].max() >= self.free.shape[0] or edge[1].max() >= self.free.shape[1] \
                    or not self.free[edge].all():
                continue
            for length in range(self.count(3, 8), 2, -1):
                steps = np.arange(1, length + 1)[:, None]
                cells = (edge[0] + d_row * steps, edge[1] + d_col * steps)
                if self.fits_dead_end(cells, edge, (d_row, d_col)):
                    self.free[cells] = True
                    placed += 1
                    break
        return placed

    def fits_dead_end(self, cells, edge, direction) -> bool:
        """Whether the dead end ``cells`` (rows, cols) leaving the wing at ``edge`` in
        ``direction`` lies inside the border and touches no free cell beyond the edge."""
        height, width = self.free.shape
        rows, cols = cells
        if rows.min() < 1 or cols.min() < 1 or rows.max() > height - 2 or cols.max() > width - 2:
            return False
        if self.free[cells].any():
            return False
        top, left = rows.min() - 1, cols.min() - 1
        around = self.free[top:rows.max() + 2, left:cols.max() + 2]
        level = ((np.arange(around.shape[0])[:, None] + top - edge[0][0]) * direction[0]
                 + (np.arange(around.shape[1])[None, :] + left - edge[1][0]) * direction[1])
        return not around[level >= 1].any()

    def add_standing_walls(self, wanted: int) -> int:
        """Up to ``wanted`` walls standing out of a wall into free space, straight or with
        a turn at the end (an L); returns how many found room. Each keeps free cells all
        round it, wider than a door, so it adds corners without closing anything off."""
        clearance = max(_SPUR_CLEARANCE, self.spec.door_width + 1)
        height, width = self.free.shape
        placed = 0
        padded = np.pad(self.free, clearance)
        # Only free cells next to a wall can start one.
        candidates = np.argwhere(self.free & ~_all_neighbours_free(self.free))
        for _ in range(_PLACEMENT_TRIES * wanted):
            if placed == wanted:
                break
            row, col = candidates[int(self.rng.integers(len(candidates)))]
            d_row, d_col = ((1, 0), (-1, 0), (0, 1), (0, -1))[int(self.rng.integers(4))]
            if self.free[row - d_row, col - d_col]:
                continue  # it must stand on a wall
            length = self.count(2, 6)
            cells = [(row + d_row * k, col + d_col * k) for k in range(length)]
            if self.rng.random() < 0.5:
                sign = 1 if self.rng.integers(2) else -1
                end_row, end_col = cells[-1]
                cells += [(end_row + sign * d_col * k, end_col + sign * d_row * k)
                          for k in range(1, self.count(2, 4) + 1)]
            rows, cols = np.array(cells).T
            if (rows.min() < 1 or cols.min() < 1 or rows.max() > height - 2
                    or cols.max() > width - 2):
                continue  # off the array, where numpy's negative indices would wrap round
            top, left = rows.min() - clearance, cols.min() - clearance
            # Beyond the array counts as non-free: padded[r + c, k + c] is free[r, k].
            box = padded[top + clearance:rows.max() + 2 * clearance + 1,
                         left + clearance:cols.max() + 2 * clearance + 1]
            level = ((np.arange(box.shape[0])[:, None] + top - (row - d_row)) * d_row
                     + (np.arange(box.shape[1])[None, :] + left - (col - d_col)) * d_col)
            if not box[level >= 1].all():
                continue
            self.free[rows, cols] = False
            padded[rows + clearance, cols + clearance] = False
            placed += 1
        return placed


def _all_neighbours_free(free: np.ndarray) -> np.ndarray:
    """Cells whose four neighbours are all free (beyond the array is not free)."""
    padded = np.pad(free, 1)
    return padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
