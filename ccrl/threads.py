"""Torch thread use per phase of a run, chosen from measurements (docs/PERFORMANCE.md).

Stepping envs and evaluating run many tiny tensor operations, where a second thread only
adds hand-over cost, and on a busy machine a thread that spins while it waits for work
takes the core from the thread that has work: ``ccrl-train`` ran 12x slower with torch's
default of two spinning threads on a 2-core machine with other work running. The update's
convolutions can use more cores, but on 2 cores the second thread gained 4 % idle and lost
25 % against one competing busy loop (``ccrl-bench train``). So by default
(:meth:`ThreadPlan.automatic`) stepping uses one thread, and the update one thread on a
machine of up to 2 cores and half the cores on a bigger one, leaving the rest to whatever
else runs there; idle OpenMP threads sleep at once instead of spinning
(``OMP_WAIT_POLICY=PASSIVE``, set when :mod:`ccrl` is imported before torch, unless the
environment sets it already).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

#: OpenMP reads its waiting policy once, when torch loads it: :mod:`ccrl` sets it first.
OPENMP_WAIT_POLICY = ("OMP_WAIT_POLICY", "PASSIVE")


def prefer_passive_openmp_wait() -> None:
    """Idle OpenMP threads sleep rather than spin, unless the environment says otherwise."""
    os.environ.setdefault(*OPENMP_WAIT_POLICY)


@dataclass(frozen=True)
class ThreadPlan:
    """Torch intra-op threads while stepping envs (and evaluating) and while learning."""

    stepping: int
    learning: int

    @classmethod
    def automatic(cls) -> "ThreadPlan":
        cores = os.cpu_count() or 1
        return cls(stepping=1, learning=1 if cores <= 2 else cores // 2)

    @classmethod
    def from_setting(cls, num_threads: int) -> "ThreadPlan":
        """``num_threads`` threads throughout, or :meth:`automatic` for 0."""
        return cls(num_threads, num_threads) if num_threads else cls.automatic()

    def step(self) -> None:
        import torch

        torch.set_num_threads(self.stepping)

    def learn(self) -> None:
        import torch

        torch.set_num_threads(self.learning)
