"""One env on a pool of maps: a map per episode from the pool, padding that changes nothing,
both backends alike, seeded, and bad pools named."""

import doctest

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import ccrl.env.map_pool
from ccrl.env.builders import make_env
from ccrl.env.episodes import EpisodeGenerator, EpisodeStart
from ccrl.env.lidar import LidarConfig
from ccrl.env.map_pool import MapPool
from ccrl.env.maps import OCCUPIED, UNKNOWN, GridMap, MapError, load_map
from ccrl.env.simulator import ExplorationEnv

BACKENDS = ["numba", "torch"]
SMALL_POOL = ["tiny/box", "tiny/corridor", "train/l1_loop"]

# A room whose bottom-right corner has a diagonal gap: walls (7, 11) and (8, 10) touch at a
# corner between the free cell (7, 10) and the outside cell (8, 11). A sampled beam slips
# through it into the outside and runs on to the edge of the array, the one place where
# padding the array could change a reading.
CORNER_GAP_ROOM = "\n".join(
    ["############"] + ["#..........#"] * 7 + ["#.........#", "###########"]) + "\n"
#: The free cell before the gap, in the room's text coordinates.
BEFORE_GAP = (7, 10)


@pytest.fixture
def gap_room(tmp_path):
    path = tmp_path / "gap_room.txt"
    path.write_text(CORNER_GAP_ROOM)
    return load_map(path)


def _rollout(env, steps, seed=0):
    generator = torch.Generator().manual_seed(seed)
    td = env.reset()
    outs = []
    for _ in range(steps):
        td["action"] = torch.randint(0, 3, env.batch_size, generator=generator)
        out, td = env.step_and_maybe_reset(td)
        outs.append(out)
    return torch.stack(outs)


class Replay(EpisodeGenerator):
    """Episodes given in advance: the env's copies start exactly as ``start`` says."""

    def __init__(self, start: EpisodeStart):
        self.start = start

    def draw(self, env, copies, generator):
        return EpisodeStart(*(part[copies] for part in self.start))


def _hand_padded(grid_map: GridMap, shape) -> GridMap:
    """The map padded at the bottom and right to ``shape`` as one bigger map of its own."""
    grid = np.full(shape, UNKNOWN, dtype=np.uint8)
    grid[: grid_map.shape[0], : grid_map.shape[1]] = grid_map.grid
    return GridMap(grid, grid_map.name, grid_map.source, grid_map.padding)


# -- drawing maps ------------------------------------------------------------------------
def test_every_episode_plays_a_map_of_the_pool_and_every_map_gets_played():
    env = ExplorationEnv(SMALL_POOL, 48, seed=0)
    pool = env.maps
    counts = torch.zeros(len(pool), dtype=torch.long)
    for _ in range(10):
        td = env.reset()
        maps = td["map_index"]
        counts += torch.bincount(maps, minlength=len(pool))
        # Each copy's ground truth is its own map plus the 4 random obstacles.
        added = env.ground_truth != pool.base_grid[maps]
        assert (added.flatten(1).sum(-1) == 4).all()
        assert (env.ground_truth[added] == OCCUPIED).all()
        # Rows and columns beyond a copy's own map stay outside the building.
        for copy, index in enumerate(maps.tolist()):
            height, width = pool.extent[index].tolist()
            assert (td["known_map"][copy, height:] == UNKNOWN).all()
            assert (td["known_map"][copy, :, width:] == UNKNOWN).all()
        known = (td["known_map"] != UNKNOWN).flatten(1).sum(-1)
        assert torch.equal(td["explore_rate"], (known.double() / pool.num_cells[maps]).float())
    # Uniform: 480 draws over 3 maps, 160 expected each.
    assert counts.min() > 120 and counts.max() < 200, counts


def test_a_masked_reset_draws_new_maps_only_for_the_restarted_copies():
    env = ExplorationEnv(SMALL_POOL, 16, seed=1)
    td = env.reset()
    before = td["map_index"].clone()
    reset = torch.zeros(16, 1, dtype=torch.bool)
    reset[::2] = True
    for _ in range(5):
        td = env.reset(td.set("_reset", reset))
        assert torch.equal(td["map_index"][1::2], before[1::2])
    assert not torch.equal(td["map_index"][::2], before[::2])


