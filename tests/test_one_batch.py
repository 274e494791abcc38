"""``env.one_batch``: a stage's copies of every level stepped as one batched simulator."""

import csv

import pytest
import torch

from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import ConfigError, load_config
from ccrl.training.curriculum import Stage
from ccrl.training.levels import load_levels
from ccrl.training.loop import train
from ccrl.training.stage_envs import make_training_env

TINY = [
    "env.num_envs_per_map=2", "train.rollout_steps=8", "eval.every=8", "eval.episodes=1",
    "env.max_episode_steps=10", "algorithm.learner.epochs=1",
    "algorithm.learner.minibatches=1", "algorithm.learner.compile=false", "progress=false",
    "logger=none", "train.num_threads=1",
]


def _levels(config):
    return load_levels(config.maps.train, num_obstacles=config.env.num_obstacles,
                       max_steps=config.env.max_episode_steps,
                       pool_size=config.maps.pool_size,
                       generator_seed=config.maps.generator_seed)


def _metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as file:
        return list(csv.DictReader(file))


@pytest.mark.parametrize("one_batch", [False, True])
def test_every_copy_plays_its_own_level_through_its_episodes(one_batch):
    config = load_config(["maps.train=[tiny/box,tiny/corridor,paper/l1_loop]",
                          "env.max_episode_steps=5", f"env.one_batch={one_batch}"])
    stage = Stage(levels=(0, 2), copies=3, new_levels=(2,), evaluated=(0, 1, 2))
    env = make_training_env(config, _levels(config), stage, seed=1)
    rollout = env.rollout(23, break_when_any_done=False)  # four episodes and more per copy
    assert rollout["next", "done"].sum() >= 4 * 6
    if one_batch:
        assert env.batch_size == torch.Size([6])
        # Copy i on trained level i mod 2: tiny/box (pool index 0) or paper/l1_loop (1).
        expected = (torch.arange(6) % 2).expand(23, 6).T
        assert torch.equal(rollout["next", "map_index"].reshape(6, 23), expected)
    else:
        assert env.batch_size == torch.Size([2, 3])
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("team", [[], ["env.num_robots=2", "algorithm/learner=mappo"]],
                         ids=["one_robot", "two_robots"])
def test_a_run_switches_and_counts_each_level_as_the_workers_do(tmp_path, team):
    # Threshold 0: every stage switches at its first evaluation, whatever the episodes.
    common = [*(key for key in TINY if not team or "compile" not in key), *team,
              "algorithm=ccppo", "curriculum.threshold=0", "train.max_steps=48"]
    summaries = {one_batch: train(load_config([*common, f"env.one_batch={one_batch}"]),
                                  tmp_path / str(one_batch))
                 for one_batch in (False, True)}
    assert summaries[True]["level_transitions"] == summaries[False]["level_transitions"]
    assert summaries[True]["stage"] == summaries[False]["stage"] == 5
    columns = ("vector_step", "transitions", "stage", "level", "map", "level_transitions")
    rows = {key: [tuple(row[c] for c in columns) for row in _metrics(tmp_path / str(key))]
            for key in (False, True)}
    assert rows[True] == rows[False]


@pytest.mark.slow
def test_a_resumed_run_repeats_the_uninterrupted_run(tmp_path):
    common = [*TINY, "env.one_batch=true", "algorithm=ccppo", "curriculum.threshold=0.3",
              "seed=7"]
    train(load_config([*common, "train.max_steps=48"]), tmp_path / "whole")
    train(load_config([*common, "train.max_steps=24"]), tmp_path / "part")
    train(load_config([*common, "train.max_steps=48", f"resume={tmp_path / 'part'}"]),
          tmp_path / "part")
    assert _metrics(tmp_path / "part") == _metrics(tmp_path / "whole")
    weights = [load_checkpoint(tmp_path / run)["agent"] for run in ("whole", "part")]
    assert all(torch.equal(weights[0][name], weights[1][name]) for name in weights[0])


def test_env_workers_are_refused_naming_both_keys():
    with pytest.raises(ConfigError, match=r"^env\.one_batch=true steps every level in this "
                                          r"process; env\.num_workers must be 0 or 1, not 2$"):
        load_config(["env.one_batch=true", "env.num_workers=2"])


def test_a_pool_of_buildings_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ConfigError, match=r"^env\.one_batch=true batches fixed maps only, "
                                          r"and the level generated:rooms@0\.2 of maps\.train"):
        train(load_config([*TINY, "env.one_batch=true", "maps.pool_size=2",
                           "env.max_episode_steps=60",
                           "maps.train=[tiny/box,generated:rooms@0.2]"]), tmp_path / "run")
    assert not (tmp_path / "run" / "metrics.csv").exists()


@pytest.mark.slow
@pytest.mark.parametrize("algorithm, threshold, stages", [
    ("cppo", 0, {"1", "2"}),  # switching at every evaluation: one level per stage
    ("ccppo", 1, {"1"}),  # staying in its first stage, of one level
])
def test_a_stage_of_one_level_steps_as_its_one_worker_would(tmp_path, algorithm, threshold,
                                                            stages):
    # A stage of one level is that level's simulator itself, seeded as its one worker
    # would seed it: CPPO's every stage and CCPPO's first train exactly as on worker
    # processes (env.num_workers=2), one per level.
    common = [*TINY, "preset=paper", "env.num_envs_per_map=3", f"algorithm={algorithm}",
              "maps.train=[paper/l1_loop,paper/l2_corridor]",
              f"curriculum.threshold={threshold}", "train.max_steps=32"]
    for workers in (2, 0):
        train(load_config([*common, f"env.num_workers={workers}"]), tmp_path / str(workers))
    assert {row["stage"] for row in _metrics(tmp_path / "2")} == stages
    assert _metrics(tmp_path / "0") == _metrics(tmp_path / "2")
    weights = [load_checkpoint(tmp_path / str(workers))["agent"] for workers in (2, 0)]
    assert all(torch.equal(weights[0][name], weights[1][name]) for name in weights[0])
