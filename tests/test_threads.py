"""Thread use per phase and OpenMP's waiting policy."""

import os
import subprocess
import sys

import pytest

from ccrl.threads import ThreadPlan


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
