"""The paper's claims with the seed as the unit: intervals, verdicts, and each measure."""

import math
from pathlib import Path

import numpy as np
import pytest

from ccrl.experiments.claims import (
    Comparison,
    bootstrap_difference,
    claims_table,
    forgetting_comparisons,
    generalization_comparisons,
    level_names,
    passed_level_rates,
    sample_efficiency_comparisons,
    team_comparisons,
    verdict,
)
from ccrl.experiments.report import LevelCurve, Run


def test_the_interval_brackets_the_difference_and_follows_its_seed():
    ours, other = [0.9, 1.0, 0.95, 0.97, 0.92], [0.5, 0.7, 0.6, 0.65, 0.55]
    difference, low, high = bootstrap_difference(ours, other)
    assert difference == pytest.approx(np.mean(ours) - np.mean(other))
    assert 0 < low < difference < high
    # every resampled mean lies between the extreme values, so the interval does too
    assert low >= min(ours) - max(other) and high <= max(ours) - min(other)
    assert bootstrap_difference(ours, other) == (difference, low, high)
    assert bootstrap_difference(ours, other, seed=1) != (difference, low, high)


def test_two_draws_of_one_spread_give_an_interval_holding_zero():
    rng = np.random.default_rng(3)
    _, low, high = bootstrap_difference(rng.normal(0, 1, 5), rng.normal(0, 1, 5))
    assert low < 0 < high


@pytest.mark.parametrize("low, high, better, expected", [
    (0.1, 0.3, "higher", "holds"), (-0.3, -0.1, "higher", "reversed"),
    (-0.1, 0.3, "higher", "could not tell"), (-30.0, -10.0, "lower", "holds"),
    (10.0, 30.0, "lower", "reversed"),
])
def test_the_verdict_reads_the_interval_against_the_claimed_direction(low, high, better,
                                                                      expected):
    assert verdict((low + high) / 2, low, high, better) == expected


def test_a_side_with_one_seed_gets_no_interval_and_no_verdict():
    row = Comparison("Fig. 5", "rate", "m", "ccppo", "ppo", "higher", (0.9, 0.95), (0.1,)).row()
    assert math.isnan(row["low"]) and row["verdict"] == "could not tell"
    assert row["difference"] == pytest.approx(0.825)


def _curve(level, steps, rates, transitions=None):
    steps = np.asarray(steps, dtype=float)
    return LevelCurve(level, f"train/l{level}", steps,
                      np.asarray(transitions if transitions is not None else steps * 4, float),
                      np.asarray(rates, dtype=float))


def _two_stage_run(algorithm, seed, l1_after_switch):
    """L1 alone for evaluations 1-3, then L1 and L2 from evaluation 4 (switch after 3)."""
    l1 = _curve(1, [1, 2, 3, 4, 5, 6], [0.5, 0.9, 0.96, *l1_after_switch])
    l2 = _curve(2, [4, 5, 6], [0.6, 0.8, 0.9])
    return Run(None, algorithm, seed, {1: l1, 2: l2}, switches=[3])


def test_passed_levels_are_those_whose_own_stage_has_ended():
    run = _two_stage_run("cppo", 1, [0.7, 0.6, 0.8])
    assert passed_level_rates(run).tolist() == [0.7, 0.6, 0.8]
    single_stage = Run(None, "ppo", 1, {1: _curve(1, [1, 2], [0.5, 0.9])}, switches=[])
    assert passed_level_rates(single_stage).size == 0


def test_forgetting_compares_the_passed_levels_seed_by_seed():
    runs = ([_two_stage_run("ccppo", s, [0.97 + 0.002 * s, 0.98, 0.99]) for s in range(4)]
            + [_two_stage_run("cppo", s, [0.7 + 0.02 * s, 0.6, 0.8]) for s in range(4)])
    mean_row, lowest_row = (c.row() for c in forgetting_comparisons(runs))
    assert mean_row["seeds"] == mean_row["other_seeds"] == 4
    assert mean_row["other_mean"] == pytest.approx(np.mean([(0.7 + 0.02 * s + 1.4) / 3
                                                            for s in range(4)]))
    assert lowest_row["mean"] == pytest.approx(np.mean([0.97 + 0.002 * s for s in range(4)]))
    assert mean_row["verdict"] == lowest_row["verdict"] == "holds"


def test_table_one_counts_only_the_seeds_that_reached_and_claims_nothing_on_level_one():
    def run(algorithm, seed, l2_rates):
        levels = {1: _curve(1, [1, 2, 3], [0.96] * 3),
                  2: _curve(2, [1, 2, 3], l2_rates, transitions=[100, 200, 300])}
        return Run(None, algorithm, seed, levels, switches=[])
    runs = [run("ccppo", 1, [0.99] * 3), run("ccppo", 2, [0.99] * 3),
            run("ppo", 1, [0.5, 0.5, 0.5]), run("ppo", 2, [0.5, 0.97, 1.0])]
    level_one, level_two = (c.row() for c in sample_efficiency_comparisons(runs))
    assert level_one["verdict"] == "no claim"
    assert level_two["mean"] == 100 and level_two["seeds"] == 2
    assert level_two["other_seeds"] == 0 and level_two["verdict"] == "could not tell"


def _episode(algorithm, seed, name, rate, reached):
    return {"algorithm": algorithm, "seed": seed, "map": name, "explore_rate": rate,
            "steps_95": 50.0 if reached else float("nan")}


