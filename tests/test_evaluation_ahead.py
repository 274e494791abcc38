"""Evaluation in a thread beside the next rollout and update (``eval.concurrent``): the
same run, step for step, as one that evaluates in between."""

import pytest
import torch

from ccrl.training import evaluation_ahead
from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import ConfigError, load_config
from ccrl.training.loop import train

TINY = [
    "env.num_envs_per_map=2", "train.rollout_steps=8", "eval.every=8", "eval.episodes=2",
    "env.max_episode_steps=10", "algorithm.learner.epochs=1",
    "algorithm.learner.minibatches=1", "algorithm.learner.compile=false", "progress=false",
    "logger=none", "train.num_threads=1", "seed=4",
]

#: CCPPO switching at the first evaluation that scores 0.3: several switches, each
#: discarding the update that went ahead of its evaluation.
SWITCHING = ["algorithm=ccppo", "curriculum.threshold=0.3", "curriculum.window=1",
             "train.max_steps=96"]


def _both_ways(tmp_path, *overrides):
    """The run of ``overrides`` evaluating in between and beside: (summary, metrics.csv
    text, checkpoint) of each."""
    runs = {}
    for concurrent in (False, True):
        run_dir = tmp_path / f"concurrent_{concurrent}"
        summary = train(load_config([*TINY, *overrides, f"eval.concurrent={concurrent}"]),
                        run_dir)
        runs[concurrent] = (summary, (run_dir / "metrics.csv").read_text(),
                            load_checkpoint(run_dir / "checkpoints" / "last.pt"))
    return runs[False], runs[True]


def _assert_same(a, b, where="checkpoint"):
    """``a == b``, tensors bit for bit, nested dicts, lists and tuples entry by entry."""
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def _assert_same_runs(between, beside):
    (summary_a, metrics_a, checkpoint_a), (summary_b, metrics_b, checkpoint_b) = between, beside
    assert metrics_b == metrics_a
    for key in ("vector_step", "transitions", "evaluations", "stage", "converged", "ended",
                "level_transitions"):
        assert summary_b[key] == summary_a[key], key
    for key in ("agent", "learner", "rng", "curriculum", "counters", "metrics"):
        _assert_same(checkpoint_a[key], checkpoint_b[key], key)


@pytest.mark.slow
def test_switching_stages_the_run_is_the_same_as_evaluating_in_between(tmp_path):
    between, beside = _both_ways(tmp_path, *SWITCHING)
    assert between[0]["stage"] >= 3  # it switched twice at least
    _assert_same_runs(between, beside)


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [
    # The run ends at the evaluation that converges: the update beside it is discarded.
    ["maps.train=[tiny/box,tiny/corridor]", "curriculum.threshold=0",
     "curriculum.stop_when_converged=true", "train.max_steps=800"],
    # Episodes go on across evaluations; each evaluation records a video.
    ["train.restart_envs_at_eval=false", "eval.video=true", "train.max_steps=32"],
], ids=["converging", "episodes_across_evaluations_with_video"])
def test_the_run_is_the_same_as_evaluating_in_between(tmp_path, overrides):
    between, beside = _both_ways(tmp_path, *overrides)
    _assert_same_runs(between, beside)


@pytest.mark.slow
def test_an_evaluation_that_draws_other_numbers_than_skipped_redoes_the_update_after_it(
        tmp_path, monkeypatch):
    # Skipping nothing: every update beside an evaluation drew from the wrong place, and is
    # done again from where the evaluation's own generator ended.
    redone = []
    real_result = evaluation_ahead.EvaluationAhead.result

    def result(self):
        outcome = real_result(self)
        redone.append(not self.drew_as_skipped)
        return outcome

    monkeypatch.setattr(evaluation_ahead, "skip_draws", lambda draws, steps: torch.get_rng_state())
    monkeypatch.setattr(evaluation_ahead.EvaluationAhead, "result", result)
    between, beside = _both_ways(tmp_path, *SWITCHING)
    assert redone and all(redone)
    _assert_same_runs(between, beside)


def test_skipping_an_evaluations_draws_leaves_the_generator_where_its_draws_do():
    probabilities = torch.rand(6, 3)
    torch.manual_seed(3)
    for _ in range(5):
        torch.multinomial(probabilities, 1)
    drawn = torch.get_rng_state()
    torch.manual_seed(3)
    assert torch.equal(evaluation_ahead.skip_draws([(6, 3)], 5), drawn)


def test_a_policy_that_reads_the_process_wide_interaction_type_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"^eval\.concurrent=true: the learner's policy "
                                          r"\(\w+\) acts by the process-wide interaction type"):
        train(load_config([*(key for key in TINY if "compile" not in key),
                           "algorithm/learner=recurrent_ppo", "eval.concurrent=true",
                           "train.max_steps=8"]), tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_a_device_other_than_the_cpu_is_refused(monkeypatch):
    monkeypatch.setattr("ccrl.training.config.check_device", lambda name, key="device": None)
    with pytest.raises(ConfigError, match=r"^eval\.concurrent=true runs on the CPU only, not "
                                          r"device=cuda$"):
        load_config(["eval.concurrent=true", "device=cuda"])


@pytest.mark.slow
def test_an_error_in_the_evaluation_stops_the_run_with_it(tmp_path, monkeypatch):
    def failing(*args, **kwargs):
        raise RuntimeError("the evaluation env broke")

    monkeypatch.setattr("ccrl.training.loop.sample_episodes", failing)
    with pytest.raises(RuntimeError, match="the evaluation env broke"):
        train(load_config([*TINY, "eval.concurrent=true", "train.max_steps=32"]),
              tmp_path / "run")
