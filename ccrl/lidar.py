"""The 2-D lidar model: cell-exact beam traversal, precomputed as ray tables.

The agent always stands at a cell centre, so the cells a beam passes through depend only
on the beam's direction, never on the agent's position. :class:`RayTable` walks every beam
once with an Amanatides-Woo grid traversal and stores, per orientation and beam, the
ordered cell offsets ``(d_row, d_col)`` it crosses. Scanning is then a lookup along those
offsets: :func:`scan_torch` here (batched indexing, any device) or the compiled CPU kernel
in :mod:`ccrl.kernels`; both read the same table.

Beam model (documented in the README):

* Orientation ``o`` points at ``o * 90`` degrees, where 0 deg is +column and 90 deg is
  +row (down), so angles grow clockwise on screen. Beam ``b`` points at
  ``o * 90 + first_angle + b * step`` degrees: by default 31 beams from -135 to +135 deg.
* A beam is the segment of length ``max_range`` cells from the agent's cell centre.
  It makes known every cell whose closed square the segment meets, in order of entry,
  up to and including the first occupied cell (anything that is not free blocks).
* Where the segment passes exactly through a cell corner it meets the two side cells and
  the diagonal cell at the same instant. If any of the three is occupied the beam stops
  at that corner with all three known: it never passes between two wall cells that touch
  at a corner, and it still sees the inside corner cell of a room, which no other beam
  can reach.
* Reading = Euclidean distance in cells from the agent's cell centre to the blocking
  cell's centre (the nearest one when a corner meets two), or to the last cell reached
  when nothing blocks, divided by ``max_range`` and clipped to ``[0, 1]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ccrl.maps import FREE

# Two boundary crossings closer than this (in cells along the beam) are one corner crossing.
_CORNER_TOLERANCE = 1e-9
NO_STOP = np.iinfo(np.int32).max


@dataclass(frozen=True)
class LidarConfig:
    """Beam layout: ``num_beams`` beams spaced ``step_deg`` apart, centred on the heading."""

    num_beams: int = 31
    step_deg: float = 9.0
    max_range: float = 50.0

    def __post_init__(self):
        if self.num_beams < 1:
            raise ValueError(f"lidar num_beams must be >= 1, got {self.num_beams}")
        if self.max_range <= 0:
            raise ValueError(f"lidar max_range must be > 0, got {self.max_range}")

    def beam_angles_deg(self, orientation: int) -> np.ndarray:
        first = -(self.num_beams - 1) / 2 * self.step_deg
        return orientation * 90.0 + first + self.step_deg * np.arange(self.num_beams)


def trace_beam(angle_deg: float, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells met by one beam from the origin cell's centre, in order of entry.

    Returns ``offsets`` (int32 [L, 2], row then column) and ``groups`` (int32 [L]): cells of
    one group are met at the same instant (the three cells of a corner crossing).
    """
    angle = math.radians(angle_deg)
    d_row, d_col = math.sin(angle), math.cos(angle)
    # sin/cos of multiples of 90 deg are 1e-16, not 0: snap them so axis beams stay axial.
    d_row = 0.0 if abs(d_row) < 1e-12 else d_row
    d_col = 0.0 if abs(d_col) < 1e-12 else d_col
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


class RayTable:
    """Every beam of every orientation, padded to one length ``L``.

    Arrays (numpy, and torch copies on ``device``): ``offsets`` int32 [4, B, L, 2],
    ``groups`` int32 [4, B, L] (padding: a huge group), ``lengths`` int32 [4, B],
    ``distances`` float32 [4, B, L] (cells), ``free_distance`` float32 [4, B]
    (reading when nothing blocks).
    """

    def __init__(self, config: LidarConfig = LidarConfig(), device: torch.device | str = "cpu"):
        self.config = config
        beams = [
            [trace_beam(angle, config.max_range) for angle in config.beam_angles_deg(o)]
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
        self.free_distance_t = torch.as_tensor(self.free_distance, device=self.device)
        return self


def scan_torch(
    table: RayTable,
    ground_truth: torch.Tensor,
    known: torch.Tensor,
    position: torch.Tensor,
    orientation: torch.Tensor,
) -> torch.Tensor:
    """Scan from every copy with batched indexing; updates ``known`` in place.

    ``ground_truth`` / ``known``: uint8 [N, H, W]; ``position`` long [N, 2] (row, col);
    ``orientation`` long [N]. Returns the normalised readings, float32 [N, B].
    """
    n, height, width = ground_truth.shape
    cells = position[:, None, None, :] + table.offsets_t[orientation]  # [N, B, L, 2]
    # Cells past a beam's stop may lie outside the array; their values never matter.
    rows = cells[..., 0].clamp(0, height - 1)
    cols = cells[..., 1].clamp(0, width - 1)
    copy = torch.arange(n, device=known.device)[:, None, None]
    truth = ground_truth[copy, rows, cols]
    groups = table.groups_t[orientation]
    blocked = (truth != FREE) & table.valid_t[orientation]
    stop_group = torch.where(blocked, groups, NO_STOP).amin(dim=-1, keepdim=True)
    visible = groups <= stop_group  # padding groups are NO_STOP: visible only when unblocked
    visible &= table.valid_t[orientation]
    known[copy.expand_as(rows)[visible], rows[visible], cols[visible]] = truth[visible]

    distances = table.distances_t[orientation]
    stopped_here = blocked & (groups == stop_group)
    hit = torch.where(stopped_here, distances, math.inf).amin(dim=-1)
    reading = torch.where(torch.isfinite(hit), hit, table.free_distance_t[orientation])
    return (reading / table.config.max_range).clamp_(0.0, 1.0)
