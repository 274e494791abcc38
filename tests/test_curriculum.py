import pytest

from ccrl.training.curriculum import Curriculum, Schedule, Stage, make_stages


def test_cumulative_stage_i_trains_on_n_copies_of_levels_1_to_i():
    stages = make_stages("cumulative", 5, 4)
    assert [s.levels for s in stages] == [tuple(range(i + 1)) for i in range(5)]
    assert {s.copies for s in stages} == {4}
    assert [s.new_levels for s in stages] == [(i,) for i in range(5)]
    assert [s.evaluated for s in stages] == [tuple(range(i + 1)) for i in range(5)]


def test_sequential_stage_i_trains_on_n_times_i_copies_of_level_i_alone():
    stages = make_stages(Schedule.sequential, 5, 4)
    assert [(s.levels, s.copies) for s in stages] == [((i,), 4 * (i + 1)) for i in range(5)]
    assert [s.evaluated for s in stages] == [tuple(range(i + 1)) for i in range(5)]


def test_sequential_and_cumulative_stages_have_equal_env_counts():
    cumulative, sequential = make_stages("cumulative", 5, 4), make_stages("sequential", 5, 4)
    assert [len(s.levels) * s.copies for s in cumulative] == [
        len(s.levels) * s.copies for s in sequential
    ]


def test_no_curriculum_is_one_stage_with_every_level():
    (stage,) = make_stages("none", 5, 4)
    assert stage == Stage((0, 1, 2, 3, 4), 4, (0, 1, 2, 3, 4), (0, 1, 2, 3, 4))


def test_unknown_schedule_is_an_error():
    with pytest.raises(ValueError):
        make_stages("reverse", 5, 4)


def test_switches_when_the_windowed_mean_of_the_newest_level_reaches_the_threshold():
    curriculum = Curriculum(make_stages("cumulative", 3, 4), window=3, threshold=0.9)
    for rate in (0.5, 0.95, 0.95):
        curriculum.record({0: rate})
        assert not curriculum.advance()  # means 0.5, 0.725, 0.8
    curriculum.record({0: 0.95})  # last three: 0.95, 0.95, 0.95
    assert curriculum.advance() and curriculum.stage_index == 1


def test_only_the_newest_level_decides_and_its_history_starts_with_the_stage():
    curriculum = Curriculum(make_stages("cumulative", 3, 4), window=2, threshold=0.9)
    curriculum.record({0: 1.0})
    assert curriculum.advance()
    curriculum.record({0: 0.1, 1: 0.92})  # the old level forgetting does not matter
    assert curriculum.advance() and curriculum.stage_index == 2


def test_fewer_evaluations_than_the_window_count_with_their_mean():
    curriculum = Curriculum(make_stages("sequential", 2, 4), window=10, threshold=0.0)
    assert not curriculum.advance()  # no evaluation yet
    curriculum.record({0: 0.0})
    assert curriculum.advance()


def test_no_curriculum_converges_when_every_level_reaches_the_threshold():
    curriculum = Curriculum(make_stages("none", 2, 4), window=1, threshold=0.9)
    curriculum.record({0: 0.95, 1: 0.5})
    assert not curriculum.finished
    curriculum.record({0: 0.95, 1: 0.91})
    assert curriculum.finished and not curriculum.advance()


def test_last_stage_never_advances_but_finishes():
    curriculum = Curriculum(make_stages("cumulative", 1, 4), window=1, threshold=0.5)
    curriculum.record({0: 0.6})
    assert not curriculum.advance() and curriculum.finished


@pytest.mark.parametrize(
    "schedule, expected",
    [
        # stage 1 for 10 steps, stage 2 for 5 steps, N = 4.
        ("cumulative", [10 * 4 + 5 * 4, 5 * 4, 0]),
        ("sequential", [10 * 4, 5 * 8, 0]),
    ],
)
def test_level_counters_start_when_the_level_joins_and_count_its_copies(schedule, expected):
    curriculum = Curriculum(make_stages(schedule, 3, 4), window=1, threshold=0.0)
    curriculum.count(10)
    curriculum.record({0: 1.0})
    curriculum.advance()
    curriculum.count(5)
    assert curriculum.level_transitions == expected


def test_no_curriculum_counts_every_level_from_the_start():
    curriculum = Curriculum(make_stages("none", 3, 4), window=1, threshold=0.0)
    curriculum.count(7)
    assert curriculum.level_transitions == [28, 28, 28]


def test_state_dict_round_trip():
    stages = make_stages("cumulative", 3, 4)
    curriculum = Curriculum(stages, window=2, threshold=0.5)
    curriculum.count(3)
    curriculum.record({0: 0.7})
    curriculum.advance()
    restored = Curriculum(stages, window=2, threshold=0.5)
    restored.load_state_dict(curriculum.state_dict())
    assert restored.state_dict() == curriculum.state_dict()
    assert restored.stage == curriculum.stage
