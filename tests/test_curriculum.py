import pytest

from ccrl.training.curriculum import (
    SCHEDULE_NAMES,
    Cumulative,
    Curriculum,
    NoCurriculum,
    Sequential,
    Stage,
    make_schedule,
    make_stages,
)

SCHEDULES = {"cumulative": Cumulative(), "sequential": Sequential(), "none": NoCurriculum()}


def stages_of(name, num_levels, copies):
    return make_stages(SCHEDULES[name], num_levels, copies)


def test_cumulative_stage_i_trains_on_n_copies_of_levels_1_to_i():
    stages = stages_of("cumulative", 5, 4)
    assert [s.levels for s in stages] == [tuple(range(i + 1)) for i in range(5)]
    assert {s.copies for s in stages} == {4}
    assert [s.new_levels for s in stages] == [(i,) for i in range(5)]
    assert [s.evaluated for s in stages] == [tuple(range(i + 1)) for i in range(5)]


def test_sequential_stage_i_trains_on_n_times_i_copies_of_level_i_alone():
    stages = stages_of("sequential", 5, 4)
    assert [(s.levels, s.copies) for s in stages] == [((i,), 4 * (i + 1)) for i in range(5)]
    assert [s.evaluated for s in stages] == [tuple(range(i + 1)) for i in range(5)]


def test_sequential_and_cumulative_stages_have_equal_env_counts():
    cumulative, sequential = stages_of("cumulative", 5, 4), stages_of("sequential", 5, 4)
    assert [len(s.levels) * s.copies for s in cumulative] == [
        len(s.levels) * s.copies for s in sequential
    ]


def test_no_curriculum_is_one_stage_with_every_level():
    (stage,) = stages_of("none", 5, 4)
    assert stage == Stage((0, 1, 2, 3, 4), 4, (0, 1, 2, 3, 4), (0, 1, 2, 3, 4))


@pytest.mark.parametrize("name", ["cumulative", "sequential", "none"])
def test_the_old_schedule_names_stand_for_the_built_in_schedules(name):
    assert make_schedule(SCHEDULE_NAMES[name]) == SCHEDULES[name]


@pytest.mark.parametrize("spec, message", [
    ("cumulative", "must be {_target_"),
    ({"schedule": "x"}, "must be {_target_"),
    ({"_target_": "ccrl.training.curriculum.Reverse"}, "cannot build ccrl.training.curriculum"),
    ({"_target_": "ccrl.training.curriculum.Cumulative", "depth": 2}, "unexpected keyword"),
])
def test_a_schedule_that_cannot_be_built_is_a_one_line_error(spec, message):
    with pytest.raises(ValueError, match=message) as error:
        make_schedule(spec)
    assert "\n" not in str(error.value)


def test_a_schedule_is_any_callable_of_levels_and_copies():
    def hardest_first(num_levels, copies):
        return tuple(Stage((level,), copies, (level,), (level,))
                     for level in reversed(range(num_levels)))

    curriculum = Curriculum(make_stages(hardest_first, 3, 2), window=1, threshold=0.5)
    assert curriculum.stage.levels == (2,) and curriculum.num_levels == 3
    curriculum.count(5)
    assert curriculum.level_transitions == [0, 0, 10]


@pytest.mark.parametrize("stages, message", [
    ((), "non-empty tuple of Stage"),
    (((0,), 1), "non-empty tuple of Stage"),
    ((Stage((3,), 1, (3,), (3,)),), "stage 1 .* levels in 0..2"),
    ((Stage((0,), 0, (0,), (0,)),), "at least one copy"),
    ((Stage((0,), 1, (1,), (0,)),), "must evaluate its new levels"),
])
def test_stages_a_curriculum_cannot_run_are_an_error(stages, message):
    with pytest.raises(ValueError, match=message):
        make_stages(lambda num_levels, copies: stages, 3, 1)


def test_switches_when_the_windowed_mean_of_the_newest_level_reaches_the_threshold():
    curriculum = Curriculum(stages_of("cumulative", 3, 4), window=3, threshold=0.9)
    for rate in (0.5, 0.95, 0.95):
        curriculum.record({0: rate})
        assert not curriculum.advance()  # means 0.5, 0.725, 0.8
    curriculum.record({0: 0.95})  # last three: 0.95, 0.95, 0.95
    assert curriculum.advance() and curriculum.stage_index == 1


def test_only_the_newest_level_decides_and_its_history_starts_with_the_stage():
    curriculum = Curriculum(stages_of("cumulative", 3, 4), window=2, threshold=0.9)
    curriculum.record({0: 1.0})
    assert curriculum.advance()
    curriculum.record({0: 0.1, 1: 0.92})  # the old level forgetting does not matter
    assert curriculum.advance() and curriculum.stage_index == 2


def test_fewer_evaluations_than_the_window_count_with_their_mean():
    curriculum = Curriculum(stages_of("sequential", 2, 4), window=10, threshold=0.0)
    assert not curriculum.advance()  # no evaluation yet
    curriculum.record({0: 0.0})
    assert curriculum.advance()


def test_no_curriculum_converges_when_every_level_reaches_the_threshold():
    curriculum = Curriculum(stages_of("none", 2, 4), window=1, threshold=0.9)
    curriculum.record({0: 0.95, 1: 0.5})
    assert not curriculum.finished
    curriculum.record({0: 0.95, 1: 0.91})
    assert curriculum.finished and not curriculum.advance()


def test_last_stage_never_advances_but_finishes():
    curriculum = Curriculum(stages_of("cumulative", 1, 4), window=1, threshold=0.5)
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
    curriculum = Curriculum(stages_of(schedule, 3, 4), window=1, threshold=0.0)
    curriculum.count(10)
    curriculum.record({0: 1.0})
    curriculum.advance()
    curriculum.count(5)
    assert curriculum.level_transitions == expected


def test_no_curriculum_counts_every_level_from_the_start():
    curriculum = Curriculum(stages_of("none", 3, 4), window=1, threshold=0.0)
    curriculum.count(7)
    assert curriculum.level_transitions == [28, 28, 28]


def test_state_dict_round_trip():
    stages = stages_of("cumulative", 3, 4)
    curriculum = Curriculum(stages, window=2, threshold=0.5)
    curriculum.count(3)
    curriculum.record({0: 0.7})
    curriculum.advance()
    restored = Curriculum(stages, window=2, threshold=0.5)
    restored.load_state_dict(curriculum.state_dict())
    assert restored.state_dict() == curriculum.state_dict()
    assert restored.stage == curriculum.stage
