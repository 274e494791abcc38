"""The lidar models against brute-force references: the exact traversal against segment
geometry, the sampled beams against the authors' rule written out plainly."""

import math

import numpy as np
import pytest
import torch

from ccrl.env import kernels
from ccrl.env.lidar import (
    ExactLidar,
    LidarConfig,
    SampledLidar,
    make_lidar,
    sample_beam,
    scan_torch,
    trace_beam,
)
from ccrl.env.maps import FREE, OCCUPIED, UNKNOWN

EPS = 1e-9


def reference_scan(truth: np.ndarray, row: int, col: int, angles_deg, max_range: float):
    """Obviously correct, slow: intersect each beam segment with every cell's closed square
    (slab test), sort by entry distance, stop at the first entry distance where an occupied
    cell is met. Returns the known map and the normalised readings."""
    known = np.full_like(truth, UNKNOWN)
    known[row, col] = truth[row, col]
    readings = []
    reach = int(max_range) + 2
    for angle in angles_deg:
        d_row, d_col = math.sin(math.radians(angle)), math.cos(math.radians(angle))
        hits = []  # (entry distance, row, col)
        for dr in range(-reach, reach + 1):
            for dc in range(-reach, reach + 1):
                r, c = row + dr, col + dc
                if not (0 <= r < truth.shape[0] and 0 <= c < truth.shape[1]):
                    continue
                t_low, t_high = 0.0, max_range
                for centre, d in ((dr, d_row), (dc, d_col)):
                    low, high = centre - 0.5, centre + 0.5
                    if abs(d) < 1e-12:
                        if not low <= 0.0 <= high:
                            t_low, t_high = 1.0, 0.0
                        continue
                    a, b = sorted((low / d, high / d))
                    t_low, t_high = max(t_low, a), min(t_high, b)
                if t_low <= t_high + EPS:
                    hits.append((t_low, r, c))
        blocked = [t for t, r, c in hits if truth[r, c] != FREE]
        stop = min(blocked) if blocked else math.inf
        seen = [(t, r, c) for t, r, c in hits if t <= stop + EPS]
        for _, r, c in seen:
            known[r, c] = truth[r, c]
        if blocked:
            met = [(r, c) for t, r, c in seen if abs(t - stop) <= EPS and truth[r, c] != FREE]
        else:
            last = max(t for t, _, _ in seen)
            met = [(r, c) for t, r, c in seen if abs(t - last) <= EPS]
        distance = (min if blocked else max)(math.hypot(r - row, c - col) for r, c in met)
        readings.append(min(distance / max_range, 1.0))
    return known, np.array(readings, dtype=np.float32)


def random_world(rng: np.random.Generator, size: int, wall_density: float) -> np.ndarray:
    truth = np.where(rng.random((size, size)) < wall_density, OCCUPIED, FREE).astype(np.uint8)
    truth[[0, -1], :] = OCCUPIED
    truth[:, [0, -1]] = OCCUPIED
    return truth


@pytest.mark.parametrize("seed", range(6))
def test_scans_match_the_geometric_reference(seed):
    rng = np.random.default_rng(seed)
    config = LidarConfig(max_range=12.0)  # short range keeps the reference quick
    table = ExactLidar(config).table
    copies = 5
    truth = np.stack([random_world(rng, 30, 0.08 + 0.04 * i) for i in range(copies)])
    positions, orientations = [], []
    for n in range(copies):
        free = np.argwhere(truth[n] == FREE)
        positions.append(free[rng.integers(len(free))])
        orientations.append(rng.integers(4))
    position = torch.tensor(np.array(positions), dtype=torch.long)
    orientation = torch.tensor(orientations, dtype=torch.long)

    expected = [
        reference_scan(truth[n], *positions[n], config.beam_angles_deg(orientations[n]),
                       config.max_range)
        for n in range(copies)
    ]
    ground_truth = torch.from_numpy(truth)

    known_torch, readings_torch, known_numba, readings_numba, counts = _scan_both_backends(
        table, ground_truth, position, orientation)

    for n, (known_ref, readings_ref) in enumerate(expected):
        np.testing.assert_array_equal(known_torch[n].numpy(), known_ref)
        np.testing.assert_array_equal(known_numba[n].numpy(), known_ref)
        np.testing.assert_allclose(readings_torch[n].numpy(), readings_ref, atol=1e-6)
        np.testing.assert_allclose(readings_numba[n].numpy(), readings_ref, atol=1e-6)
        assert counts[n] == (known_ref != UNKNOWN).sum()