def test_generalisation_takes_each_seeds_mean_per_map_and_per_set_of_maps():
    episodes = [
        _episode("ccppo", s, name, rate, rate >= 0.95)
        for s in (1, 2, 3) for name, rate in (("paper/t1", 0.99), ("paper/t2", 0.97),
                                             ("test/a", 0.80 + 0.01 * s))
    ] + [
        _episode("ppo", s, name, rate, rate >= 0.95)
        for s in (1, 2, 3) for name, rate in (("paper/t1", 0.90), ("paper/t2", 0.93),
                                             ("test/a", 0.86 + 0.01 * s))
    ] + [_episode("frontier", "", "paper/t1", 1.0, True)]
    rows = {(c.measure, c.where): c.row() for c in generalization_comparisons(episodes,
                                                                              others=["ppo"])}
    paper = rows[("final exploration rate", "paper/ (2 maps)")]
    assert paper["mean"] == pytest.approx(0.98) and paper["other_mean"] == pytest.approx(0.915)
    assert paper["seeds"] == 3 and paper["verdict"] == "holds"
    assert rows[("final exploration rate", "test/ (1 maps)")]["verdict"] == "reversed"
    reaching = rows[("episodes reaching 0.95", "paper/t2")]
    assert (reaching["mean"], reaching["other_mean"]) == (1.0, 0.0)


def test_the_table_leaves_out_comparisons_whose_algorithms_are_absent():
    runs = [_two_stage_run("ccppo", s, [0.99, 0.99, 0.99]) for s in range(2)]
    assert claims_table(runs, []) == []
    rows = claims_table(runs + [_two_stage_run("cppo", 0, [0.5, 0.5, 0.5])], [])
    assert {row["claim"] for row in rows} == {"Fig. 4(a)"}
    episodes = [_episode("ccppo", 1, "paper/t1", 0.9, False),
                _episode("frontier", "", "paper/t1", 1.0, True)]
    assert claims_table(runs, episodes) == []  # a baseline has no seeds to compare over
    rows = claims_table(runs, episodes + [_episode("ppo", 1, "paper/t1", 0.8, False)])
    assert {(row["claim"], row["other"]) for row in rows} == {("Fig. 5", "ppo")}


def test_a_level_trained_on_other_maps_names_each_of_them():
    box = _curve(1, np.array([1000.0]), np.array([0.5]))
    loop = LevelCurve(1, "paper/l1_loop", box.vector_step, box.level_transitions,
                      box.explore_rate)
    runs = [Run(Path("a"), "ccppo", 1, {1: box}, []), Run(Path("b"), "ccppo", 1, {1: loop}, [])]
    assert level_names(runs) == {1: "L1 (l1 / l1_loop)"}


def _arm(group, robots, seed, l2_first, algorithm="ccppo"):
    run = _two_stage_run(algorithm, seed, [0.99, 0.99, 0.99])
    run.levels[2] = _curve(2, [4, 5, 6], [l2_first, 0.95, 0.99])
    run.group, run.config = group, {"env.num_robots": robots}
    return run


def test_a_team_is_compared_with_one_robot_of_its_algorithm_on_steps_and_transfer():
    team, one = "ccppo algorithm/learner=mappo env.num_robots=2", "ccppo env.num_robots=1"
    runs = ([_arm(team, 2, s, 0.90 + 0.01 * s) for s in (1, 2, 3)]
            + [_arm(one, 1, s, 0.80 + 0.01 * s) for s in (1, 2, 3)]
            + [_arm("ppo", 1, 1, 0.5, algorithm="ppo")])  # another algorithm: not compared with the team
    # the team's seed s takes 24 + s steps where it reaches 0.95; one robot 50 + 2 s
    episodes = [
        {"algorithm": group, "seed": s, "map": "paper/t1", "explore_rate": 0.99,
         "steps_95": steps if reached else float("nan")}
        for s in (1, 2, 3) for group, steps in ((team, 24.0 + s), (one, 50.0 + 2 * s))
        for reached in (True, True, False)
    ] + [{"algorithm": "frontier env.num_robots=2", "seed": "", "map": "paper/t1",
          "explore_rate": 1.0, "steps_95": 20.0}]
    rows = {(c.measure, c.where): c.row() for c in team_comparisons(runs, episodes)}
    assert {row["algorithm"] for row in rows.values()} == {team}
    assert {row["other"] for row in rows.values()} == {one}
    steps = rows[("steps to 0.95", "paper/t1")]
    assert (steps["mean"], steps["other_mean"]) == (pytest.approx(26.0), pytest.approx(54.0))
    assert steps["seeds"] == 3 and steps["verdict"] == "holds"  # the NaN episodes left out
    halved = rows[("steps to 0.95 x robots (2 against 1)", "paper/ (1 maps)")]
    assert halved["difference"] == pytest.approx(52.0 - 54.0) and halved["verdict"] == "no claim"
    transfer = rows[("rate at its first evaluation", "L2 (l2)")]
    assert transfer["mean"] == pytest.approx(0.92) and transfer["other_mean"] == pytest.approx(0.82)
    assert ("rate at its first evaluation", "L1 (l1)") not in rows  # no earlier stage
    assert {row["claim"] for row in claims_table(runs, episodes)} == {"Team"}


def test_a_seed_that_never_reached_the_threshold_has_no_steps_to_compare():
    runs = [_arm("team", 2, 1, 0.9), _arm("one", 1, 1, 0.8), _arm("one", 1, 2, 0.8)]
    episodes = [{"algorithm": group, "seed": seed, "map": "paper/t1", "explore_rate": 0.9,
                 "steps_95": steps} for group, seed, steps in
                (("team", 1, float("nan")), ("one", 1, 60.0), ("one", 2, float("nan")))]
    steps = {c.measure: c.row() for c in team_comparisons(runs, episodes)
             if c.where == "paper/t1"}["steps to 0.95"]
    assert (steps["seeds"], steps["other_seeds"]) == (0, 1)
    assert steps["other_mean"] == 60.0 and steps["verdict"] == "could not tell"
