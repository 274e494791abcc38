"""The 2-D lidar models, precomputed as ray tables: cell-exact (default) or the paper's sampled beams.

The agent always stands at a cell centre, so the cells a beam visits depend only on the
beam's direction, never on the agent's position. A :class:`LidarModel` traces every beam
of every heading once into a :class:`RayTable` of ordered cell offsets ``(d_row, d_col)``;
scanning is then a lookup along those offsets, with :meth:`LidarModel.scan` (batched torch
indexing, any device) or the compiled CPU kernel in :mod:`ccrl.env.kernels`; both read the same
table and give the same result bit for bit.

Common to both models (documented in the README):

* Orientation ``o`` points at ``o * 90`` degrees, where 0 deg is +column and 90 deg is
  +row (down), so angles grow clockwise on screen. Beam ``b`` points at
  ``o * 90 + first_angle + b * step`` degrees: by default 31 beams from -135 to +135 deg.
* A beam makes known, with its true value, every cell it visits up to and including the
  cell that stops it; the agent's own cell is known too.
* Reading = Euclidean distance in cells from the agent's cell centre to the cell that
  stopped the beam (or to the last cell visited), divided by ``max_range``, clipped to 1.
* Sensor noise (:class:`LidarConfig` ``range_noise`` and ``dropout``, both off by default)
  changes what the robot reads, never which cells the beams made known: the map is built
  from the true beams, as if the mapping were perfect, and only the policy's view of the
  readings is corrupted (docs/NOISE.md).

``exact`` (:class:`ExactLidar`): a beam is the segment of length ``max_range`` from the
agent's cell centre (Amanatides-Woo traversal). It visits every cell whose closed square the
segment meets, in order of entry, and anything that is not free stops it. Where the segment
passes exactly through a cell corner it meets the two side cells and the diagonal cell at
once and stops there if any of them is occupied: it never slips between two wall cells that
touch at a corner, and it still sees the inside corner cell of a room.

``sampled`` (:class:`SampledLidar`), the authors' rule: a beam visits the cells
``(round(r * sin(theta)), round(r * cos(theta)))`` for ``r = 1 .. max_range`` (round half
to even), and only an occupied cell stops it; unknown (outside) cells do not. Consecutive
samples can skip a cell, so a beam can pass diagonally between two wall cells that touch at
a corner and see what lies behind. Should such a beam reach the edge of the padded map
array, it ends at the last cell inside.

A new sensor model is a :class:`LidarModel` subclass, named in :class:`LidarConfig` by its
import path (``"package.module:ClassName"``), so it plugs in without editing this package:
``trace`` and ``stop_on_unknown`` say where beams go (both backends walk the same table),
and :meth:`LidarModel.observe` turns what the beams measured into what the robot reads,
after every scan on both backends; the base one adds the config's noise and dropouts, so
an override that calls ``super().observe`` keeps them.

Example:
    >>> class HalfRange(ExactLidar):  # the robot reads half of every distance
    ...     def observe(self, readings, generator):
    ...         return readings / 2
    >>> HalfRange(LidarConfig()).observe(torch.ones(2, 31), None).max().item()
    0.5
    >>> lidar_model_class("ccrl.env.lidar:SampledLidar") is SampledLidar
    True
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch

from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN
from ccrl.settings import bounded, described

# Two boundary crossings closer than this (in cells along the beam) are one corner crossing.
_CORNER_TOLERANCE = 1e-9
NO_STOP = np.iinfo(np.int32).max
#: The models :class:`LidarConfig` can name without an import path (:data:`LIDAR_MODELS`).
MODEL_NAMES = ("exact", "sampled")
#: Upper bounds of the beam layout (``env.lidar.*`` checks them too). A ray table holds
#: ``num_beams x 4 headings x ~2 * max_range`` cell offsets and every scan walks all of
#: them: 360 beams (one a degree) and 1000 cells (15 times the side of the largest bundled
#: map) already make a 33 MB table and slow steps, and an infinite range never ends.
MAX_BEAMS = 360
MAX_RANGE = 1000.0


@dataclass(frozen=True)
class LidarConfig:
    """The lidar model and its beam layout: ``num_beams`` beams spaced ``step_deg`` apart,
    centred on the heading, ``max_range`` cells long.

    ``model`` is a registered name (``"exact"``, ``"sampled"``) or the import path of a
    :class:`LidarModel` subclass, ``"package.module:ClassName"`` or
    ``"package.module.ClassName"`` (see :func:`lidar_model_class`).

    Sensor noise, applied by :meth:`LidarModel.observe` to every reading of every model:

    * ``range_noise``: standard deviation of the zero-mean Gaussian added to each reading,
      in reading units (a fraction of ``max_range``: 0.02 is one cell at range 50);
    * ``dropout``: probability that a beam returns no echo and reads the maximum range
      (1.0), as a real lidar reports a beam lost on a dark or glancing surface.

    Both are drawn independently per beam and per step; the noisy reading is clipped to
    [0, 1]. With both 0 (the default) the readings are exactly the measured ones and no
    random number is drawn.
    """

    model: str = described(
        "exact", "Lidar model: exact (cell-exact traversal), sampled (the authors' beams) "
                 "or package.module:Class of a LidarModel of your own")
    num_beams: int = bounded(31, ge=1, le=MAX_BEAMS, help="Beams, centred on the heading (a "
                                                          "network reads as many as it was "
                                                          "trained with)")
    step_deg: float = bounded(9.0, gt=0.0, le=360.0, help="Degrees between neighbouring "
                                                          "beams")
    max_range: float = bounded(50.0, gt=0.0, le=MAX_RANGE, help="Range in cells; readings "
                                                                "are distances divided by it")
    range_noise: float = bounded(0.0, ge=0.0, help="Std of Gaussian noise on each reading, "
                                                   "as a fraction of max_range (0: none)")
    dropout: float = bounded(0.0, ge=0.0, le=1.0, help="Probability a beam returns no "
                                                       "echo and reads max range (0: none)")

    def __post_init__(self):
        if self.model not in MODEL_NAMES:
            lidar_model_class(self.model)  # a one-line ValueError now, not at the first env
        if not (isinstance(self.num_beams, (int, np.integer)) and 1 <= self.num_beams <= MAX_BEAMS):
            raise ValueError(f"lidar num_beams must be an integer in [1, {MAX_BEAMS}], got "
                             f"{self.num_beams!r}")
        if not 0 < self.step_deg <= 360:  # NaN fails it too
            raise ValueError(f"lidar step_deg must be in (0, 360] degrees, got {self.step_deg}")
        if not 0 < self.max_range <= MAX_RANGE:
            raise ValueError(f"lidar max_range must be in (0, {MAX_RANGE:g}] cells, got "
                             f"{self.max_range}")
        if not (math.isfinite(self.range_noise) and self.range_noise >= 0):
            raise ValueError(f"lidar range_noise must be a finite value >= 0, got "
                             f"{self.range_noise}")
        if not 0 <= self.dropout <= 1:  # NaN fails it too
            raise ValueError(f"lidar dropout must be a probability in [0, 1], got "
                             f"{self.dropout}")

    @property
    def noisy(self) -> bool:
        """Whether the readings carry noise or dropouts."""
        return self.range_noise > 0 or self.dropout > 0

    def beam_angles_deg(self, orientation: int) -> np.ndarray:
        first = -(self.num_beams - 1) / 2 * self.step_deg
        return orientation * 90.0 + first + self.step_deg * np.arange(self.num_beams)


def _direction(angle_deg: float) -> tuple[float, float]:
    """(d_row, d_col) of a unit step at ``angle_deg``."""
    angle = math.radians(angle_deg)
    d_row, d_col = math.sin(angle), math.cos(angle)
    # sin/cos of multiples of 90 deg are 1e-16, not 0: snap them so axis beams stay axial.
    return (0.0 if abs(d_row) < 1e-12 else d_row), (0.0 if abs(d_col) < 1e-12 else d_col)


def trace_beam(angle_deg: float, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells met by one exact beam from the origin cell's centre, in order of entry.

    Returns ``offsets`` (int32 [L, 2], row then column) and ``groups`` (int32 [L]): cells of
    one group are met at the same instant (the three cells of a corner crossing).
    """
    d_row, d_col = _direction(angle_deg)
    step_row, step_col = int(np.sign(d_row)), int(np.sign(d_col))
    next_row = 0.5 / abs(d_row) if d_row else math.inf
    next_col = 0.5 / abs(d_col) if d_col else math.inf
    delta_row = 1.0 / abs(d_row) if d_row else math.inf
    delta_col = 1.0 / abs(d_col) if d_col else math.inf

    row = col = group = 0
    offsets, groups = [(0, 0)], [0]
    while min(next_row, next_col) <= max_range:
        if abs(next_row - next_col) <= _CORNER_TOLERANCE:
            offsets += [(row + step_row, col), (row, col + step_col)]
            groups += [group + 1, group + 1]
            row, col, group = row + step_row, col + step_col, group + 1
            next_row += delta_row
            next_col += delta_col
        elif next_row < next_col:
            row, group = row + step_row, group + 1
            next_row += delta_row
        else:
            col, group = col + step_col, group + 1
            next_col += delta_col
        offsets.append((row, col))
        groups.append(group)
    return np.asarray(offsets, dtype=np.int32), np.asarray(groups, dtype=np.int32)


