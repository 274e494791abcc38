"""Metric definitions on hand-made traces: EMA, first crossing, never reached, episodes."""

import math

import numpy as np
import pytest

from ccrl.experiments.metrics import (
    ema,
    episode_lengths,
    episode_metrics,
    first_reach,
    mean_std,
    steps_to_reach,
    summarise,
    team_episode_metrics,
    transitions_to_reach,
)

LEFT, FORWARD, RIGHT = 0, 1, 2


# -- EMA and first crossing -------------------------------------------------------------
def test_ema_starts_at_the_first_value_and_follows_equation_5():
    values = [0.5, 1.0, 0.0, 1.0]
    expected = [0.5]
    for value in values[1:]:
        expected.append(0.9 * expected[-1] + 0.1 * value)
    np.testing.assert_allclose(ema(values, tau=0.9), expected)


def test_debiased_ema_starts_at_zero_and_divides_out_the_start():
    values = [0.8, 1.0, 1.0, 1.0]
    running, expected = 0.0, []
    for i, value in enumerate(values):
        running = 0.9 * running + 0.1 * value
        expected.append(running / (1 - 0.9 ** (i + 1)))
    np.testing.assert_allclose(ema(values, tau=0.9, debiased=True), expected)
    # Early evaluations weigh more: 0.8 then 1.0s reach 0.95 at the fourth evaluation
    # debiased (0.958), while the plain EMA (0.8, 0.82, 0.838, 0.854) is far from it.
    assert transitions_to_reach([0, 4, 8, 12], values, 0.95, debiased=True) == 12
    assert np.isnan(transitions_to_reach([0, 4, 8, 12], values, 0.95))


def test_ema_of_a_constant_is_that_constant():
    np.testing.assert_allclose(ema([0.7] * 5), 0.7)
    np.testing.assert_allclose(ema([0.7] * 5, debiased=True), 0.7)


def test_ema_of_nothing_is_empty():
    assert ema([]).shape == (0,)


def test_first_reach_counts_equality_as_reached():
    assert first_reach([0.1, 0.95, 0.99], 0.95) == 1


def test_first_reach_is_none_when_never_reached():
    assert first_reach([0.1, 0.94, 0.949], 0.95) is None


# -- sample efficiency (Table I) --------------------------------------------------------
def test_transitions_to_reach_uses_the_first_evaluation_whose_ema_crosses():
    rates = [0.95] + [1.0] * 10
    transitions = [4000 * (i + 1) for i in range(11)]
    # The EMA starts at 0.95 itself: reached at the first evaluation.
    assert transitions_to_reach(transitions, rates) == 4000


def test_transitions_to_reach_lags_the_raw_rate():
    rates = [0.0] + [1.0] * 40
    transitions = list(range(0, 41 * 1000, 1000))
    smoothed = ema(rates)
    first = int(np.argmax(smoothed >= 0.95))
    # The raw rate reaches 1.0 at index 1; the EMA needs 1 - 0.9^k >= 0.95, k = 29.
    assert first == 29
    assert transitions_to_reach(transitions, rates) == transitions[29]


def test_transitions_to_reach_is_nan_when_the_ema_never_gets_there():
    assert math.isnan(transitions_to_reach([1000, 2000, 3000], [0.9, 0.94, 1.0]))


# -- episodes ----------------------------------------------------------------------------
def test_episode_length_is_the_first_done_or_the_whole_trace():
    done = np.array([[0, 1, 1, 0], [0, 0, 0, 0], [1, 0, 0, 0]], dtype=bool)
    assert episode_lengths(done).tolist() == [2, 4, 1]


def test_steps_to_reach_ignores_what_comes_after_the_episode_end():
    initial = np.array([0.1])
    rates = np.array([[0.5, 0.8, 0.97]])
    # The episode ended after step 2; the 0.97 belongs to a later episode.
    assert math.isnan(steps_to_reach(initial, rates, np.array([2]), 0.95)[0])
    assert steps_to_reach(initial, rates, np.array([3]), 0.95)[0] == 3


def test_steps_to_reach_is_zero_when_the_first_scan_reaches_it():
    assert steps_to_reach(np.array([0.96]), np.array([[0.97]]), np.array([1]), 0.95)[0] == 0


def test_a_float32_rate_equal_to_the_threshold_reaches_it():
    rate = np.float32(90) / np.float32(100)  # the env's float32 rate, below 0.9 in float64
    assert float(rate) < 0.9
    steps = steps_to_reach(np.array([0.5], np.float32), np.array([[rate]]), np.array([1]), 0.9)
    assert steps[0] == 1


