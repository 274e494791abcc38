"""A new generated building in every episode (FreshBuildings): each one checked, seeded by
the env, and played exactly as on the building alone."""

import numpy as np
import pytest
import torch

from ccrl.env.builders import make_env
from ccrl.env.building_stream import BuildingStream, FreshBuildings
from ccrl.env.buildings import BuildingSpec, generate_building
from ccrl.env.frontier import FrontierPolicy
from ccrl.env.simulator import ExplorationEnv

SMALL = BuildingSpec(features=("loops", "rooms"), difficulty=0.2, rows=(16, 22), cols=(16, 22),
                     max_steps=120)


def _sources_per_episode(env, steps: int) -> list[str]:
    """The building of every episode the env's copies start within ``steps`` steps."""
    simulator = env.base_env
    td = env.reset()
    played = list(simulator.maps.sources)
    for _ in range(steps):
        step, td = env.step_and_maybe_reset(FrontierPolicy()(td))
        restarted = step["next", "done"].reshape(-1).nonzero().reshape(-1)
        played += [simulator.maps.sources[int(copy)] for copy in restarted]
    return played


def test_every_episode_plays_a_building_no_episode_played_before():
    env = make_env(FreshBuildings(SMALL), 3, seed=0, keep_raw=True, max_steps=40)
    played = _sources_per_episode(env, 120)
    assert len(played) > 3 + 3  # episodes ended and restarted on new buildings
    assert len(set(played)) == len(played)
    assert all(source.startswith("generated:loops+rooms") for source in played)
    assert env.base_env.maps.drawn == len(played)


def test_the_stream_follows_the_env_seed():
    def series(seed):
        env = make_env(FreshBuildings(SMALL), 2, seed=seed, keep_raw=True, max_steps=40)
        return _sources_per_episode(env, 80)

    first = series(4)
    assert series(4) == first
    assert not set(series(5)) & set(first)


def test_each_building_is_the_generator_s_own_and_passed_its_check():
    env = ExplorationEnv(FreshBuildings(SMALL), 2, seed=7, backend="torch")
    env.reset()
    stream = env.maps
    assert isinstance(stream, BuildingStream)
    for slot, building in enumerate(stream.grid_maps):
        again = generate_building(SMALL, stream.series, stream.drawn - 2 + slot)
        assert np.array_equal(again.grid, building.grid)
        height, width = building.grid.shape
        assert stream.extent[slot].tolist() == [height, width]
        assert stream.num_cells[slot] == building.num_cells
        assert torch.equal(stream.base_grid[slot, :height, :width], torch.tensor(building.grid))
        assert (stream.base_grid[slot, height:] == 128).all()
        assert (stream.base_grid[slot, :, width:] == 128).all()
        free = stream.free_cells[slot, : stream.free_counts[slot]]
        assert free.tolist() == np.argwhere(building.grid == 0).tolist()
    # The torch backend scans each slot through its own building's extent.
    windows = {(height, width) for height, width, _ in env.dynamics.windows}
    assert windows == {tuple(extent) for extent in stream.extent.tolist()}


@pytest.mark.parametrize("backend", ["numba", "torch"])
@pytest.mark.parametrize("lidar", ["exact", "sampled"])
def test_an_episode_on_a_refilled_slot_is_the_episode_on_that_building_alone(backend, lidar):
    # The stream draws no numbers from the env's episode stream, and every beam ends at the
    # building's own edge: the same obstacles, start and steps as an env of that map alone.
    fresh = make_env(FreshBuildings(SMALL), 1, seed=3, keep_raw=True, backend=backend,
                     lidar={"model": lidar}, max_steps=120)
    played = fresh.rollout(120, FrontierPolicy())
    building = fresh.base_env.maps.grid_maps[0]
    alone = make_env(building, 1, seed=3, keep_raw=True, backend=backend,
                     lidar={"model": lidar}, max_steps=120).rollout(120, FrontierPolicy())
    height, width = building.grid.shape
    assert played.shape == alone.shape
    for key in ("position", "orientation", "lidar", "explore_rate", "reward", "done"):
        assert torch.equal(played["next", key], alone["next", key]), key
    assert torch.equal(played["next", "known_map"][..., :height, :width],
                       alone["next", "known_map"])
    assert (played["next", "known_map"][..., height:, :] == 128).all()
