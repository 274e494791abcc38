"""Thread use per phase and OpenMP's waiting policy."""

import os
import subprocess
import sys

import pytest

import torch

from ccrl.threads import (
    FreeCoreChunks,
    FreeCoreThreads,
    ThreadPlan,
    chunk_workers,
    run_chunks,
    set_chunk_workers,
    update_threads,
)


@pytest.mark.parametrize("cores, learning, chunk_workers", [(1, 1, 1), (2, 1, 2), (8, 4, 1),
                                                             (16, 8, 1)])
def test_automatic_plan_steps_on_one_thread_and_learns_on_a_share_of_the_cores(
        monkeypatch, cores, learning, chunk_workers):
    monkeypatch.setattr(os, "cpu_count", lambda: cores)
    assert ThreadPlan.automatic() == ThreadPlan(stepping=1, learning=learning,
                                                chunk_workers=chunk_workers)


def test_an_explicit_thread_count_holds_for_every_phase(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    assert ThreadPlan.from_setting(3) == ThreadPlan(3, 3)
    assert ThreadPlan.from_setting(0) == ThreadPlan(1, 8)


def _wait_policy_after_import(environment: dict) -> str:
    code = "import ccrl, os; print(os.environ.get('OMP_WAIT_POLICY'))"
    return subprocess.run([sys.executable, "-c", code], env=environment, text=True,
                          capture_output=True, check=True).stdout.strip()


@pytest.mark.slow
def test_importing_ccrl_makes_idle_openmp_threads_sleep_unless_told_otherwise():
    clean = {key: value for key, value in os.environ.items() if key != "OMP_WAIT_POLICY"}
    assert _wait_policy_after_import(clean) == "PASSIVE"
    assert _wait_policy_after_import({**clean, "OMP_WAIT_POLICY": "ACTIVE"}) == "ACTIVE"


@pytest.fixture(autouse=True)
def torch_threads_restored():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


class FakeMachine:
    """A clock, the machine's busy CPU seconds and this process's, moved by hand."""

    def __init__(self):
        self.now = self.busy = self.own = 0.0

    def run(self, seconds: float, own_cores: float, other_cores: float) -> None:
        self.now += seconds
        self.own += own_cores * seconds
        self.busy += (own_cores + other_cores) * seconds

    def threads(self, cores: int) -> FreeCoreThreads:
        return FreeCoreThreads(ThreadPlan(1, 1), cores, busy_seconds=lambda: self.busy,
                               own_seconds=lambda: self.own, clock=lambda: self.now)


@pytest.mark.parametrize("cores, others, expected", [
    (2, 0.0, 2), (2, 0.3, 1), (2, 1.0, 1), (2, 3.0, 1), (4, 0.0, 4), (4, 1.0, 3), (4, 2.7, 1)])
def test_free_core_threads_learn_on_the_cores_the_rest_left_idle(cores, others, expected):
    machine = FakeMachine()
    threads = machine.threads(cores)
    threads.learn()  # the first update: the plan's thread count, nothing measured yet
    assert torch.get_num_threads() == 1
    machine.run(2.0, own_cores=1, other_cores=others)
    threads.step()  # the update's end: the others' load measured over it
    assert threads.others == pytest.approx(others)
    machine.run(1.0, own_cores=1, other_cores=cores)  # collection: not measured
    threads.step()
    threads.learn()
    assert torch.get_num_threads() == expected
    assert threads.chosen == ({1: 1, expected: 1} if expected != 1 else {1: 2})
    threads.step()
    assert torch.get_num_threads() == 1


def test_free_core_threads_give_the_cores_back_when_a_load_starts():
    machine = FakeMachine()
    threads = machine.threads(2)
    threads.learn()
    machine.run(1.0, own_cores=1, other_cores=0)
    threads.step()
    threads.learn()
    assert torch.get_num_threads() == 2
    # A busy loop shares the two cores with the update's two threads.
    machine.run(1.0, own_cores=4 / 3, other_cores=2 / 3)
    threads.step()
    threads.learn()
    assert torch.get_num_threads() == 1


def test_without_proc_stat_free_core_threads_are_the_plan():
    threads = FreeCoreThreads(ThreadPlan(1, 3), 8, busy_seconds=lambda: None)
    for _ in range(2):
        threads.learn()
        assert torch.get_num_threads() == 3
        threads.step()
        assert torch.get_num_threads() == 1


@pytest.mark.parametrize("transitions, expected", [(None, 4), (1024, 1), (2048, 2), (3072, 3),
                                                   (5120, 4)])
def test_free_core_threads_leave_a_small_rollout_on_one_thread(transitions, expected):
    machine = FakeMachine()
    threads = machine.threads(4)
    threads.learn(transitions)
    machine.run(1.0, own_cores=1, other_cores=0)
    threads.step()
    assert threads.learning_threads(transitions) == expected


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_run_chunks_returns_every_chunks_result_in_order_on_any_worker_count(workers):
    import threading

    set_chunk_workers(workers)
    try:
        names = run_chunks(lambda chunk: (chunk, threading.current_thread().name), range(7))
    finally:
        set_chunk_workers(1)
    assert [chunk for chunk, _ in names] == list(range(7))
    # The caller takes every workers-th chunk from the first; the pool takes the rest.
    caller = threading.current_thread().name
    assert [name == caller for _, name in names] == [i % workers == 0 for i in range(7)]


def test_a_plan_sets_its_chunk_workers_and_free_cores_keep_one():
    ThreadPlan(1, 1, chunk_workers=2).learn()
    assert chunk_workers() == 2
    FreeCoreThreads(ThreadPlan(1, 1, chunk_workers=2), 2, busy_seconds=lambda: None).learn()
    assert chunk_workers() == 1
    with pytest.raises(ValueError, match="at least 1"):
        set_chunk_workers(0)


@pytest.mark.parametrize("others, expected", [(0.0, 2), (0.3, 1), (1.0, 1)])
def test_free_core_chunks_run_on_two_threads_only_while_a_core_is_free(others, expected):
    machine = FakeMachine()
    chunks = FreeCoreChunks(ThreadPlan(1, 1, chunk_workers=2), 2,
                            busy_seconds=lambda: machine.busy, own_seconds=lambda: machine.own,
                            clock=lambda: machine.now)
    try:
        chunks.learn()  # nothing measured yet: the plan's two chunk threads
        assert chunk_workers() == 2 and torch.get_num_threads() == 1
        machine.run(2.0, own_cores=2 - others, other_cores=others)
        chunks.step()
        chunks.learn()
        assert chunk_workers() == expected and torch.get_num_threads() == 1
        assert chunks.chosen == ({2: 2} if expected == 2 else {2: 1, 1: 1})
    finally:
        set_chunk_workers(1)


def test_a_runs_update_threads_follow_its_settings():
    assert isinstance(update_threads(ThreadPlan(1, 1, chunk_workers=2), False), FreeCoreChunks)
    free = update_threads(ThreadPlan(1, 1, chunk_workers=2), True)
    assert type(free) is FreeCoreThreads
    assert update_threads(ThreadPlan(1, 1), False) == ThreadPlan(1, 1)
