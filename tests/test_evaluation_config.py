"""``ccrl-evaluate``'s config: one-line errors naming the key, sweeps checked job by
job, and ``--help``."""

import sys

import pytest
from evaluation_runs import one_line, refused_command

from ccrl.cli.evaluate import check_overrides, main
from ccrl.training.config import ConfigError


@pytest.mark.parametrize("override, key", [
    ("foo=1", "foo"),
    ("eval.episodes=abc", "eval.episodes"),
    ("policy=greedy", "policy"),
    ("eval.episodes=0", "eval.episodes"),
    ("eval.success_threshold=1.5", "eval.success_threshold"),
    ("video=abc", "video"),
])
def test_bad_keys_and_values_are_one_line_errors_naming_the_key(override, key):
    with pytest.raises(ConfigError) as error:
        check_overrides(["policy=frontier", override])
    assert one_line(error).startswith(key) or f" {key}" in one_line(error)


@pytest.mark.parametrize("override, message", [
    ("video=-1", "video must be >= 0, got -1"),
    ("video=5", "video=5 exceeds eval.episodes=4: a video is one of the evaluation's episodes"),
])
def test_a_video_count_out_of_range_is_a_one_line_error(override, message):
    with pytest.raises(ConfigError) as error:
        check_overrides(["policy=frontier", "eval.episodes=4", override])
    assert one_line(error) == message


@pytest.mark.parametrize("sweep, key", [
    (["policy=frontier,greedy"], "policy"),
    (["policy=frontier", "eval.episodes=5,0"], "eval.episodes"),
    (["policy=random,checkpoint"], "checkpoint"),
])
def test_an_evaluation_sweep_that_one_job_could_not_start_is_refused_in_one_line(sweep, key):
    with pytest.raises(ConfigError) as error:
        check_overrides(["-m", "hydra/launcher=parallel", *sweep])
    assert one_line(error).startswith(key)


def test_a_good_evaluation_sweep_passes_the_check():
    check_overrides(["-m", "policy=frontier,random", "eval.episodes=5,20",
                     "hydra.sweep.dir=somewhere"])


def test_the_checkpoint_policy_needs_a_checkpoint():
    with pytest.raises(ConfigError) as error:
        check_overrides([])
    assert "checkpoint" in one_line(error)


def test_help_lists_every_key_with_its_description_and_only_the_groups_it_takes(
        monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["ccrl-evaluate", "--help"])
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code in (0, None)
    text = capsys.readouterr().out
    assert "eval.episodes=20" in text and "one episode each" in text
    assert "env.lidar.model=null" in text and "preset: none, paper" in text
    assert "algorithm" not in text


@pytest.mark.parametrize("spec, choices", [
    ("paper:bogus", "choose paper:ccppo, paper:cppo, paper:ppo"),
    ("paper:ccppo:12", "the seeds are 1, 11, 30, 80, 90"),
    ("[paper:ppo,paper:cppo:2]", "the seeds are 1, 11, 30, 80, 90"),
])
def test_a_spec_naming_no_released_network_is_a_one_line_error_before_any_episode(
        spec, choices, tmp_path, monkeypatch, capsys):
    error = refused_command(tmp_path, monkeypatch, capsys, spec)
    assert error.startswith("ccrl-evaluate: error: checkpoint=paper:") and error.count("\n") == 1
    assert choices in error
    assert not (tmp_path / "run").exists()
