"""Generated training levels (maps.train=[generated:FEATURES@DIFFICULTY]): each a pool of
seeded, solvable buildings that one batched env plays, through a real training run."""

import csv
import subprocess
import sys

import numpy as np
import pytest
import torch

from ccrl.env.builders import make_env
from ccrl.env.map_pool import MapPool
from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import ConfigError, load_config
from ccrl.training.levels import load_levels
from ccrl.training.loop import train

TINY = [
    "env.num_envs_per_map=2", "train.rollout_steps=8", "eval.every=8", "eval.episodes=2",
    "env.max_episode_steps=60", "algorithm.learner.epochs=1",
    "algorithm.learner.minibatches=1", "algorithm.learner.compile=false",
    "progress=false", "logger=none",
]


def _levels(specs, seed=0, pool_size=3):
    return load_levels(specs, num_obstacles=4, max_steps=300, pool_size=pool_size,
                       generator_seed=seed)


def _grids(pool: MapPool) -> list[bytes]:
    return [grid_map.grid.tobytes() for grid_map in pool.grid_maps]


def test_a_generated_level_is_a_named_pool_of_distinct_buildings_fixed_by_its_seed():
    pool, fixed = _levels(["generated:rooms@0.3", "tiny/box"])
    assert isinstance(pool, MapPool) and pool.name == "generated:rooms@0.3"
    assert len(pool) == 3 and len(set(_grids(pool))) == 3
    assert fixed.name == "tiny/box"
    assert _grids(_levels(["generated:rooms@0.3"])[0]) == _grids(pool)
    assert not set(_grids(_levels(["generated:rooms@0.3"], seed=1)[0])) & set(_grids(pool))


def test_one_env_plays_every_building_of_a_generated_level():
    pool, = _levels(["generated:corridors@0.2"], pool_size=4)
    env = make_env(pool, 16, seed=0, max_steps=20)
    played = env.rollout(60, break_when_any_done=False)["next", "map_index"]
    assert set(np.unique(played.numpy())) == {0, 1, 2, 3}


@pytest.mark.slow
def test_ccppo_trains_through_generated_levels(tmp_path):
    summary = train(load_config([
        *TINY, "maps.train=[generated:rooms@0.2,generated:loops+corners@0.5]",
        "maps.pool_size=3", "train.max_steps=32", "curriculum.threshold=0.1"]), tmp_path)
    with open(tmp_path / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert summary["stage"] == 2  # the curriculum reached the second generated level
    assert {row["map"] for row in rows} == {"generated:rooms@0.2", "generated:loops+corners@0.5"}


@pytest.mark.parametrize(("level", "message"), [
    ("generated:stairs@0.5", "unknown building feature"),
    ("generated:rooms", "no @DIFFICULTY"),
    ("generated:rooms@2", "difficulty must be in"),
])
def test_a_malformed_generated_level_is_a_one_line_config_error(level, message):
    with pytest.raises(ConfigError, match=message) as caught:
        load_config([f"maps.train=[{level}]"])
    assert str(caught.value).startswith(f"maps.train: generated level '{level}'")
    assert "\n" not in str(caught.value)


def test_the_generated_preset_names_five_generated_levels_in_the_papers_order():
    config = load_config(["preset=generated"])
    assert [level.split("@")[0] for level in config.maps.train] == [
        "generated:loops", "generated:corridors", "generated:rooms", "generated:corners",
        "generated:loops+corridors+rooms+corners"]
    assert config.env.lidar.model == "sampled"


@pytest.mark.slow
def test_a_generated_run_resumes_only_on_the_same_buildings(tmp_path):
    run = [*TINY, "maps.train=[generated:corners@0.2]", "maps.pool_size=2"]
    train(load_config([*run, "train.max_steps=8"]), tmp_path)
    for changed in ("maps.pool_size=3", "maps.generator_seed=5", "maps.buildings=fresh"):
        with pytest.raises(ConfigError, match=f"resume: {changed.split('=')[0]} is"):
            train(load_config([*run, changed, "train.max_steps=16", f"resume={tmp_path}"]),
                  tmp_path)
    summary = train(load_config([*run, "train.max_steps=16", f"resume={tmp_path}"]), tmp_path)
    assert summary["vector_step"] == 16


def _metrics(run_dir) -> list[dict]:
    with open(run_dir / "metrics.csv", newline="") as file:
        return list(csv.DictReader(file))


@pytest.mark.slow
def test_a_fresh_building_run_trains_and_resumes_on_the_buildings_it_would_have_met(tmp_path):
    # Every episode, in training and in evaluation, plays a new building; the streams
    # follow the env seeds, so stopping and resuming changes nothing.
    run = [*TINY, "maps.train=[generated:rooms@0.2,generated:corners@0.3]",
           "maps.buildings=fresh", "curriculum.threshold=0.1"]
    whole = train(load_config([*run, "train.max_steps=32"]), tmp_path / "whole")
    # Stopped within stage 2 (it starts at step 8), where the uninterrupted run's envs go on.
    train(load_config([*run, "train.max_steps=16"]), tmp_path / "parts")
    resumed = train(load_config([*run, "train.max_steps=32", f"resume={tmp_path / 'parts'}"]),
                    tmp_path / "parts")
    assert whole["stage"] == resumed["stage"] == 2
    assert _metrics(tmp_path / "parts") == _metrics(tmp_path / "whole")
    # The same weights: every update learned from the same buildings.
    weights = [load_checkpoint(tmp_path / run / "checkpoints" / "last.pt")["agent"]
               for run in ("whole", "parts")]
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][key], weights[1][key]) for key in weights[0])
    assert {row["map"] for row in _metrics(tmp_path / "whole")} == {
        "generated:rooms@0.2", "generated:corners@0.3"}


@pytest.mark.parametrize(("buildings", "code", "message"), [
    ("pool", 2, "ccrl-train: error: maps.train: generated:rooms"),
    ("fresh", 1, "ccrl-train: error: generated:rooms"),
])
def test_a_level_no_building_of_which_passes_is_a_one_line_error(tmp_path, buildings, code,
                                                                  message):
    # Three steps explore no building: every drawing fails the frontier check.
    result = subprocess.run(
        [sys.executable, "-m", "ccrl.cli.train", *TINY, "maps.train=[generated:rooms@0.2]",
         f"maps.buildings={buildings}", "env.max_episode_steps=3", "train.max_steps=8",
         f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300, check=False)
    assert result.returncode == code
    error = result.stderr.strip().splitlines()
    assert error[-1].startswith(message) and "no building passed the checks" in error[-1]
    assert "Traceback" not in result.stderr
