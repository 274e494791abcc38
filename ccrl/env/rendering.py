"""RGB pictures of maps and exploration episodes (numpy only, no plotting library)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ccrl.env.actions import HEADINGS
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN

# The paper's display convention: obstacles black, unknown gray, free white.
KNOWN_COLOURS = {FREE: (255, 255, 255), OCCUPIED: (0, 0, 0), UNKNOWN: (128, 128, 128)}
# Cells the agent has not seen yet: pale versions, so the unexplored part stays readable.
UNSEEN_COLOURS = {FREE: (225, 225, 235), OCCUPIED: (150, 150, 160), UNKNOWN: (128, 128, 128)}
OBSTACLE_COLOUR = (40, 90, 220)
TRAIL_COLOUR = (230, 60, 60)
AGENT_COLOUR = (140, 0, 0)
#: Each robot's trajectory colour in a team (robot ``i``: ``[i % len]``), also the frame
#: around its square (its cell); robot 0's is the one robot's.
TRAIL_COLOURS = (TRAIL_COLOUR, (40, 170, 70), (245, 150, 20), (160, 70, 200), (0, 170, 170),
                 (220, 60, 170), (150, 100, 40), (120, 120, 0))


def map_to_rgb(grid: np.ndarray, colours=KNOWN_COLOURS) -> np.ndarray:
    """uint8 [H, W, 3] picture of a 0/128/255 grid, one pixel per cell."""
    rgb = np.empty(grid.shape + (3,), dtype=np.uint8)
    for value, colour in colours.items():
        rgb[grid == value] = colour
    return rgb


def upscale(rgb: np.ndarray, scale: int) -> np.ndarray:
    return np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)


def render_exploration(
    base_grid: np.ndarray,
    ground_truth: np.ndarray,
    known: np.ndarray,
    trail: np.ndarray,
    orientation: int | Sequence[int],
    scale: int = 8,
) -> np.ndarray:
    """Picture of one copy: ground truth, known map, random obstacles, trails and robots.

    ``trail`` is long [T, 2] (row, col), the robot's cells from the episode start to now,
    or [R, T, 2] for a team of R; ``orientation`` 0..3 as in :mod:`ccrl.env.actions`, one
    per robot. Robot ``i``'s trajectory and the frame around its square are drawn in
    ``TRAIL_COLOURS[i]`` (later robots' trajectories over earlier ones').
    """
    seen = known != UNKNOWN
    rgb = np.where(seen[..., None], map_to_rgb(known), map_to_rgb(ground_truth, UNSEEN_COLOURS))
    obstacles = (ground_truth == OCCUPIED) & (base_grid != OCCUPIED)
    rgb[obstacles] = OBSTACLE_COLOUR
    trails = np.asarray(trail).reshape(-1, *np.shape(trail)[-2:])
    colours = [TRAIL_COLOURS[robot % len(TRAIL_COLOURS)] for robot in range(len(trails))]
    for cells, colour in zip(trails, colours):
        rgb[cells[:, 0], cells[:, 1]] = colour
    for cells, colour in zip(trails, colours):  # a teammate's trajectory may cross its cell
        rgb[cells[-1, 0], cells[-1, 1]] = colour
    image = upscale(rgb, scale)

    for cells, heading in zip(trails, np.atleast_1d(orientation)):
        _draw_robot(image, *cells[-1], int(heading), scale)
    # Show the building with a one-cell margin, not the padding added on load.
    rows, cols = np.nonzero(base_grid != UNKNOWN)
    top, left = max(rows.min() - 1, 0) * scale, max(cols.min() - 1, 0) * scale
    return image[top : (rows.max() + 2) * scale, left : (cols.max() + 2) * scale]


def _draw_robot(image: np.ndarray, row: int, col: int, orientation: int, scale: int) -> None:
    """A filled square on cell (row, col) of ``image`` with a tick along the heading."""
    top, left = row * scale, col * scale
    margin = max(scale // 5, 0)
    image[top + margin : top + scale - margin, left + margin : left + scale - margin] = AGENT_COLOUR
    d_row, d_col = HEADINGS[orientation]
    centre_r, centre_c = top + scale // 2, left + scale // 2
    for t in range(scale // 2 + 1):
        r = np.clip(centre_r + d_row * t, 0, image.shape[0] - 1)
        c = np.clip(centre_c + d_col * t, 0, image.shape[1] - 1)
        image[r, c] = (255, 220, 0)
