"""Behaviour of ccrl.env.maps.grid: the measures of a grid."""

from __future__ import annotations

import numpy as np
from test_maps import room

from ccrl.env.maps import OCCUPIED, UNKNOWN, obstacle_candidates


def test_obstacle_candidates_are_free_cells_with_an_all_free_3x3():
    cells = room(4, 5)  # free rows 1-4, columns 1-5: candidates rows 2-3, columns 2-4 ...
    cells[2, 4] = OCCUPIED  # ... less those within one cell of this wall
    assert {tuple(cell) for cell in np.argwhere(obstacle_candidates(cells))} == {(2, 2), (3, 2)}


def test_obstacle_candidates_do_not_change_with_padding():
    cells = room(6, 7)
    padded = np.pad(cells, 12, constant_values=UNKNOWN)
    np.testing.assert_array_equal(obstacle_candidates(padded)[12:-12, 12:-12], obstacle_candidates(cells))
    assert np.count_nonzero(obstacle_candidates(padded)) == 4 * 5