def test_episode_metrics_on_a_hand_made_trace():
    # Copy 0: explores to 1.0 in 4 steps, then (after done) junk that must not count.
    # Copy 1: moves, turns, then collides at step 3 with the rate at 0.6.
    initial = np.array([0.2, 0.3])
    rates = np.array([[0.5, 0.91, 0.96, 1.0, 0.1, 0.1],
                      [0.4, 0.4, 0.6, 0.6, 0.6, 0.6]])
    actions = np.array([[FORWARD, FORWARD, LEFT, FORWARD, FORWARD, FORWARD],
                        [FORWARD, RIGHT, FORWARD, FORWARD, FORWARD, FORWARD]])
    collision = np.array([[0, 0, 0, 0, 1, 1], [0, 0, 1, 1, 1, 1]], dtype=bool)
    done = np.array([[0, 0, 0, 1, 1, 1], [0, 0, 1, 1, 1, 1]], dtype=bool)
    metrics = episode_metrics(initial, rates, actions, collision, done)
    assert metrics["explore_rate"].tolist() == [1.0, 0.6]
    assert metrics["steps_90"].tolist()[0] == 2
    assert metrics["steps_95"].tolist()[0] == 3
    assert metrics["steps_99"].tolist()[0] == 4
    assert all(math.isnan(metrics[f"steps_{t}"][1]) for t in ("90", "95", "99"))
    # Copy 0 moved at steps 1, 2, 4; copy 1 at step 1 only (step 3 hit a wall).
    assert metrics["path_length"].tolist() == [3, 1]
    assert metrics["collision"].tolist() == [0.0, 1.0]
    assert metrics["length"].tolist() == [4, 3]


def test_summary_counts_episodes_that_never_reached_and_averages_the_others():
    metrics = {
        "explore_rate": [1.0, 0.8, 0.9],
        "steps_90": [10.0, np.nan, 30.0],
        "steps_95": [20.0, np.nan, np.nan],
        "steps_99": [np.nan, np.nan, np.nan],
        "path_length": [5.0, 7.0, 9.0],
        "collision": [0.0, 1.0, 0.0],
    }
    row = summarise(metrics)
    assert row["episodes"] == 3
    assert row["reached_90"] == 2 and row["reached_95"] == 1 and row["reached_99"] == 0
    assert row["steps_90_mean"] == pytest.approx(20.0)
    assert row["steps_90_std"] == pytest.approx(10.0)  # population std
    assert row["steps_95_mean"] == 20.0 and row["steps_95_std"] == 0.0
    assert math.isnan(row["steps_99_mean"]) and math.isnan(row["steps_99_std"])
    assert row["explore_rate_mean"] == pytest.approx(0.9)
    assert row["collision_rate"] == pytest.approx(1 / 3)


def test_mean_std_of_only_nan_is_nan_without_warnings():
    with np.errstate(all="raise"):
        mean, std = mean_std([np.nan, np.nan])
    assert math.isnan(mean) and math.isnan(std)


# -- a team's episodes -------------------------------------------------------------------
def test_team_metrics_count_each_robot_s_moves_overlap_and_collisions_between_robots():
    # Two copies, two robots, four steps. Copy 0 ends at step 3 with robot 1 moving into
    # robot 0 (a teammate collision); copy 1 runs to the end without one.
    actions = np.array([[[FORWARD, FORWARD], [LEFT, FORWARD], [FORWARD, FORWARD], [FORWARD, FORWARD]],
                        [[FORWARD, RIGHT], [FORWARD, FORWARD], [FORWARD, LEFT], [RIGHT, RIGHT]]])
    collision = np.zeros((2, 4, 2), dtype=bool)
    collision[0, 2, 1] = True
    teammate = collision.copy()
    rates = np.array([[0.3, 0.4, 0.5, 0.5], [0.4, 0.6, 0.9, 0.96]])
    done = np.zeros((2, 4), dtype=bool)
    done[0, 2] = done[1, 3] = True
    overlap = np.array([[0, 2, 5, 5], [0, 0, 9, 10]])
    known = np.array([[40, 50, 50, 50], [50, 60, 90, 100]])
    metrics = team_episode_metrics(np.array([0.2, 0.3]), rates, actions, collision, teammate,
                                   overlap, known, done)
    assert metrics["path_length_robot_0"].tolist() == [2, 3]
    assert metrics["path_length_robot_1"].tolist() == [2, 1]  # robot 1's third move collided
    assert metrics["path_length"].tolist() == [4, 4]
    assert metrics["collision"].tolist() == [1, 0]
    assert metrics["teammate_collision"].tolist() == [1, 0]
    assert metrics["overlap"].tolist() == [0.1, 0.1]
    assert metrics["length"].tolist() == [3, 4]
    assert metrics["steps_95"][1] == 4 and np.isnan(metrics["steps_95"][0])
    row = summarise(metrics)
    assert row["path_length_robot_0_mean"] == 2.5 and row["overlap_mean"] == pytest.approx(0.1)
    assert row["teammate_collision_rate"] == 0.5 and row["collision_rate"] == 0.5


def test_a_collision_with_a_wall_is_not_one_between_robots():
    actions = np.full((1, 2, 2), FORWARD)
    collision = np.array([[[False, False], [True, False]]])
    metrics = team_episode_metrics(np.array([0.1]), np.array([[0.2, 0.2]]), actions, collision,
                                   np.zeros_like(collision), np.zeros((1, 2), int),
                                   np.full((1, 2), 10), np.array([[False, True]]))
    assert metrics["collision"].tolist() == [1] and metrics["teammate_collision"].tolist() == [0]