def test_a_restarted_copy_reports_the_map_of_its_new_episode():
    env = make_env(SMALL_POOL, 8, seed=0, max_steps=10)
    td = env.reset()
    for _ in range(30):
        td["action"] = torch.randint(0, 3, (8,))
        _, td = env.step_and_maybe_reset(td)
        assert torch.equal(td["map_index"], env.base_env.map_index)
    assert td["map_obs"].shape == (8, 2, 24, 24)


def test_a_pool_of_one_map_is_that_map():
    alone = _rollout(ExplorationEnv("train/l1_loop", 4, seed=3), 60)
    pooled = _rollout(ExplorationEnv(["train/l1_loop"], 4, seed=3), 60)
    assert (alone == pooled).all()
    assert (pooled["next", "map_index"] == 0).all()


# -- padding changes nothing ----------------------------------------------------------------
# The torch backend's replay is slow on a CPU; the backend comparison below ties it to numba's.
@pytest.mark.parametrize("backend", ["numba", pytest.param("torch", marks=pytest.mark.slow)])
@pytest.mark.parametrize("lidar", ["exact", "sampled"])
def test_episodes_on_a_padded_map_are_the_episodes_on_the_map_alone(gap_room, backend, lidar):
    settings = {"backend": backend, "lidar": LidarConfig(model=lidar), "keep_raw": True,
                "native_autoreset": False}
    pooled = make_env([gap_room, "train/l3_rooms"], 12, seed=5, **settings)
    td = pooled.reset()
    simulator = pooled.base_env
    on_room = (td["map_index"] == 0).nonzero().squeeze(-1)
    assert 0 < on_room.numel() < 12
    height, width = gap_room.shape
    assert simulator.maps.shape[0] > height and simulator.maps.shape[1] > width
    pose = simulator.position[on_room].clone(), simulator.orientation[on_room].clone()
    truth = simulator.ground_truth[on_room].clone()
    alone = make_env(gap_room, on_room.numel(), **settings,
                     episodes=Replay(EpisodeStart(truth[:, :height, :width], *pose)))
    # The control: the same room padded as one bigger map of its own. The sampled beams
    # that slip through the gap read differently there.
    padded_alone = make_env(_hand_padded(gap_room, simulator.maps.shape), on_room.numel(),
                            episodes=Replay(EpisodeStart(truth, *pose)), **settings)
    tds = [alone.reset(), padded_alone.reset()]
    generator = torch.Generator().manual_seed(0)
    control_differs = False
    for step in range(120):
        ours, theirs, control = td[on_room], tds[0], tds[1]
        for key in ("lidar", "position", "orientation", "explored_box", "explore_rate",
                    "collision", "map_obs", "aux_obs"):
            assert torch.equal(ours[key], theirs[key]), (key, step)
        assert torch.equal(ours["known_map"][:, :height, :width], theirs["known_map"])
        assert (ours["known_map"][:, height:] == UNKNOWN).all()
        assert (ours["known_map"][:, :, width:] == UNKNOWN).all()
        control_differs |= not torch.equal(control["lidar"], theirs["lidar"])
        # No restarts (a plain step): the replayed episodes run on, collisions and all.
        action = torch.randint(0, 3, (12,), generator=generator)
        td = pooled.step(td.set("action", action))["next"]
        tds = [env.step(part.set("action", action[on_room]))["next"]
               for env, part in zip((alone, padded_alone), tds)]
    for copy in range(on_room.numel()):
        assert np.array_equal(simulator.render(int(on_room[copy])), alone.base_env.render(copy))
    # Exact beams never leave the building; sampled ones do, so there the control differs.
    assert control_differs == (lidar == "sampled")


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_beam_through_a_corner_gap_ends_where_it_ends_on_the_map_alone(gap_room, backend):
    def reading_through_gap(env, copy):
        """Readings and known room after one scan from the cell before the gap."""
        pad = gap_room.padding
        env.position[copy] = torch.tensor([BEFORE_GAP[0] + pad, BEFORE_GAP[1] + pad])
        env.orientation[copy] = 0  # beam 20 points at +45 degrees: down-right, into the gap
        env.known[copy] = UNKNOWN
        env.dynamics.scan(torch.tensor([copy]))
        return env.readings[copy].clone(), env.known[copy, : gap_room.shape[0],
                                                     : gap_room.shape[1]].clone()

    settings = {"backend": backend, "lidar": LidarConfig(model="sampled"), "num_obstacles": 0}
    alone = ExplorationEnv(gap_room, 1, seed=0, **settings)
    alone.reset()
    pooled = ExplorationEnv(["train/l3_rooms", gap_room], 8, seed=0, **settings)
    copy = int((pooled.reset()["map_index"] == 1).nonzero()[0])
    hand = ExplorationEnv(_hand_padded(gap_room, pooled.maps.shape), 1, seed=0, **settings)
    hand.reset()
    expected, known = reading_through_gap(alone, 0)
    assert 0.1 < expected[20] < 1.0  # the beam stops at the array's edge, not at full range
    readings, known_in_pool = reading_through_gap(pooled, copy)
    assert torch.equal(readings, expected) and torch.equal(known_in_pool, known)
    assert reading_through_gap(hand, 0)[0][20] > expected[20]


