"""The generalisation benchmark: ``ccrl-evaluate`` on held-out sets of generated buildings
(``maps.test=[generated:FEATURES@DIFFICULTY]``), each played balanced in one batched env,
with the spread over its buildings and a row over all sets."""

import dataclasses
import sys

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from ccrl.cli.evaluate import check_overrides, main
from ccrl.env.builders import make_env
from ccrl.env.episodes import EpisodeGenerator, EpisodeStart
from ccrl.env.map_pool import MapPool
from ccrl.experiments.evaluate import ALL_SETS, evaluate, load_test_maps
from ccrl.experiments.evaluation_config import (
    EpisodesConfig,
    EvalMapsConfig,
    EvaluateConfig,
    PolicyKind,
)
from ccrl.experiments.metrics import building_spread, summarise
from ccrl.experiments.rollouts import evaluate_on_map, make_eval_env
from ccrl.experiments.subjects import baseline
from ccrl.training.config import ConfigError
from ccrl.training.levels import load_levels

#: Bundled maps of three sizes: a stand-in for a generated set that costs no generation.
THREE_MAPS = ["tiny/box", "tiny/corridor", "train/l1_loop"]
EPISODES = EpisodesConfig(episodes=2, max_steps=150)


def _grids(pool: MapPool) -> list[bytes]:
    return [grid_map.grid.tobytes() for grid_map in pool.grid_maps]


def _config(tests, size=3, seed=1) -> EvaluateConfig:
    return EvaluateConfig(policy=PolicyKind.frontier, eval=EPISODES,
                          maps=EvalMapsConfig(test=tests, benchmark_size=size,
                                              benchmark_seed=seed))


class Replay(EpisodeGenerator):
    """Episodes given in advance: the env's copies start exactly as ``start`` says."""

    def __init__(self, start: EpisodeStart):
        self.start = start

    def draw(self, env, copies, generator):
        return EpisodeStart(*(part[copies] for part in self.start))


# -- the held-out set ------------------------------------------------------------------------
@pytest.mark.slow
def test_a_generated_set_is_fixed_by_its_seed_and_shares_no_building_with_training_pools():
    config = _config(["generated:rooms@0.2"])
    held_out, = load_test_maps(config)
    again, = load_test_maps(config)
    training, = load_levels(["generated:rooms@0.2"], num_obstacles=4, max_steps=150,
                            pool_size=3, generator_seed=0)
    assert held_out.name == "generated:rooms@0.2" and len(held_out) == 3
    assert _grids(held_out) == _grids(again)
    assert not set(_grids(held_out)) & set(_grids(training))
    assert all(source.endswith(f"seed=1,index={index}")
               for index, source in enumerate(held_out.sources))
    # The solvability check ran with the evaluation's step limit.
    assert all("max_steps=150" in source for source in held_out.sources)


def test_a_cyclic_pool_gives_copy_i_map_i_mod_m_in_every_episode():
    env = make_env(MapPool(THREE_MAPS, assignment="cyclic"), 7, seed=0, max_steps=5)
    td = env.reset()
    for _ in range(12):  # several restarts: every episode keeps its copy's map
        assert torch.equal(td["map_index"], torch.arange(7) % 3)
        _, td = env.step_and_maybe_reset(td.set("action", torch.randint(0, 3, (7,))))


def test_a_pool_refuses_an_unknown_assignment_in_one_line():
    with pytest.raises(ValueError, match="assignment must be one of random, cyclic") as error:
        MapPool(THREE_MAPS, assignment="balanced")
    assert "\n" not in str(error.value)


def test_a_set_is_one_env_with_eval_episodes_copies_per_building():
    pool = MapPool(THREE_MAPS, assignment="cyclic")
    metrics, rollout, env = evaluate_on_map(baseline(PolicyKind.frontier), pool, EPISODES, 0)
    assert env.batch_size == (6,) and len(metrics["explore_rate"]) == 6
    assert torch.bincount(rollout["map_index"][:, 0], minlength=3).tolist() == [2, 2, 2]


# -- the spread over buildings ---------------------------------------------------------------
def test_the_spread_takes_each_buildings_mean_then_the_spread_of_those_means():
    rates = [1.0, 0.9, 0.5, 0.7, 0.96, 0.98]
    spread = building_spread(rates, [0, 0, 1, 1, 2, 2], 3)
    means = np.array([0.95, 0.6, 0.97])
    assert spread["buildings"] == 3
    assert spread["building_explore_rate_std"] == pytest.approx(means.std())
    assert spread["building_explore_rate_min"] == pytest.approx(0.6)
    assert spread["buildings_explored_95"] == pytest.approx(2 / 3)


def test_the_spread_needs_an_episode_on_every_building():
    with pytest.raises(ValueError, match="every one of the 3 maps needs an episode"):
        building_spread([1.0, 1.0], [0, 2], 3)


