"""Odometry slip: the robot's belief about where it is drifts, so the map it builds is wrong.

The paper's robot knows its pose exactly. A real one integrates wheel odometry, whose error
grows with the distance driven. :class:`Odometry` models the simplest such error on the
grid: each forward move that succeeds is miscounted with probability ``slip``, by one cell
along the heading, short or long with equal chance (the wheel slips or skids). The errors
add up, a random walk of the believed position about the true one, until the episode ends.
Turns are counted exactly: a quarter turn is the one thing a grid robot cannot get a little
wrong.

What changes. The lidar still scans from the true pose, and the exploration rate, the
reward, success and collisions still count the true cells. But each cell a scan reveals is
written into the *believed* map once, when it is first revealed, at the place the believed
pose puts it (the true cell plus the error accumulated so far); a write that falls outside
the map's array is lost. The observation (``known_map``, ``position`` and ``explored_box``,
and so the LEM and the GEM built from them) is the belief. So after a slip the robot sees
walls where there are none and free cells where walls are, and a planner on the known map
plans on the wrong one.

Seeded from its own stream (:meth:`ExplorationEnv._set_seed`), so a slipping robot meets the
same obstacles and start poses as a precise one. At ``slip=0`` the env keeps no belief and
draws nothing, and its rollouts are unchanged bit for bit.
"""

from __future__ import annotations

import torch

from ccrl.env.actions import HEADINGS
from ccrl.env.maps import UNKNOWN, explored_box


def check_slip(slip: float) -> float:
    """``slip`` as a float, or a one-line ``ValueError`` if it is no probability."""
    if not 0.0 <= float(slip) <= 1.0:
        raise ValueError(f"odometry_slip must be in [0, 1], got {slip}")
    return float(slip)


class Odometry:
    """The believed poses and maps of ``num_envs`` copies on maps of ``shape`` (H, W).

    ``offset`` long [N, 2] is each copy's believed minus true position; ``known`` uint8
    [N, H, W] its believed map and ``explored_box`` long [N, 4] that map's box of known
    cells (top, left, bottom, right). ``slipped`` bool [N] says which copies' last step
    slipped, ``slips`` long [N] how many times each copy slipped this episode.
    """

    def __init__(self, slip: float, num_envs: int, shape: tuple[int, int],
                 device: torch.device):
        self.slip = check_slip(slip)
        self.shape = shape
        self.headings = torch.tensor(HEADINGS, dtype=torch.long, device=device)
        self.offset = torch.zeros(num_envs, 2, dtype=torch.long, device=device)
        self.known = torch.full((num_envs, *shape), UNKNOWN, dtype=torch.uint8, device=device)
        self.explored_box = torch.zeros(num_envs, 4, dtype=torch.long, device=device)
        self.slipped = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self.slips = torch.zeros(num_envs, dtype=torch.long, device=device)

    def start(self, copies: torch.Tensor, known: torch.Tensor, box: torch.Tensor) -> None:
        """New episodes for ``copies``: no error yet, so the belief is the first scan."""
        self.offset[copies] = 0
        self.known[copies] = known[copies]
        self.explored_box[copies] = box[copies]
        self.slipped[copies] = False
        self.slips[copies] = 0

    def advance(self, moved: torch.Tensor, orientation: torch.Tensor, before: torch.Tensor,
                known: torch.Tensor, generator: torch.Generator) -> None:
        """After a step: ``moved`` bool [N] (a forward move that happened), the headings
        ``orientation`` long [N], the true known map ``before`` and after (``known``)."""
        # Two draws per copy every step, whatever happened, so the stream stays aligned.
        chance = torch.rand(moved.shape, generator=generator, device=moved.device)
        sign = torch.randint(0, 2, moved.shape, generator=generator, device=moved.device) * 2 - 1
        self.slipped = moved & (chance < self.slip)
        self.slips += self.slipped
        self.offset += (self.slipped * sign).unsqueeze(-1) * self.headings[orientation]

        copy, row, col = (known != before).nonzero(as_tuple=True)
        to_row, to_col = row + self.offset[copy, 0], col + self.offset[copy, 1]
        inside = (to_row >= 0) & (to_row < self.shape[0]) & (to_col >= 0) & (to_col < self.shape[1])
        self.known[copy[inside], to_row[inside], to_col[inside]] = known[copy, row, col][inside]
        self.explored_box.copy_(explored_box(self.known))

    def believed(self, position: torch.Tensor) -> torch.Tensor:
        """Where the copies believe they are (long [N, 2]), kept inside the map's array."""
        believed = position + self.offset
        return torch.stack([believed[:, 0].clamp(0, self.shape[0] - 1),
                            believed[:, 1].clamp(0, self.shape[1] - 1)], dim=-1)