# -- both backends, seeds ------------------------------------------------------------------
@pytest.mark.parametrize("lidar", ["exact", "sampled"])
def test_numba_and_torch_backends_agree_on_a_pool(lidar):
    runs = [_rollout(ExplorationEnv(SMALL_POOL, 6, backend=backend, seed=2, max_steps=40,
                                    lidar=LidarConfig(model=lidar)), 100)
            for backend in BACKENDS]
    assert (runs[0] == runs[1]).all()
    assert runs[0]["next", "done"].sum() > 6  # episodes ended and restarted on new maps


@pytest.mark.slow
@pytest.mark.parametrize("lidar", ["exact", "sampled"])
def test_numba_and_torch_backends_agree_on_the_paper_levels(lidar):
    levels = [f"paper/l{i}_{name}" for i, name in
              enumerate(("loop", "corridor", "rooms", "corner", "combination"), 1)]
    runs = [_rollout(make_env(levels, 8, backend=backend, seed=4, keep_raw=True,
                              lidar=LidarConfig(model=lidar)), 300)
            for backend in BACKENDS]
    assert (runs[0] == runs[1]).all()
    assert len(runs[0]["next", "map_index"].unique()) == 5


def test_the_same_seed_replays_the_pool_and_another_seed_does_not():
    first = _rollout(ExplorationEnv(SMALL_POOL, 8, seed=7, max_steps=30), 80)
    again = _rollout(ExplorationEnv(SMALL_POOL, 8, seed=7, max_steps=30), 80)
    other = _rollout(ExplorationEnv(SMALL_POOL, 8, seed=8, max_steps=30), 80)
    assert (first == again).all()
    assert not torch.equal(first["next", "map_index"], other["next", "map_index"])


# -- names and bad pools ---------------------------------------------------------------------
def test_the_pool_names_its_maps_by_index():
    env = ExplorationEnv(SMALL_POOL, 2)
    assert env.maps.names == tuple(SMALL_POOL)
    assert env.maps.sources[2].endswith("l1_loop.txt")
    assert env.observation_spec["map_index"].space.n == 3


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_pool_env_passes_torchrls_spec_checks(backend):
    check_env_specs(ExplorationEnv(SMALL_POOL, 3, backend=backend, seed=0))


def test_a_pool_has_no_single_map_attributes_and_says_where_to_look():
    env = ExplorationEnv(SMALL_POOL[:2], 2)
    with pytest.raises(AttributeError, match="pool of 2 maps.*env.maps"):
        env.base_grid  # noqa: B018
    assert not hasattr(env, "grid_map")
    assert ExplorationEnv("tiny/box").base_grid.shape == load_map("tiny/box").shape


def test_an_empty_pool_is_a_one_line_error():
    for build in (lambda: ExplorationEnv([]), lambda: make_env([], 2)):
        with pytest.raises(ValueError, match="at least one map") as error:
            build()
        assert "\n" not in str(error.value)


def test_a_bad_map_in_a_pool_is_a_one_line_error_naming_it(tmp_path):
    cramped = tmp_path / "cramped.txt"
    cramped.write_text("#######\n#.....#\n#######\n")  # no room for random obstacles
    broken = tmp_path / "broken.txt"
    broken.write_text("#####\n#.x.#\n#####\n")
    for bad in (cramped, broken):
        with pytest.raises(MapError, match=bad.name) as error:
            ExplorationEnv(["tiny/box", str(bad)], 2)
        assert "\n" not in str(error.value)


def test_a_pool_on_another_device_than_the_env_is_refused():
    with pytest.raises(ValueError, match="pool is on meta"):
        ExplorationEnv(MapPool(["tiny/box"], device="meta"), 2)


def test_the_module_example_runs():
    result = doctest.testmod(ccrl.env.map_pool, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