def test_a_sets_spread_and_the_all_sets_row_match_each_building_evaluated_alone():
    # Steps too few to finish the loop: the buildings' means differ (checked below).
    short = EpisodesConfig(episodes=2, max_steps=40)
    config = dataclasses.replace(_config(THREE_MAPS), eval=short)
    pools = [MapPool(THREE_MAPS, assignment="cyclic", name="three"),
             MapPool(THREE_MAPS[:2], assignment="cyclic", name="two")]
    subject = baseline(PolicyKind.frontier)
    results, episodes = evaluate([subject], config, pools)
    assert [row["map"] for row in results] == ["three", "two", ALL_SETS]
    building_means, all_rates = [], []
    for pool, row in zip(pools, results):
        # The pool's episodes, replayed one building at a time in an env of its own.
        starts = make_eval_env(pool, short, config.seed, subject.sensing)
        starts.reset()
        simulator = starts.base_env
        means = []
        for index, grid_map in enumerate(pool.grid_maps):
            copies = (simulator.map_index == index).nonzero().squeeze(-1)
            height, width = grid_map.shape
            replayed = EpisodeStart(simulator.ground_truth[copies, :height, :width],
                                    simulator.position[copies], simulator.orientation[copies])
            alone = dataclasses.replace(
                subject, sensing=subject.sensing.replace(episodes=Replay(replayed)))
            rates = evaluate_on_map(alone, grid_map, short, config.seed)[0]["explore_rate"]
            means.append(rates.mean())
            all_rates += rates.tolist()
        building_means += means
        means = np.array(means)
        assert row["buildings"] == len(pool) and row["episodes"] == 2 * len(pool)
        assert row["explore_rate_mean"] == pytest.approx(means.mean())
        assert row["building_explore_rate_std"] == pytest.approx(means.std())
        assert row["building_explore_rate_min"] == pytest.approx(means.min())
        assert row["buildings_explored_95"] == pytest.approx(np.mean(means >= 0.95))
    assert np.ptp(building_means) > 0.05
    overall = results[-1]
    assert overall["sets"] == 2 and overall["buildings"] == 5 and overall["episodes"] == 10
    assert overall["explore_rate_mean"] == pytest.approx(np.mean(all_rates))
    assert overall["building_explore_rate_std"] == pytest.approx(np.std(building_means))
    # Each episode row names the building it played.
    assert sorted({row["building"] for row in episodes if row["map"] == "two"}) \
        == sorted(THREE_MAPS[:2])
    pooled = [row for row in episodes if row["map"] in ("three", "two")]
    assert summarise({"explore_rate": [row["explore_rate"] for row in pooled],
                      **{name: [row[name] for row in pooled] for name in
                         ("steps_90", "steps_95", "steps_99", "path_length", "collision")}}
                     )["explore_rate_mean"] == pytest.approx(overall["explore_rate_mean"])


def test_the_baselines_meet_the_same_buildings_and_episodes():
    pool = MapPool(THREE_MAPS, assignment="cyclic")
    short = EpisodesConfig(episodes=2, max_steps=20)
    rollouts = [evaluate_on_map(baseline(kind), pool, short, seed=4)[1]
                for kind in (PolicyKind.random, PolicyKind.frontier)]
    for key in ("map_index", "position", "orientation", "known_map"):
        assert torch.equal(rollouts[0][key][:, 0], rollouts[1][key][:, 0]), key


# -- the command -----------------------------------------------------------------------------
@pytest.mark.parametrize("entry, message", [
    ("generated:stairs@0.5", "unknown building feature"),
    ("generated:rooms", "no @DIFFICULTY"),
    ("generated:rooms@1.5", "difficulty must be in"),
])
def test_a_malformed_generated_set_is_a_one_line_error_naming_the_key_and_value(entry, message):
    with pytest.raises(ConfigError, match=message) as error:
        check_overrides(["policy=frontier", f"maps.test=[tiny/box,{entry}]"])
    assert str(error.value).startswith(f"maps.test: generated level '{entry}'")
    assert "\n" not in str(error.value)


@pytest.mark.slow
def test_a_set_no_building_of_can_pass_the_step_limit_is_a_one_line_exit(
        tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [
        "ccrl-evaluate", "policy=frontier", "maps.test=[generated:hall@0]", "eval.max_steps=3",
        "maps.benchmark_size=1", f"hydra.run.dir={tmp_path / 'run'}"])
    with pytest.raises(SystemExit) as exit_:
        main()
    error = capsys.readouterr().err
    assert exit_.value.code == 2 and error.count("\n") == 1 and "no building passed" in error
    assert not (tmp_path / "run" / "evaluation.csv").exists()


def test_the_generated_preset_is_four_held_out_sets_with_the_papers_sensing():
    with initialize_config_module("ccrl.conf", version_base=None):
        cfg = OmegaConf.to_object(compose("evaluate", overrides=["preset=generated"]))
    assert cfg.maps.test == [f"generated:{feature}@0.5"
                             for feature in ("loops", "corridors", "rooms", "corners")]
    assert (cfg.maps.benchmark_size, cfg.maps.benchmark_seed, cfg.eval.episodes) == (50, 1, 4)
    assert (cfg.env.lidar.model, cfg.env.agent_mark.value) == ("sampled", "paper")
