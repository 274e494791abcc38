import csv
import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest
import torch
import yaml

from ccrl.agent.models import make_agent
from ccrl.env.builders import make_parallel_env
from ccrl.threads import FreeCoreChunks, ThreadPlan
from ccrl.training import loop, stage_envs
from ccrl.training.checkpoint import load_checkpoint, save_checkpoint
from ccrl.training.config import ConfigError, load_config, plain_config
from ccrl.training.loop import evaluate, train
from ccrl.training.resume import check_resumable
from ccrl.training.formats import CHECKPOINT_FORMAT, SUMMARY_FORMAT
from ccrl.training.rundir import LOCK_NAME, RunDirError

#: A few seconds per run: one copy per level, 8-step rollouts, an evaluation after each,
#: 10-step episodes, one minibatch step per update.
TINY = [
    "env.num_envs_per_map=1", "train.rollout_steps=8", "eval.every=8", "eval.episodes=1",
    "env.max_episode_steps=10", "algorithm.learner.epochs=1",
    "algorithm.learner.minibatches=1", "algorithm.learner.compile=false", "progress=false",
]


def _run(run_dir, *overrides):
    return train(load_config([*TINY, *overrides]), run_dir)


def _metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as file:
        return list(csv.DictReader(file))


@pytest.mark.slow
def test_ppo_learns_to_explore_the_tiny_box(tmp_path):
    # CI-sized: 8 copies of the 8x8 room, lr 1e-3 and no DrAC to learn in a few thousand
    # transitions; a random policy scores about 0.78 here.
    summary = train(load_config([
        "algorithm=ppo", "maps.train=[tiny/box]", "seed=1", "logger=none", "progress=false",
        "env.num_envs_per_map=8", "env.max_episode_steps=60", "train.rollout_steps=32",
        "train.max_steps=2048", "eval.every=64", "eval.episodes=8",
        "algorithm.learner.minibatches=4", "algorithm.learner.drac_coeff=0",
        "algorithm.learner.compile=false", "optim.lr=1e-3", "curriculum.window=2",
        "curriculum.threshold=0.9", "curriculum.stop_when_converged=true",
    ]), tmp_path)
    rates = [float(row["explore_rate"]) for row in _metrics(tmp_path)]
    assert summary["converged"], f"no convergence within 2048 steps: {rates}"
    assert sum(rates[-2:]) / 2 >= 0.9
    assert summary["vector_step"] <= 2048


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["ccppo", "cppo", "ppo"])
def test_each_variant_covers_all_five_levels_when_switching_at_every_evaluation(
    tmp_path, algorithm
):
    summary = _run(tmp_path, f"algorithm={algorithm}", "train.max_steps=40",
                   "curriculum.threshold=0")
    rows = _metrics(tmp_path)
    assert {int(row["level"]) for row in rows} == {1, 2, 3, 4, 5}
    assert sorted({int(row["vector_step"]) for row in rows}) == [8, 16, 24, 32, 40]
    stages = [int(row["stage"]) for row in rows]
    if algorithm == "ppo":
        assert set(stages) == {1} and len(rows) == 5 * 5
    else:
        # One stage per evaluation, each evaluating the levels met so far.
        assert [(int(r["stage"]), int(r["level"])) for r in rows] == [
            (stage, level) for stage in range(1, 6) for level in range(1, stage + 1)
        ]
    assert summary["vector_step"] == 40


def _level_transitions(rows):
    return {(int(r["vector_step"]), int(r["level"])): int(r["level_transitions"]) for r in rows}