def _scan_both_backends(table, ground_truth, position, orientation):
    """Known maps and readings from a fresh scan on the torch and the numba backend."""
    copies = len(ground_truth)
    known_torch = torch.full_like(ground_truth, UNKNOWN)
    readings_torch = scan_torch(table, ground_truth, known_torch, position, orientation)
    known_numba = torch.full_like(ground_truth, UNKNOWN)
    readings_numba = torch.zeros(copies, table.config.num_beams)
    counts = torch.zeros(copies, dtype=torch.long)
    box = position.repeat(1, 2).clone()
    # Every copy on the same one map, whose extent is the whole array.
    map_index, extents = np.zeros(copies, dtype=np.int64), np.array([ground_truth.shape[1:]])
    # The kernel's per-robot arrays carry the robot axis: one robot per copy here.
    kernels.scan_copies(np.arange(copies), ground_truth.numpy(), known_numba.numpy(),
                        position[:, None].numpy(), orientation[:, None].numpy(),
                        table.kernel_arguments(), readings_numba[:, None].numpy(),
                        counts.numpy(), box.numpy(), map_index, extents)
    return known_torch, readings_torch, known_numba, readings_numba, counts


def reference_sampled_scan(truth: np.ndarray, row: int, col: int, angles_deg,
                           max_range: float):
    """The authors' rule, one sample at a time: for r = 1 .. max_range the cell
    (round(row + r sin), round(col + r cos)) becomes known; an occupied cell stops the beam;
    the reading is the distance to the last cell visited over the range. A beam that
    reaches the array edge ends at the last cell inside (ccrl's rule for the edge)."""
    known = np.full_like(truth, UNKNOWN)
    known[row, col] = truth[row, col]
    readings = []
    for angle in angles_deg:
        theta = math.radians(angle)
        last = (row, col)
        for radius in range(1, int(max_range) + 1):
            r = round(row + radius * math.sin(theta))
            c = round(col + radius * math.cos(theta))
            if not (0 <= r < truth.shape[0] and 0 <= c < truth.shape[1]):
                break
            known[r, c] = truth[r, c]
            last = (r, c)
            if truth[r, c] == OCCUPIED:
                break
        distance = math.hypot(last[0] - row, last[1] - col)
        readings.append(min(distance / max_range, 1.0))
    return known, np.array(readings, dtype=np.float32)


@pytest.mark.parametrize("seed", range(6))
def test_sampled_scans_match_the_authors_rule(seed):
    rng = np.random.default_rng(100 + seed)
    config = LidarConfig(model="sampled", max_range=20.0 if seed % 2 else 50.0)
    table = SampledLidar(config).table
    copies, size = 6, 40
    worlds = []
    for i in range(copies):
        cells = rng.random((size, size))
        # Walls, free cells and unknown (outside) cells; every other world has no outer
        # wall, so beams run off the array and end at its edge.
        world = np.where(cells < 0.06 + 0.03 * i, OCCUPIED,
                         np.where(cells > 0.9, UNKNOWN, FREE)).astype(np.uint8)
        if i % 2:
            world[[0, -1], :] = world[:, [0, -1]] = OCCUPIED
        worlds.append(world)
    truth = np.stack(worlds)
    positions = [np.argwhere(world == FREE)[rng.integers((world == FREE).sum())]
                 for world in worlds]
    orientations = rng.integers(4, size=copies)
    position = torch.tensor(np.array(positions), dtype=torch.long)
    orientation = torch.tensor(orientations, dtype=torch.long)

    known_torch, readings_torch, known_numba, readings_numba, counts = _scan_both_backends(
        table, torch.from_numpy(truth), position, orientation)
    for n in range(copies):
        known_ref, readings_ref = reference_sampled_scan(
            truth[n], *positions[n], config.beam_angles_deg(orientations[n]), config.max_range)
        np.testing.assert_array_equal(known_torch[n].numpy(), known_ref)
        np.testing.assert_array_equal(known_numba[n].numpy(), known_ref)
        np.testing.assert_allclose(readings_ref, readings_torch[n].numpy(), atol=1e-6)
        assert torch.equal(readings_torch[n], readings_numba[n])
        assert counts[n] == (known_ref != UNKNOWN).sum()