def sample_beam(angle_deg: float, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells visited by one sampled beam: the agent's cell, then the cell under each
    integer radius ``1 .. max_range`` (Python's round, half to even), a repeat of the
    previous cell dropped (it changes nothing). Every cell is its own group."""
    d_row, d_col = _direction(angle_deg)
    offsets = [(0, 0)]
    for radius in range(1, int(max_range) + 1):
        cell = (round(radius * d_row), round(radius * d_col))
        if cell != offsets[-1]:
            offsets.append(cell)
    return np.asarray(offsets, dtype=np.int32), np.arange(len(offsets), dtype=np.int32)


class RayTable:
    """Every beam of every orientation, padded to one length ``L``.

    Arrays (numpy, and torch copies on ``device``): ``offsets`` int32 [4, B, L, 2],
    ``groups`` int32 [4, B, L] (padding: a huge group), ``lengths`` int32 [4, B],
    ``distances`` float32 [4, B, L] (cells), ``free_distance`` float32 [4, B]
    (reading when nothing blocks); ``stop_on_unknown``: whether an unknown cell stops a
    beam as an occupied one does.
    """

    def __init__(self, config: LidarConfig, trace, stop_on_unknown: bool,
                 device: torch.device | str = "cpu"):
        self.config = config
        self.stop_on_unknown = stop_on_unknown
        beams = [
            [trace(angle, config.max_range) for angle in config.beam_angles_deg(o)]
            for o in range(4)
        ]
        length = max(len(offs) for per_o in beams for offs, _ in per_o)
        self.length = length
        shape = (4, config.num_beams)
        self.offsets = np.zeros(shape + (length, 2), dtype=np.int32)
        self.groups = np.full(shape + (length,), NO_STOP, dtype=np.int32)
        self.lengths = np.zeros(shape, dtype=np.int32)
        for o, per_o in enumerate(beams):
            for b, (offs, grp) in enumerate(per_o):
                self.offsets[o, b, : len(offs)] = offs
                self.groups[o, b, : len(grp)] = grp
                self.lengths[o, b] = len(offs)
        self.distances = np.hypot(self.offsets[..., 0], self.offsets[..., 1]).astype(np.float32)
        last = self.lengths - 1
        self.free_distance = np.take_along_axis(self.distances, last[..., None], axis=-1)[..., 0]
        self.to(device)

    def to(self, device: torch.device | str) -> "RayTable":
        self.device = torch.device(device)
        self.offsets_t = torch.as_tensor(self.offsets, dtype=torch.long, device=self.device)
        self.groups_t = torch.as_tensor(self.groups, device=self.device)
        self.valid_t = torch.arange(self.length, device=self.device) < torch.as_tensor(
            self.lengths, device=self.device
        ).unsqueeze(-1)
        self.distances_t = torch.as_tensor(self.distances, device=self.device)
        return self

    def kernel_arguments(self) -> tuple:
        """The table as the tuple :mod:`ccrl.env.kernels` takes."""
        return (self.offsets, self.groups, self.lengths, self.distances, self.free_distance,
                np.float32(self.config.max_range), self.stop_on_unknown)


class LidarModel:
    """A lidar model: its ray table, built once from a :class:`LidarConfig`, and batch scans.

    Subclasses say how a beam is traced (``trace``) and whether unknown cells stop a beam
    (``stop_on_unknown``); scanning is the same table walk for every model, on both backends.
    :meth:`observe` is the hook for what the robot reads of it (here: the config's noise).
    """

    name: ClassVar[str]
    stop_on_unknown: ClassVar[bool]

    def __init__(self, config: LidarConfig = LidarConfig(), device: torch.device | str = "cpu"):
        self.config = config
        self.table = RayTable(config, type(self).trace, self.stop_on_unknown, device)

    @staticmethod
    def trace(angle_deg: float, max_range: float) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    @property
    def num_beams(self) -> int:
        return self.config.num_beams

    def scan(self, ground_truth: torch.Tensor, known: torch.Tensor, position: torch.Tensor,
             orientation: torch.Tensor, marks: torch.Tensor | None = None) -> torch.Tensor:
        """:func:`scan_torch` with this model's table."""
        return scan_torch(self.table, ground_truth, known, position, orientation, marks)

    def observe(self, readings: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """What the robot reads, from what the beams measured: the config's ``range_noise``
        and ``dropout`` (:class:`LidarConfig`); ``readings`` itself when both are 0.

        The env calls it after every scan, on either backend, with the readings of the
        copies just scanned (float32 [n, B], distance / ``max_range`` in [0, 1]) and its
        own sensor generator (on the env's device, reseeded by ``set_seed``: draw noise
        from it and rollouts stay reproducible). Return a new tensor of the same shape,
        values in [0, 1] (the observation spec's bounds). It changes only the readings:
        which cells became known was settled by the scan.
        """
        return add_sensor_noise(readings, self.config, generator)


def add_sensor_noise(readings: torch.Tensor, config: LidarConfig,
                     generator: torch.Generator | None) -> torch.Tensor:
    """``readings`` (float32 [n, B] in [0, 1]) as a noisy lidar reports them: plus a
    Gaussian of std ``config.range_noise``, then each beam lost with probability
    ``config.dropout`` (reads 1.0), clipped to [0, 1]. Draws from ``generator`` only what
    is switched on (the Gaussians first, then the dropouts), nothing when neither is."""
    if not config.noisy:
        return readings
    noisy = readings
    if config.range_noise > 0:
        noise = torch.randn(readings.shape, generator=generator, device=readings.device)
        noisy = noisy + config.range_noise * noise
    if config.dropout > 0:
        lost = torch.rand(readings.shape, generator=generator, device=readings.device)
        noisy = torch.where(lost < config.dropout, 1.0, noisy)
    return noisy.clamp(0.0, 1.0)


class ExactLidar(LidarModel):
    """Cell-exact segment traversal; anything not free stops a beam (ccrl's default)."""

    name, stop_on_unknown = "exact", True
    trace = staticmethod(trace_beam)


class SampledLidar(LidarModel):
    """The authors' beams sampled at integer radii; only occupied cells stop a beam."""

    name, stop_on_unknown = "sampled", False
    trace = staticmethod(sample_beam)


LIDAR_MODELS: dict[str, type[LidarModel]] = {model.name: model for model in (ExactLidar, SampledLidar)}


def lidar_model_class(model: str) -> type[LidarModel]:
    """The :class:`LidarModel` subclass ``model`` names: a key of :data:`LIDAR_MODELS` or an
    import path, ``"package.module:ClassName"`` or ``"package.module.ClassName"`` (the
    module must be importable: installed, or its folder on ``sys.path``).

    Raises a one-line ``ValueError`` naming ``model`` when it is neither.
    """
    if model in LIDAR_MODELS:
        return LIDAR_MODELS[model]
    module_name, _, class_name = model.partition(":") if ":" in model else model.rpartition(".")
    expected = f"one of {MODEL_NAMES} or an import path 'package.module:ClassName'"
    if not module_name or not class_name:
        raise ValueError(f"lidar model must be {expected}, got {model!r}")
    try:
        found = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ValueError(f"lidar model {model!r} cannot be imported ({reason}); "
                         f"give {expected}") from None
    if not (isinstance(found, type) and issubclass(found, LidarModel)):
        raise ValueError(f"lidar model {model!r} is not a LidarModel subclass, got {found!r}")
    return found


def make_lidar(lidar: LidarConfig | LidarModel | dict = LidarConfig(),
               device: torch.device | str = "cpu") -> LidarModel:
    """The model a :class:`LidarConfig` (or a dict of its fields, as configs and
    ``gym.make`` pass it) names, by registered name or import path; a ready
    :class:`LidarModel` is moved to ``device``."""
    if isinstance(lidar, LidarModel):
        lidar.table.to(device)
        return lidar
    if isinstance(lidar, dict):
        lidar = LidarConfig(**lidar)
    return lidar_model_class(lidar.model)(lidar, device)


def scan_torch(
    table: RayTable,
    ground_truth: torch.Tensor,
    known: torch.Tensor,
    position: torch.Tensor,
    orientation: torch.Tensor,
    marks: torch.Tensor | None = None,
) -> torch.Tensor:
    """Scan from every copy (or every robot of every copy) with batched indexing; updates
    ``known`` in place.

    ``ground_truth`` / ``known``: uint8 [N, H, W]; ``position`` long [N, 2] (row, col) or
    [N, R, 2], R robots marking their copy's one known map; ``orientation`` long [N] or
    [N, R]. ``marks`` (bool [N, R, H, W], for R robots): set where each robot's beams met a
    cell of the building (the cells its scan marks, new or not). Returns the normalised
    readings, float32 [N, B] or [N, R, B].
    """
    n, height, width = ground_truth.shape
    cells = position[..., None, None, :] + table.offsets_t[orientation]  # [N, (R,) B, L, 2]
    rows, cols = cells[..., 0], cells[..., 1]
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    # A beam ends at the array edge: entries from the first one outside on are never reached.
    reached = table.valid_t[orientation] & (inside.long().cumprod(-1) > 0)
    # Cells past a beam's stop may lie outside the array; their values never matter.
    rows, cols = rows.clamp(0, height - 1), cols.clamp(0, width - 1)
    copy = torch.arange(n, device=known.device).reshape(n, *[1] * (rows.ndim - 1))
    truth = ground_truth[copy, rows, cols]
    groups = table.groups_t[orientation]
    stops = (truth != FREE) if table.stop_on_unknown else (truth == OCCUPIED)
    blocked = stops & reached
    stop_group = torch.where(blocked, groups, NO_STOP).amin(dim=-1, keepdim=True)
    visible = (groups <= stop_group) & reached  # unblocked beams: every entry reached
    # Robots of one copy that see one cell write the same value: the union, in any order.
    known[copy.expand_as(rows)[visible], rows[visible], cols[visible]] = truth[visible]
    if marks is not None:
        met = visible & (truth != UNKNOWN)
        robot = torch.arange(marks.shape[1], device=known.device).reshape(1, -1, 1, 1)
        marks[copy.expand_as(rows)[met], robot.expand_as(rows)[met], rows[met], cols[met]] = True

    distances = table.distances_t[orientation]
    stopped_here = blocked & (groups == stop_group)
    hit = torch.where(stopped_here, distances, math.inf).amin(dim=-1)
    last = distances.gather(-1, (reached.sum(-1, keepdim=True) - 1)).squeeze(-1)
    reading = torch.where(torch.isfinite(hit), hit, last)
    return (reading / table.config.max_range).clamp_(0.0, 1.0)
