"""Thread use per phase and OpenMP's waiting policy."""

import os
import subprocess
import sys

import pytest

import torch

from ccrl.threads import FreeCoreThreads, ThreadPlan


@pytest.mark.parametrize("cores, learning", [(1, 1), (2, 1), (8, 4), (16, 8)])
def test_automatic_plan_steps_on_one_thread_and_learns_on_a_share_of_the_cores(
        monkeypatch, cores, learning):
    monkeypatch.setattr(os, "cpu_count", lambda: cores)
    assert ThreadPlan.automatic() == ThreadPlan(stepping=1, learning=learning)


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