def test_sampled_beam_slips_between_two_walls_touching_at_a_corner():
    # The same corner that stops an exact beam (see the test below): sampled, the
    # 45-degree beam steps from (4, 4)... diagonally past it and sees the far wall.
    truth = np.full((9, 9), FREE, dtype=np.uint8)
    truth[[0, -1], :] = truth[:, [0, -1]] = OCCUPIED
    truth[4, 3] = truth[3, 4] = OCCUPIED
    exact, _ = reference_scan(truth, 3, 3, [45.0], 10.0)
    sampled, _ = reference_sampled_scan(truth, 3, 3, [45.0], 10.0)
    assert exact[5, 5] == UNKNOWN
    assert sampled[5, 5] == FREE and sampled[8, 8] == OCCUPIED


def test_sampled_and_exact_models_are_chosen_by_config():
    assert isinstance(make_lidar(LidarConfig()), ExactLidar)
    sampled = make_lidar(LidarConfig(model="sampled", max_range=5.0))
    assert isinstance(sampled, SampledLidar)
    offsets, groups = sample_beam(45.0, 5.0)
    # round(0.71) = 1, round(1.41) = 1 (a repeat, dropped), round(2.12) = 2, ...
    assert offsets.tolist() == [[0, 0], [1, 1], [2, 2], [3, 3], [4, 4]]
    assert groups.tolist() == list(range(5))
    assert sampled.table.lengths.max() <= 6


def test_beam_stops_between_two_walls_touching_at_a_corner():
    # Walls at (1, 0) and (0, 1) relative to the agent close the 45-degree diagonal.
    truth = np.full((7, 7), FREE, dtype=np.uint8)
    truth[[0, -1], :] = truth[:, [0, -1]] = OCCUPIED
    truth[4, 3] = truth[3, 4] = OCCUPIED
    known, _ = reference_scan(truth, 3, 3, [45.0], 10.0)
    offsets, groups = trace_beam(45.0, 10.0)
    cells = {tuple(o) for o in offsets[groups <= groups[2]]}
    assert {(1, 0), (0, 1), (1, 1)} <= cells  # the corner's three cells, one instant
    assert known[5, 5] == UNKNOWN  # nothing beyond the corner is seen


def test_axis_beam_walks_a_straight_line():
    offsets, groups = trace_beam(0.0, 5.0)
    assert offsets.tolist() == [[0, c] for c in range(6)]
    assert groups.tolist() == list(range(6))


def test_invalid_lidar_config_is_rejected():
    with pytest.raises(ValueError, match="num_beams"):
        LidarConfig(num_beams=0)
    with pytest.raises(ValueError, match="max_range"):
        LidarConfig(max_range=0)
    with pytest.raises(ValueError, match="lidar model must be one of"):
        LidarConfig(model="laser")


@pytest.mark.parametrize("kwargs, message", [
    ({"step_deg": 0.0}, "lidar step_deg must be in (0, 360] degrees, got 0.0"),
    ({"step_deg": math.nan}, "lidar step_deg must be in (0, 360] degrees, got nan"),
    ({"max_range": math.inf}, "lidar max_range must be in (0, 1000] cells, got inf"),
    ({"max_range": 1e6}, "lidar max_range must be in (0, 1000] cells"),
    ({"num_beams": 1_000_000}, "lidar num_beams must be an integer in [1, 360]"),
    ({"num_beams": 2.5}, "lidar num_beams must be an integer in [1, 360], got 2.5"),
])
def test_beam_layouts_that_cannot_work_are_one_line_errors(kwargs, message):
    with pytest.raises(ValueError) as error:
        LidarConfig(**kwargs)
    assert str(error.value).startswith(message) and "\n" not in str(error.value)
