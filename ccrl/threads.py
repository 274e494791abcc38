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

The update also splits each minibatch's map-encoder passes into chunks
(``model.grad_chunks``, :mod:`ccrl.agent.models`) whose gradients are summed in chunk
order, so its numbers are the same however many threads run the chunks. On a machine of
2 cores the automatic plan runs them on up to 2 threads (:func:`run_chunks`;
``chunk_workers``), one torch thread each, and :func:`update_threads` gives a run's
updates the second one only while the rest of the machine leaves a core free
(:class:`FreeCoreChunks`): 1.16x to 1.55x the update on an idle machine, 0.89x to 0.97x
beside a busy loop, had it kept two.

``train.free_cores=true`` (:class:`FreeCoreThreads`) gives the update, before each one, one
thread per core that the rest of the machine left idle during the previous update, where
its rollout is large enough for a second thread to pay: on an idle 2-core machine two
threads from 2,048 transitions on (CCPPO's second stage), one beside a competing busy loop
or on the paper's first stage. The thread count changes how the
convolutions' gradients are summed, so such a run's numbers depend on the machine's load;
the default keeps them the same on a busy and an idle machine.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

#: OpenMP reads its waiting policy once, when torch loads it: :mod:`ccrl` sets it first.
OPENMP_WAIT_POLICY = ("OMP_WAIT_POLICY", "PASSIVE")


def prefer_passive_openmp_wait() -> None:
    """Idle OpenMP threads sleep rather than spin, unless the environment says otherwise."""
    os.environ.setdefault(*OPENMP_WAIT_POLICY)


@dataclass(frozen=True)
class ThreadPlan:
    """Torch intra-op threads while stepping envs (and evaluating) and while learning, and
    the threads that run the update's chunks (:func:`run_chunks`), each with ``learning``
    intra-op threads."""

    stepping: int
    learning: int
    chunk_workers: int = 1

    @classmethod
    def automatic(cls) -> "ThreadPlan":
        cores = os.cpu_count() or 1
        if cores <= 2:
            return cls(stepping=1, learning=1, chunk_workers=cores)
        return cls(stepping=1, learning=cores // 2)

    @classmethod
    def from_setting(cls, num_threads: int) -> "ThreadPlan":
        """``num_threads`` threads throughout (chunks in turn on the calling thread), or
        :meth:`automatic` for 0."""
        return cls(num_threads, num_threads) if num_threads else cls.automatic()

    def step(self) -> None:
        import torch

        torch.set_num_threads(self.stepping)

    def learn(self, transitions: int | None = None) -> None:
        """Threads for an update on ``transitions`` samples (the same for any number)."""
        import torch

        torch.set_num_threads(self.learning)
        set_chunk_workers(self.chunk_workers)


class _ChunkWorkers:
    """The threads beside the caller's that :func:`run_chunks` hands chunks to."""

    def __init__(self):
        self.count, self.pool = 1, None

    def resize(self, count: int) -> None:
        if count == self.count:
            return
        if self.pool is not None:
            self.pool.shutdown(wait=True)
        self.count = count
        self.pool = (ThreadPoolExecutor(count - 1, thread_name_prefix="ccrl-chunk")
                     if count > 1 else None)


_CHUNK_WORKERS = _ChunkWorkers()


def set_chunk_workers(count: int) -> None:
    """How many threads :func:`run_chunks` uses from now on, the caller's included."""
    if count < 1:
        raise ValueError(f"chunk workers must be at least 1, got {count}")
    _CHUNK_WORKERS.resize(count)


def chunk_workers() -> int:
    return _CHUNK_WORKERS.count


def run_chunks(work: Callable[[Any], Any], chunks: Sequence[Any]) -> list[Any]:
    """``[work(chunk) for chunk in chunks]``, the chunks shared among the chunk workers
    (the calling thread takes every ``count``-th, beginning with the first). ``work`` must
    set whatever thread-local torch state it needs (grad mode, autocast) itself."""
    import torch

    pool, count = _CHUNK_WORKERS.pool, _CHUNK_WORKERS.count
    if pool is None or len(chunks) < 2:
        return [work(chunk) for chunk in chunks]
    threads = torch.get_num_threads()

    def in_worker(chunk):
        # OpenMP's thread count is per thread, and oneDNN reads it: a worker left at
        # OpenMP's default would sum the convolutions' gradients in another order.
        torch.set_num_threads(threads)
        return work(chunk)

    futures = {i: pool.submit(in_worker, chunk) for i, chunk in enumerate(chunks) if i % count}
    results = {i: work(chunk) for i, chunk in enumerate(chunks) if not i % count}
    results.update((i, future.result()) for i, future in futures.items())
    return [results[i] for i in range(len(chunks))]


def _machine_busy_seconds() -> float | None:
    """CPU seconds that every core of the machine spent busy since boot (``/proc/stat``),
    or None where the file is missing (not Linux) or unreadable."""
    try:
        with open("/proc/stat") as stat:
            fields = stat.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu":
        return None
    ticks = [int(value) for value in fields[1:]]
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)  # idle and iowait
    # steal and guest (from field 8 on) are already counted in user time or are not ours
    return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _process_seconds() -> float:
    times = os.times()
    return times.user + times.system


#: The smallest rollout per update thread that a second thread sped up: on the 2-core
#: machine of docs/PERFORMANCE.md a second thread gave 1.0x on 1,024 transitions (the
#: paper's stage 1, minibatches of 128) and 1.2x to 1.4x on 2,048 to 5,120.
TRANSITIONS_PER_LEARNING_THREAD = 1024


class FreeCoreThreads:
    """A :class:`ThreadPlan` whose update threads follow the cores left free by everything
    else on the machine during the previous update (``train.free_cores``).

    ``learn(transitions)`` sets ``1 + free`` threads (at most every core, and at most one
    per :data:`TRANSITIONS_PER_LEARNING_THREAD` of the update's rollout), ``free`` being the cores
    that the machine's other processes left idle on average during the previous update
    (from ``learn()`` to the next ``step()``; their busy time is the machine's less this
    process's), ``plan.learning`` for the first; ``step()`` sets ``plan.stepping``. Without
    ``/proc/stat`` it is ``plan`` unchanged. ``chosen`` counts the updates per thread count.
    """

    def __init__(self, plan: ThreadPlan, cores: int | None = None,
                 busy_seconds=_machine_busy_seconds, own_seconds=_process_seconds,
                 clock=None):
        import time

        self.plan, self.cores = plan, cores or os.cpu_count() or 1
        self._busy, self._own, self._clock = busy_seconds, own_seconds, clock or time.monotonic
        self._update_start: tuple[float, float, float] | None = None
        #: Cores the other processes kept busy during the last update measured.
        self.others: float | None = None
        self.chosen: Counter[int] = Counter()

    def _sample(self) -> tuple[float, float, float] | None:
        busy = self._busy()
        return None if busy is None else (self._clock(), busy, self._own())

    #: What :attr:`chosen` counts, for the run's log.
    counts = "torch thread count"

    def _free_cores(self) -> int | None:
        """Cores beside this process's that the others left idle during the previous
        update, or None before the first update measured."""
        if self.others is None:
            return None
        # A quarter core of slack: a core the others keep 80 % busy is not free.
        return max(0, int(self.cores - self.others + 0.25) - 1)

    def learning_threads(self, transitions: int | None = None) -> int:
        """The thread count for the next update, on ``transitions`` samples (None: any
        number), from the previous update's load."""
        free = self._free_cores()
        if free is None:
            return self.plan.learning
        threads = max(1, min(self.cores, 1 + free))
        if transitions is not None:
            threads = min(threads, max(1, transitions // TRANSITIONS_PER_LEARNING_THREAD))
        return threads

    def learn(self, transitions: int | None = None) -> None:
        chosen = self._set_threads(transitions)
        self.chosen[chosen] += 1
        self._update_start = self._sample()

    def _set_threads(self, transitions: int | None) -> int:
        """Sets the next update's threads; returns the count :attr:`chosen` counts."""
        import torch

        threads = self.learning_threads(transitions)
        torch.set_num_threads(threads)
        set_chunk_workers(1)  # the free cores go to the operators' own threads
        return threads

    def step(self) -> None:
        start, self._update_start = self._update_start, None
        if start is not None:
            end = self._sample()
            if end is not None and end[0] > start[0]:
                others = (end[1] - start[1]) - (end[2] - start[2])
                self.others = max(0.0, others) / (end[0] - start[0])
        self.plan.step()


class FreeCoreChunks(FreeCoreThreads):
    """A :class:`ThreadPlan` whose chunk threads (:func:`run_chunks`), at most
    ``plan.chunk_workers``, follow the cores that everything else on the machine left free
    during the previous update, measured as :class:`FreeCoreThreads` does; the operators
    keep ``plan.learning`` threads. The automatic plan's default on a machine of 2 cores:
    the chunks' sums do not depend on their threads, so neither do the run's numbers,
    and beside a busy loop two chunk threads ran at 0.89x to 0.97x the speed of one
    (docs/PERFORMANCE.md), so a busy machine gets one."""

    counts = "chunk thread count"

    def _set_threads(self, transitions: int | None) -> int:
        import torch

        free = self._free_cores()
        workers = self.plan.chunk_workers if free is None else max(
            1, min(self.plan.chunk_workers, 1 + free))
        torch.set_num_threads(self.plan.learning)
        set_chunk_workers(workers)
        return workers


def update_threads(plan: ThreadPlan, free_cores: bool) -> ThreadPlan | FreeCoreThreads:
    """What a run's update threads follow: ``plan``; with ``free_cores``
    (``train.free_cores``) the operators' threads on the free cores; else, where ``plan``
    has more than one chunk thread, the chunk threads on the free cores."""
    if free_cores:
        return FreeCoreThreads(plan)
    if plan.chunk_workers > 1:
        return FreeCoreChunks(plan)
    return plan