@pytest.mark.slow
@pytest.mark.parametrize("algorithm, expected", [
    # At evaluation e (vector step 8e), level l has been trained since stage l ...
    ("ccppo", lambda e, l: 8 * (e - l + 1)),      # ... on 1 copy per stage,
    ("cppo", lambda e, l: 8 * l),                 # ... only in stage l, on l copies,
    ("ppo", lambda e, l: 8 * e),                  # ... from the start, on 1 copy.
])
def test_level_transition_counters_in_metrics(tmp_path, algorithm, expected):
    _run(tmp_path, f"algorithm={algorithm}", "maps.train=[tiny/box,tiny/corridor,tiny/box]",
         "train.max_steps=24", "curriculum.threshold=0", "logger=none")
    counters = _level_transitions(_metrics(tmp_path))
    assert counters == {(8 * e, l): expected(e, l) for (_, l), e in
                        ((key, key[0] // 8) for key in counters)}
    assert len(counters) == (9 if algorithm == "ppo" else 6)


@pytest.mark.slow
def test_outputs_metrics_checkpoint_summary_and_logger_files(tmp_path):
    _run(tmp_path, "maps.train=[tiny/box,tiny/corridor]", "train.max_steps=16")
    header = (tmp_path / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"vector_step", "stage", "level", "level_transitions", "explore_rate", "return"} <= set(
        header)
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert {"agent", "learner", "curriculum", "counters", "rng", "metrics"} <= set(state)
    assert state["format"] == CHECKPOINT_FORMAT
    assert state["counters"]["vector_step"] == 16 and state["counters"]["evaluations"] == 2
    assert json.loads((tmp_path / "summary.json").read_text())["format"] == SUMMARY_FORMAT
    assert (tmp_path / "logs" / "scalars" / "train" / "loss_objective.csv").is_file()


@pytest.mark.slow
def test_stop_when_converged_ends_the_run_early(tmp_path):
    summary = _run(tmp_path, "maps.train=[tiny/box]", "train.max_steps=800",
                   "curriculum.threshold=0", "curriculum.stop_when_converged=true")
    assert summary["converged"] and summary["vector_step"] == 8
    assert summary["ended"] == "converged"
    assert loop.final_line(tmp_path, summary).startswith(f"{tmp_path}: converged at vector")


@pytest.mark.slow
def test_resumed_run_repeats_the_uninterrupted_run(tmp_path):
    common = ["maps.train=[tiny/box,tiny/corridor]", "env.num_envs_per_map=2",
              "eval.every=16", "curriculum.threshold=0.5", "seed=7", "logger=none"]
    _run(tmp_path / "whole", *common, "train.max_steps=64")
    _run(tmp_path / "first", *common, "train.max_steps=32")
    _run(tmp_path / "rest", *common, "train.max_steps=64", f"resume={tmp_path / 'first'}")

    whole, rest = _metrics(tmp_path / "whole"), _metrics(tmp_path / "rest")
    assert [int(r["vector_step"]) for r in rest] == [int(r["vector_step"]) for r in whole]
    assert rest == whole
    weights = [load_checkpoint(tmp_path / run)["agent"] for run in ("whole", "rest")]
    for name, value in weights[0].items():
        torch.testing.assert_close(weights[1][name], value, rtol=0, atol=0)


@pytest.mark.slow
def test_a_run_takes_the_same_steps_on_one_thread_and_on_two_chunk_threads(
        tmp_path, monkeypatch, caplog):
    # The default on a 2-core machine runs the encoder's chunks on two threads; a run with
    # train.num_threads=1 runs them in turn. Their sums are the same, so are the runs.
    monkeypatch.setattr(ThreadPlan, "automatic",
                        classmethod(lambda cls: cls(stepping=1, learning=1, chunk_workers=2)))
    monkeypatch.setattr(FreeCoreChunks, "_free_cores", lambda self: 1)  # however busy
    common = ["maps.train=[tiny/box,tiny/corridor]", "env.num_envs_per_map=2",
              "algorithm.learner.minibatches=2", "train.rollout_steps=16", "eval.every=16",
              "seed=5", "logger=none", "train.max_steps=48"]
    with caplog.at_level("INFO", logger=loop.__name__):
        _run(tmp_path / "two", *common, "train.num_threads=0")
    assert any(r.message.endswith("updates per chunk thread count (from the free cores): "
                                  "{2: 3}") for r in caplog.records)
    _run(tmp_path / "one", *common, "train.num_threads=1")
    assert _metrics(tmp_path / "two") == _metrics(tmp_path / "one")
    weights = [load_checkpoint(tmp_path / run)["agent"] for run in ("two", "one")]
    assert all(torch.equal(weights[0][name], weights[1][name]) for name in weights[0])


@pytest.mark.slow
def test_resume_refuses_a_checkpoint_of_another_setup(tmp_path):
    _run(tmp_path / "first", "maps.train=[tiny/box]", "train.max_steps=8", "logger=none")
    with pytest.raises(ConfigError, match="resume: seed is 1 in the checkpoint, 2 now"):
        _run(tmp_path / "rest", "maps.train=[tiny/box]", "seed=2",
             f"resume={tmp_path / 'first' / 'checkpoints' / 'last.pt'}")


@pytest.mark.slow
def test_resume_refuses_another_schedule(tmp_path):
    _run(tmp_path / "first", "maps.train=[tiny/box]", "train.max_steps=8", "logger=none")
    with pytest.raises(ConfigError, match="resume: algorithm.schedule is .*Cumulative.* in the "
                                          "checkpoint, .*Sequential.* now"):
        _run(tmp_path / "rest", "maps.train=[tiny/box]", "algorithm=cppo",
             f"resume={tmp_path / 'first'}")


def _as_first_format(state: dict) -> dict:
    """A checkpoint as format 1 wrote it: loss keys and the optimiser's state where the
    learner's are now, no ``format``."""
    state = {key: value for key, value in state.items() if key != "format"}
    state["optimizer"] = state.pop("learner")["optimizer"]
    algorithm = dict(state["config"]["algorithm"])
    loss = {key: value for key, value in algorithm.pop("learner").items() if key != "_target_"}
    state["config"] = {**state["config"], "algorithm": algorithm, "loss": loss}
    return state


@pytest.mark.slow
@pytest.mark.parametrize("old_name, algorithm, resumes", [
    ("cumulative", "ccppo", True), ("none", "ppo", True), ("sequential", "ccppo", False),
])
def test_a_checkpoint_naming_its_schedule_the_old_way_resumes_with_that_schedule(
    tmp_path, old_name, algorithm, resumes
):
    _run(tmp_path / "first", "maps.train=[tiny/box]", "train.max_steps=8", "logger=none",
         f"algorithm={algorithm}")
    path = tmp_path / "first" / "checkpoints" / "last.pt"
    state = _as_first_format(load_checkpoint(path))
    state["config"]["algorithm"]["schedule"] = old_name  # as ccrl wrote it before _target_
    save_checkpoint(path, state)
    resume = ["maps.train=[tiny/box]", "train.max_steps=16", f"algorithm={algorithm}",
              f"resume={path}"]
    if resumes:
        assert _run(tmp_path / "rest", *resume)["vector_step"] == 16
    else:
        with pytest.raises(ConfigError, match="resume: algorithm.schedule is .*Sequential"):
            _run(tmp_path / "rest", *resume)


@pytest.mark.slow
def test_resume_refuses_another_lidar_model(tmp_path):
    _run(tmp_path / "first", "maps.train=[tiny/box]", "train.max_steps=8", "logger=none")
    with pytest.raises(ConfigError, match="resume: env.lidar is .*exact.* in the checkpoint"):
        _run(tmp_path / "rest", "maps.train=[tiny/box]", "env.lidar.model=sampled",
             f"resume={tmp_path / 'first' / 'checkpoints' / 'last.pt'}")


def test_a_checkpoint_without_the_newer_env_keys_resumes_with_their_defaults():
    config = load_config()
    saved = plain_config(config)
    del saved["env"]["odometry_slip"], saved["env"]["lidar"]["range_noise"]
    check_resumable(config, saved)  # it ran with their defaults
    with pytest.raises(ConfigError, match=r"^resume: env.odometry_slip is 0.0 in the "
                                          r"checkpoint, 0.1 now$"):
        check_resumable(load_config(["env.odometry_slip=0.1"]), saved)


def test_evaluation_counts_only_each_copys_first_episode():
    env = make_parallel_env(["tiny/box", "tiny/corridor"], 3, num_workers=0, seed=0,
                            success_threshold=1.0, max_steps=12)
    result = evaluate(env, make_agent().get_policy_operator(), max_steps=30)
    assert result["explore_rate"].shape == (2,)
    assert ((result["explore_rate"] > 0) & (result["explore_rate"] <= 1)).all()
    # Episodes are at most 12 steps long even though the rollout ran 30.
    assert (result["episode_steps"] <= 12).all() and (result["episode_steps"] >= 1).all()


@pytest.mark.slow
def test_multirun_of_two_seeds(tmp_path):
    sweep = tmp_path / "sweep"
    result = subprocess.run(
        [sys.executable, "-m", "ccrl.cli.train", "-m", "seed=1,2", *TINY,
         "maps.train=[tiny/box]", "train.max_steps=16", "logger=none",
         f"hydra.sweep.dir={sweep}"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    runs = {seed: _metrics(sweep / f"ccppo_seed{seed}") for seed in (1, 2)}
    assert all(len(rows) == 2 for rows in runs.values())
    assert runs[1] != runs[2]


@pytest.mark.slow
def test_a_run_that_ends_before_its_first_evaluation_still_ends_cleanly(tmp_path):
    summary = _run(tmp_path, "train.max_steps=16", "eval.every=1000")
    assert summary["vector_step"] == 16 and summary["evaluations"] == 0
    assert (tmp_path / "summary.json").is_file()
    # The updates after the last evaluation (here: all of them) are saved.
    assert load_checkpoint(tmp_path)["counters"]["vector_step"] == 16


def test_a_runs_first_weights_do_not_depend_on_the_threads_the_process_set_before(tmp_path):
    # The orthogonal initialisation's QR decomposition rounds by the thread count.
    weights = []
    for before in (2, 1):
        torch.set_num_threads(before)
        _run(tmp_path / str(before), "train.max_steps=8", "eval.every=1000",
             "train.num_threads=1")
        weights.append(load_checkpoint(tmp_path / str(before))["agent"])
    assert all(torch.equal(weights[0][name], weights[1][name]) for name in weights[0])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_ccppo_trains_on_cuda_and_resumes_there(tmp_path):
    # The end-to-end command of docs/PERFORMANCE.md with device=cuda, shortened.
    _run(tmp_path, "algorithm=ccppo", "device=cuda", "train.max_steps=16")
    summary = _run(tmp_path, "algorithm=ccppo", "device=cuda", "train.max_steps=32",
                   f"resume={tmp_path}")
    assert summary["vector_step"] == 32 and summary["evaluations"] == 4
    assert [int(row["vector_step"]) for row in _metrics(tmp_path)] == [8, 16, 24, 32]
    weights = load_checkpoint(tmp_path)["agent"]
    assert all(torch.isfinite(value).all() for value in weights.values())


@pytest.mark.slow
def test_the_paper_preset_trains_with_the_sampled_lidar_and_records_it(tmp_path):
    _run(tmp_path, "preset=paper", "train.max_steps=8")
    state = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert state["config"]["env"]["lidar"]["model"] == "sampled"
    assert state["config"]["env"]["agent_mark"] == "paper"
    assert {row["map"] for row in _metrics(tmp_path)} == {"paper/l1_loop"}


# -- nothing lost, nothing silently wrong --------------------------------------------------
@pytest.mark.slow
def test_a_new_run_refuses_a_directory_that_holds_another_run(tmp_path):
    _run(tmp_path, "train.max_steps=8")
    before = (tmp_path / "metrics.csv").read_bytes(), (tmp_path / "checkpoints" / "last.pt").read_bytes()
    with pytest.raises(RunDirError, match="already holds a run") as error:
        _run(tmp_path, "train.max_steps=8")
    assert "\n" not in str(error.value) and f"resume={tmp_path}" in str(error.value)
    assert ((tmp_path / "metrics.csv").read_bytes(),
            (tmp_path / "checkpoints" / "last.pt").read_bytes()) == before
    # Continuing it there is what resume= is for.
    assert _run(tmp_path, "train.max_steps=16", f"resume={tmp_path}")["vector_step"] == 16


@pytest.mark.slow
def test_a_directory_in_use_by_a_live_process_is_refused_and_a_stale_lock_taken_over(tmp_path):
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / LOCK_NAME).write_text(f"{live.pid}\n")
        with pytest.raises(RunDirError, match=f"in use by process {live.pid}"):
            _run(tmp_path, "train.max_steps=8")
    finally:
        live.kill()
        live.wait()
    # Its process gone (as after a kill -9), the lock is stale: the run takes it, and
    # drops the half-written checkpoint the kill left.
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.pt.partial").write_bytes(b"half")
    assert _run(tmp_path, "train.max_steps=8")["vector_step"] == 8
    assert not (tmp_path / LOCK_NAME).exists()
    assert not (tmp_path / "checkpoints" / "last.pt.partial").exists()


@pytest.mark.slow
def test_resume_applies_the_optimiser_settings_of_the_command_line(tmp_path):
    _run(tmp_path / "a", "train.max_steps=8")
    _run(tmp_path / "b", "train.max_steps=16", f"resume={tmp_path / 'a'}", "optim.lr=0.01",
         "optim.eps=1e-6", "optim.weight_decay=0.0")
    group = load_checkpoint(tmp_path / "b")["learner"]["optimizer"]["param_groups"][0]
    assert (group["lr"], group["eps"], group["weight_decay"]) == (0.01, 1e-6, 0.0)


@pytest.mark.slow
def test_a_nan_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    _run(tmp_path / "a", "train.max_steps=8")
    good = (tmp_path / "a" / "checkpoints" / "last.pt").read_bytes()
    real_learn = loop._learn

    def nan_learn(*args):
        return {**real_learn(*args), "loss_objective": float("nan")}

    monkeypatch.setattr(loop, "_learn", nan_learn)
    with pytest.raises(loop.TrainingError, match="vector step 16: loss_objective is NaN") as error:
        _run(tmp_path / "a", "train.max_steps=24", f"resume={tmp_path / 'a'}")
    assert "\n" not in str(error.value)
    assert (tmp_path / "a" / "checkpoints" / "last.pt").read_bytes() == good


@pytest.mark.slow
def test_nan_inside_an_update_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path):
    _run(tmp_path / "a", "train.max_steps=8")
    good = (tmp_path / "a" / "checkpoints" / "last.pt").read_bytes()
    # A finite but absurd rate: the first minibatch's step makes the logits NaN, and the
    # next minibatch's entropy samples from them inside the update.
    with pytest.raises(loop.TrainingError, match="vector step 16: NaN or infinite values "
                                                 "inside the update") as error:
        _run(tmp_path / "a", "train.max_steps=24", f"resume={tmp_path / 'a'}",
             "optim.lr=1e30", "algorithm.learner.epochs=4")
    assert "\n" not in str(error.value) and "last checkpoint is the last good" in str(error.value)
    assert (tmp_path / "a" / "checkpoints" / "last.pt").read_bytes() == good


@pytest.mark.slow
def test_resume_of_a_checkpoint_of_another_model_is_a_config_error(tmp_path):
    _run(tmp_path / "a", "train.max_steps=8")
    with pytest.raises(ConfigError, match="another model") as error:
        _run(tmp_path / "b", "train.max_steps=16", f"resume={tmp_path / 'a'}",
             "model.hidden_size=16")
    assert "\n" not in str(error.value)


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_saves_a_checkpoint_and_prints_the_resume_command(tmp_path, signum, code):
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, "-m", "ccrl.cli.train", *TINY, "logger=none",
         "maps.train=[tiny/box]", "train.max_steps=100000", f"hydra.run.dir={run_dir}"],
        stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    for _ in range(600):  # wait for its first evaluation
        if len(_metrics(run_dir) if (run_dir / "metrics.csv").is_file() else []) >= 2:
            break
        time.sleep(0.2)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == code, stderr[-2000:]
    assert "Traceback" not in stderr and f"resume={run_dir}" in stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] == summary["ended"] == signal.Signals(signum).name
    assert load_checkpoint(run_dir)["counters"]["vector_step"] == summary["vector_step"]
    assert not (run_dir / LOCK_NAME).exists()


@pytest.mark.slow
def test_a_failed_config_check_leaves_no_directory_behind(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "ccrl.cli.train", "train.max_steps=0",
         f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and "train.max_steps must be >= 1" in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_resumed_run_logs_no_step_twice(tmp_path):
    _run(tmp_path, "train.max_steps=16", "logger=csv")
    # As after a kill between two evaluations: the checkpoint is older than the logs.
    state = load_checkpoint(tmp_path)
    _run(tmp_path / "early", "train.max_steps=8", "logger=none")
    (tmp_path / "checkpoints" / "last.pt").write_bytes(
        (tmp_path / "early" / "checkpoints" / "last.pt").read_bytes())
    assert state["counters"]["vector_step"] == 16
    _run(tmp_path, "train.max_steps=24", "logger=csv", f"resume={tmp_path}")
    for path in (tmp_path / "logs").glob("**/scalars/**/*.csv"):
        steps = [line.split(",")[0] for line in path.read_text().splitlines()]
        assert len(steps) == len(set(steps)), f"{path.name}: {steps}"


@pytest.mark.slow
def test_a_killed_env_worker_is_one_line_naming_it_and_its_map(tmp_path):
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, "-m", "ccrl.cli.train", *TINY, "logger=none", "algorithm=ppo",
         "maps.train=[tiny/box,tiny/corridor]", "env.num_workers=2", "train.max_steps=100000",
         f"hydra.run.dir={run_dir}"], stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    for _ in range(600):  # wait for its first evaluation: the workers run by then
        if (run_dir / "metrics.csv").is_file() and len(_metrics(run_dir)) >= 2:
            break
        time.sleep(0.2)
    children = subprocess.run(["pgrep", "-P", str(process.pid)], capture_output=True,
                              text=True).stdout.split()
    workers = [pid for pid in children
               if "ccrl" not in open(f"/proc/{pid}/cmdline").read().replace("\0", " ")
               or "multiprocessing" in open(f"/proc/{pid}/cmdline").read()]
    assert workers, children
    os.kill(int(workers[-1]), signal.SIGKILL)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 1, stderr[-2000:]
    last = stderr.strip().splitlines()[-1]
    assert re.search(r"env worker \d \(map tiny/(box|corridor)\) died", last), stderr[-2000:]
    assert "Traceback" not in stderr


FAILING_UPDATE = """
import sys
from ccrl.training import loop, stage_envs
learn, calls = loop._learn, []
def failing_learn(*args, **kwargs):  # a fault of the run's own, its workers all alive
    calls.append(1)
    if len(calls) == 3:
        raise RuntimeError("the third update fails")
    return learn(*args, **kwargs)
loop._learn = failing_learn
if __name__ == "__main__":  # the env workers import this file too
    from ccrl.cli.train import main
    sys.argv[0] = "ccrl-train"
    main()
"""


@pytest.mark.slow
def test_a_run_failing_beside_live_env_workers_exits_and_ends_them(tmp_path):
    script = tmp_path / "failing_update.py"
    script.write_text(FAILING_UPDATE)
    process = subprocess.Popen(
        [sys.executable, str(script), *TINY, "logger=none", "algorithm=ppo",
         "maps.train=[tiny/box,tiny/corridor]", "env.num_workers=2",
         "train.max_steps=100000", f"hydra.run.dir={tmp_path / 'run'}"],
        stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        _, stderr = process.communicate(timeout=180)
    finally:
        process.kill()
        subprocess.run(["pkill", "-KILL", "-f", str(script)])
    assert process.returncode == 1, stderr[-2000:]
    assert "RuntimeError: the third update fails" in stderr
    assert "EOFError" not in stderr  # the workers were ended, not left to find the pipe shut
    assert subprocess.run(["pgrep", "-f", str(script)]).returncode == 1  # none left


class _ReapedLate:
    """A worker process that the parent sees dead only at the ``n``-th look."""

    def __init__(self, looks_alive: int):
        self.looks, self.looks_alive, self.exitcode = 0, looks_alive, -9

    def is_alive(self):
        self.looks += 1
        return self.looks <= self.looks_alive


def _stage_envs_with_workers(*workers):
    envs = object.__new__(stage_envs.StageEnvs)
    envs.collector = type("Collector", (), {"env": type("Env", (), {"_workers": workers})})
    envs.map_names = [f"map{index}" for index in range(len(workers))]
    return envs


def test_a_broken_pipe_waits_for_its_worker_to_be_reaped_and_names_it():
    late = _ReapedLate(looks_alive=5)
    envs = _stage_envs_with_workers(_ReapedLate(looks_alive=10**9), late)
    assert envs._dead_worker(EOFError()) == (1, -9)
    assert late.looks == 6


def test_another_error_with_every_worker_alive_is_not_a_dead_worker():
    envs = _stage_envs_with_workers(_ReapedLate(looks_alive=10**9))
    assert envs._dead_worker(RuntimeError("a fault of its own")) is None
    with pytest.raises(RuntimeError, match="a fault of its own"):
        with envs._workers_checked():
            raise RuntimeError("a fault of its own")


@pytest.mark.slow
def test_the_command_refuses_a_directory_of_another_run_before_hydra_writes_there(tmp_path):
    command = [sys.executable, "-m", "ccrl.cli.train", *TINY, "logger=none",
               "maps.train=[tiny/box]", "train.max_steps=8", f"hydra.run.dir={tmp_path}"]
    assert subprocess.run(command, capture_output=True, timeout=300).returncode == 0
    record = (tmp_path / ".hydra" / "config.yaml").read_text()
    again = subprocess.run([*command, "seed=2"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "already holds a run" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    assert (tmp_path / ".hydra" / "config.yaml").read_text() == record


def test_resume_auto_starts_a_new_run_or_continues_the_directorys_own(tmp_path):
    first = _run(tmp_path, "train.max_steps=8", "resume=auto")  # nothing there: a new run
    assert first["vector_step"] == 8
    rows = _metrics(tmp_path)
    assert _run(tmp_path, "train.max_steps=16", "resume=auto")["vector_step"] == 16
    assert _metrics(tmp_path)[: len(rows)] == rows and len(_metrics(tmp_path)) == 2 * len(rows)


def test_resume_auto_of_a_finished_run_trains_nothing_and_keeps_its_summary(tmp_path):
    first = _run(tmp_path, "maps.train=[tiny/box]", "train.max_steps=8")
    assert first["ended"] == "budget" and not first["converged"] and first["wall_s"] > 0
    summary = (tmp_path / "summary.json").read_text()
    checkpoint = (tmp_path / "checkpoints" / "last.pt").read_bytes()
    again = _run(tmp_path, "maps.train=[tiny/box]", "train.max_steps=8", "resume=auto")
    assert again == first
    assert (tmp_path / "summary.json").read_text() == summary
    assert (tmp_path / "checkpoints" / "last.pt").read_bytes() == checkpoint
    # A summary an older ccrl wrote is returned in today's format, the file left as it was.
    old = {key: value for key, value in first.items()
           if key not in ("format", "converged", "ended", "wall_s")}
    (tmp_path / "summary.json").write_text(json.dumps({**old, "finished": True}))
    upgraded = _run(tmp_path, "maps.train=[tiny/box]", "train.max_steps=8", "resume=auto")
    assert upgraded == {**old, "format": SUMMARY_FORMAT, "converged": True, "ended": None,
                        "wall_s": None}
    assert json.loads((tmp_path / "summary.json").read_text()) == {**old, "finished": True}


@pytest.mark.slow
def test_a_multirun_over_another_key_stopped_in_its_second_job_resumes_each_in_its_own_dir(
        tmp_path):
    sweep = tmp_path / "sweep"
    command = [sys.executable, "-m", "ccrl.cli.train", "-m", "optim.lr=0.001,0.0003", *TINY,
               "logger=none", "maps.train=[tiny/box]", "train.max_steps=64",
               f"hydra.sweep.dir={sweep}"]
    runs = {lr: sweep / f"ccppo_seed1_optim.lr@{lr}" for lr in ("0.001", "0.0003")}
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    for _ in range(1500):  # job 0 done, job 1 saved its first evaluation
        if (runs["0.0003"] / "checkpoints" / "last.pt").is_file() or process.poll() is not None:
            break
        time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode in (0, 143), stderr[-2000:]
    first_summary = (runs["0.001"] / "summary.json").read_text()
    again = subprocess.run([*command, "resume=auto"], capture_output=True, text=True,
                           cwd=tmp_path, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert sorted(path.name for path in sweep.iterdir() if path.is_dir()) == sorted(
        path.name for path in runs.values())
    for lr, run_dir in runs.items():
        state = load_checkpoint(run_dir)
        assert state["config"]["optim"]["lr"] == float(lr)
        assert state["counters"]["vector_step"] == 64 and len(state["metrics"]) == 8
    assert (runs["0.001"] / "summary.json").read_text() == first_summary


@pytest.mark.slow
def test_resume_of_a_run_directory_continues_there_and_the_console_reads_cleanly(tmp_path):
    run_dir = tmp_path / "run"
    _run(run_dir, "maps.train=[tiny/box]", "train.max_steps=8")
    result = subprocess.run(
        [sys.executable, "-m", "ccrl.cli.train", *[o for o in TINY if o != "progress=false"],
         "progress=true", "logger=none", "maps.train=[tiny/box]", "train.max_steps=16",
         f"resume={run_dir}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
        timeout=300, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert result.returncode == 0, result.stdout[-2000:]
    assert not (tmp_path / "outputs").exists()
    assert load_checkpoint(run_dir)["counters"]["vector_step"] == 16
    # One terminal: log lines start their own line, never after the bar's text.
    pieces = re.split(r"[\r\n]", result.stdout)
    logged = [piece for piece in pieces if "][INFO] - " in piece]
    assert logged and all(piece.startswith("[") for piece in logged), logged
    assert "LazyTensorStorage" not in result.stdout
    assert any(f"] - {run_dir}: finished its budget at vector step 16, 16 transitions in "
               in piece for piece in logged), logged[-1]


@pytest.mark.slow
def test_a_rerun_sweep_with_resume_auto_continues_every_run(tmp_path):
    sweep = tmp_path / "sweep"
    command = [sys.executable, "-m", "ccrl.cli.train", "-m", "seed=1,2", *TINY, "logger=none",
               "maps.train=[tiny/box]", "resume=auto", f"hydra.sweep.dir={sweep}"]
    first = subprocess.run([*command, "train.max_steps=8"], capture_output=True, text=True,
                           timeout=300)
    assert first.returncode == 0, first.stderr[-2000:]
    again = subprocess.run([*command, "train.max_steps=16"], capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    for seed in (1, 2):
        state = load_checkpoint(sweep / f"ccppo_seed{seed}")
        assert state["counters"]["vector_step"] == 16 and len(state["metrics"]) == 2


@pytest.mark.slow
def test_a_sweep_on_submitits_local_executor_runs_and_resumes_every_job(tmp_path):
    # The SLURM launcher's local twin: the same engine, jobs as local processes.
    sweep = tmp_path / "sweep"
    command = [sys.executable, "-m", "ccrl.cli.train", "-m", "hydra/launcher=local_jobs",
               "seed=1,2", *TINY, "logger=none", "maps.train=[tiny/box]", "resume=auto",
               f"hydra.sweep.dir={sweep}"]
    for budget in (8, 16):  # the second pass is a preempted sweep submitted again
        result = subprocess.run([*command, f"train.max_steps={budget}"], capture_output=True,
                                text=True, timeout=600, cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-2000:]
        for seed in (1, 2):
            assert len(_metrics(sweep / f"ccppo_seed{seed}")) == budget // 8


@pytest.mark.slow
def test_an_optuna_search_runs_its_trials_and_reports_the_best_summary(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
    import yaml

    sweep = tmp_path / "search"
    result = subprocess.run(
        [sys.executable, "-m", "ccrl.cli.train", "-m", "hydra/sweeper=tune",
         "hydra.sweeper.n_trials=3", *TINY, "logger=none", "maps.train=[tiny/box]",
         "train.max_steps=24", f"hydra.sweep.dir={sweep}"],
        capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    trials = sorted(sweep.glob("ccppo_seed1_trial*"))
    assert [trial.name for trial in trials] == [f"ccppo_seed1_trial{n}" for n in range(3)]
    objective = {trial: json.loads((trial / "summary.json").read_text())["explore_rate"]
                 for trial in trials}
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert best["best_value"] == max(objective.values())
    # The best parameters are those the best trial ran with.
    best_trial = max(trials, key=lambda trial: objective[trial])
    ran_with = dict(arg.split("=", 1) for arg in
                    yaml.safe_load((best_trial / ".hydra" / "overrides.yaml").read_text()))
    assert set(best["best_params"]) == {"optim.lr", "algorithm.learner.clip_epsilon",
                                        "algorithm.learner.entropy_coeff"}
    for key, value in best["best_params"].items():
        assert float(ran_with[key]) == pytest.approx(value)
    # Each trial drew its own parameters from the search space.
    learning_rates = {yaml.safe_load((trial / ".hydra" / "overrides.yaml").read_text())[0]
                      for trial in trials}
    assert len(learning_rates) == 3


def test_the_slurm_launcher_takes_its_documented_keys():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")  # the slurm extra
    from hydra import compose, initialize_config_module

    from ccrl.training.config import register_configs

    register_configs()
    with initialize_config_module("ccrl.conf", version_base=None):
        cfg = compose("config", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=cpu",
                                           "hydra.launcher.cpus_per_task=4"],
                      return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.partition, launcher.cpus_per_task, launcher.gpus_per_node) == ("cpu", 4, 0)
    assert launcher.timeout_min == 1440


@pytest.mark.slow
def test_a_resumed_runs_rate_counts_only_its_own_transitions(tmp_path):
    _run(tmp_path, "train.max_steps=16")
    summary = _run(tmp_path, "train.max_steps=24", f"resume={tmp_path}")
    own = summary["transitions"] - 16  # one copy per level, one level: a transition a step
    busy = sum(v for k, v in json.loads((tmp_path / "summary.json").read_text())["seconds"]
               .items() if k != "first_update")
    # summary.json rounds the seconds to 0.01 s: loose, yet far from the 3x of all 24.
    assert summary["transitions_per_s"] * busy == pytest.approx(own, rel=0.25)


def _train_command(run_dir, *overrides):
    return [sys.executable, "-m", "ccrl.cli.train", *TINY, "logger=none",
            "maps.train=[tiny/box]", *overrides, f"hydra.run.dir={run_dir}"]


def _files(directory):
    """Every file under ``directory`` with its bytes."""
    return {path.relative_to(directory): path.read_bytes()
            for path in sorted(directory.rglob("*")) if path.is_file()}


@pytest.mark.slow
def test_a_failed_command_never_removes_the_directory_of_a_starting_run(tmp_path):
    # Run A owns the directory and has written only Hydra's files so far, as while it
    # draws a generated pool.
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "config.yaml").write_text("seed: 1\n")
    (run_dir / "train.log").write_text("")
    starting = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        (run_dir / LOCK_NAME).write_text(f"{starting.pid}\n")
        before = _files(run_dir)
        for bad in (["train.max_steps=0"], ["maps.train=[no/such_map]"]):
            result = subprocess.run([sys.executable, "-m", "ccrl.cli.train", *bad,
                                     f"hydra.run.dir={run_dir}"],
                                    capture_output=True, text=True, timeout=300)
            assert result.returncode == 2, result.stderr[-2000:]
            assert len(result.stderr.strip().splitlines()) == 1, result.stderr
            assert _files(run_dir) == before
    finally:
        starting.kill()
        starting.wait()


@pytest.mark.slow
def test_a_failed_command_keeps_a_directory_that_existed_before_it(tmp_path):
    # No lock (its run was never started), yet not this command's to remove.
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / "train.log").write_text("notes of an earlier attempt\n")
    bad_map = tmp_path / "open.txt"
    bad_map.write_text("##\n#.\n")  # found, so refused only once the run loads it
    for directory in (run_dir, tmp_path / "new"):
        result = subprocess.run(_train_command(directory, f"maps.train=[{bad_map}]"),
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 2 and "touches the map edge" in result.stderr, \
            result.stderr[-2000:]
    assert (run_dir / "train.log").read_text().startswith("notes of an earlier attempt")
    assert not (tmp_path / "new").exists()  # the one this command made is gone


@pytest.mark.slow
@pytest.mark.parametrize("resume", ["auto", "dir"])
def test_a_run_killed_before_its_first_checkpoint_starts_again_on_resume(tmp_path, resume):
    run_dir = tmp_path / "run"
    process = subprocess.Popen(_train_command(run_dir, "train.max_steps=100000",
                                              "eval.every=100000"),
                               stderr=subprocess.DEVNULL, cwd=tmp_path)
    for _ in range(600):  # metrics.csv is written when the loop starts
        if (run_dir / "metrics.csv").is_file():
            break
        time.sleep(0.2)
    process.kill()
    process.wait()
    assert not (run_dir / "checkpoints" / "last.pt").exists()

    again = subprocess.run(
        _train_command(run_dir, "train.max_steps=16", "eval.every=8",
                       f"resume={'auto' if resume == 'auto' else run_dir}"),
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "stopped before its first checkpoint" in (run_dir / "train.log").read_text()
    fresh = tmp_path / "fresh"
    subprocess.run(_train_command(fresh, "train.max_steps=16", "eval.every=8"),
                   capture_output=True, timeout=300, cwd=tmp_path, check=True)
    assert _metrics(run_dir) == _metrics(fresh) and len(_metrics(run_dir)) == 2
    assert load_checkpoint(run_dir)["counters"]["vector_step"] == 16


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_process_group_with_env_workers_stops_cleanly(tmp_path, signum, code):
    # What a terminal's Ctrl-C and a scheduler's SIGTERM send: every env worker gets it too.
    run_dir = tmp_path / "run"
    overrides = ["maps.train=[tiny/box,tiny/corridor]", "algorithm=ppo", "env.num_workers=2"]
    process = subprocess.Popen(_train_command(run_dir, *overrides, "train.max_steps=100000"),
                               stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                               start_new_session=True)
    for _ in range(600):  # wait for its first evaluation: the workers run by then
        if (run_dir / "metrics.csv").is_file() and len(_metrics(run_dir)) >= 2:
            break
        time.sleep(0.2)
    os.killpg(process.pid, signum)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == code, stderr[-2000:]
    assert "Traceback" not in stderr and "died" not in stderr, stderr[-2000:]
    assert f"resume={run_dir}" in stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped_by"] == signal.Signals(signum).name
    assert load_checkpoint(run_dir)["counters"]["vector_step"] == summary["vector_step"]
    budget = summary["vector_step"] + 8
    resumed = subprocess.run(
        _train_command(run_dir, *overrides, f"train.max_steps={budget}", f"resume={run_dir}"),
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert load_checkpoint(run_dir)["counters"]["vector_step"] == budget


@pytest.mark.slow
def test_a_refused_resume_writes_nothing_into_the_run(tmp_path):
    command = _train_command(tmp_path, "train.max_steps=8")
    assert subprocess.run(command, capture_output=True, timeout=300).returncode == 0
    before = _files(tmp_path)
    refused = subprocess.run([*command, "seed=2", f"resume={tmp_path}"], capture_output=True,
                             text=True, timeout=300)
    assert refused.returncode == 2
    assert refused.stderr.strip() == ("ccrl-train: error: resume: seed is 1 in the "
                                      "checkpoint, 2 now")
    assert _files(tmp_path) == before


@pytest.mark.slow
def test_a_refused_job_of_a_sweep_writes_nothing_into_its_run(tmp_path):
    sweep = tmp_path / "sweep"
    command = [sys.executable, "-m", "ccrl.cli.train", "-m", *TINY, "logger=none",
               "maps.train=[tiny/box]", "seed=1", f"hydra.sweep.dir={sweep}"]
    assert subprocess.run([*command, "train.max_steps=8"], capture_output=True,
                          timeout=300).returncode == 0
    run = sweep / "ccppo_seed1"
    assert yaml.safe_load((run / ".hydra" / "config.yaml").read_text())["seed"] == 1
    before = {name: data for name, data in _files(run).items() if name.name != "train.log"}
    # resume=auto of the same job under another protocol: the job refuses it
    refused = subprocess.run([*command, "train.max_steps=16", "env.num_obstacles=2",
                              "resume=auto"], capture_output=True, text=True, timeout=300)
    assert "env.num_obstacles" in refused.stderr, refused.stderr[-2000:]
    after = {name: data for name, data in _files(run).items() if name.name != "train.log"}
    assert after == before


@pytest.mark.slow
def test_a_command_on_a_directory_in_use_writes_nothing_there(tmp_path):
    command = _train_command(tmp_path, "train.max_steps=8")
    assert subprocess.run(command, capture_output=True, timeout=300).returncode == 0
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        (tmp_path / LOCK_NAME).write_text(f"{live.pid}\n")
        before = _files(tmp_path)
        again = subprocess.run([*command, "train.max_steps=16", f"resume={tmp_path}"],
                               capture_output=True, text=True, timeout=300)
        assert again.returncode == 2 and f"in use by process {live.pid}" in again.stderr
        assert _files(tmp_path) == before
    finally:
        live.kill()
        live.wait()


@pytest.mark.slow
def test_resume_refuses_another_evaluation_protocol_naming_the_key_and_both_values(tmp_path):
    _run(tmp_path / "first", "maps.train=[tiny/box]", "train.max_steps=8", "logger=none")
    changes = {"env.max_episode_steps": (10, 11), "env.num_obstacles": (4, 3),
               "eval.success_threshold": (1.0, 0.9), "curriculum.threshold": (0.95, 0.5),
               "algorithm.name": ("ccppo", "renamed")}
    for key, (then, now) in changes.items():
        with pytest.raises(ConfigError) as error:
            _run(tmp_path / "rest", "maps.train=[tiny/box]", "train.max_steps=16",
                 f"{key}={now}", f"resume={tmp_path / 'first'}")
        assert str(error.value) == f"resume: {key} is {then!r} in the checkpoint, {now!r} now"
    assert not (tmp_path / "rest").exists()


@pytest.mark.slow
def test_resume_refuses_an_edited_map_and_warns_for_a_checkpoint_without_map_hashes(
        tmp_path, caplog):
    room = tmp_path / "room.txt"
    room.write_text("\n".join(["#" * 10, *["#........#"] * 8, "#" * 10]) + "\n")
    common = [f"maps.train=[{room}]", "logger=none", "env.num_obstacles=1"]
    _run(tmp_path / "run", *common, "train.max_steps=8")
    room.write_text("\n".join(["#" * 10, "#..#.....#", *["#........#"] * 7, "#" * 10]) + "\n")
    with pytest.raises(ConfigError, match=f"resume: map {room} of maps.train has changed"):
        _run(tmp_path / "run", *common, "train.max_steps=16", f"resume={tmp_path / 'run'}")
    # A checkpoint written before maps were hashed resumes, saying so.
    path = tmp_path / "run" / "checkpoints" / "last.pt"
    state = load_checkpoint(path)
    del state["map_hashes"]
    save_checkpoint(path, state)
    with caplog.at_level("WARNING"):
        assert _run(tmp_path / "run", *common, "train.max_steps=16",
                    f"resume={tmp_path / 'run'}")["vector_step"] == 16
    assert "records no map hashes" in caplog.text


@pytest.mark.slow
def test_free_cores_choose_each_update_s_threads_and_say_so(tmp_path, caplog, monkeypatch):
    chosen = []
    real = loop.FreeCoreThreads.learning_threads
    monkeypatch.setattr(loop.FreeCoreThreads, "learning_threads",
                        lambda self, transitions=None: chosen.append(transitions)
                        or real(self, transitions))
    before = torch.get_num_threads()
    with caplog.at_level("INFO", logger=loop.__name__):
        summary = _run(tmp_path / "run", "maps.train=[tiny/box]", "train.max_steps=32",
                       "train.free_cores=true", "logger=none")
    torch.set_num_threads(before)
    updates = summary["vector_step"] // 8
    # Every update asked for its threads with its rollout's size: 1 copy x 8 steps.
    assert chosen == [8] * updates
    [line] = [r.message for r in caplog.records if "from the free cores" in r.message]
    # 8 transitions are far below a second thread's share: one thread for every update.
    assert line.endswith(f"updates per torch thread count (from the free cores): "
                         f"{{1: {updates}}}")
