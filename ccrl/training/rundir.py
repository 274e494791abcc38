"""One run per directory, one process per run, and a clean stop on a signal.

A run directory holds one run's results (``metrics.csv``, ``checkpoints/``). A new run
refuses a directory that already holds results unless it resumes them, and a lock file
(``.ccrl.lock``: the owner's host, boot, pid namespace and pid) keeps a second process out
while a run owns it, so two runs can never splice or empty each other's files. A lock is
taken over only when its owner is known to be gone: a dead pid on this host (same boot,
same pid namespace), or a host that has rebooted since. A lock from another host or pid
namespace (a second node on a shared disk) is always refused, since no process here can
tell whether its owner lives; the error says how to release it. :class:`StopSignals` turns
SIGINT and SIGTERM into a request that the training loop honours between two updates.

Example:
    >>> import tempfile, pathlib
    >>> run_dir = pathlib.Path(tempfile.mkdtemp())
    >>> check_new_run(run_dir, resume=None)          # empty: a new run may start here
    >>> with owned(run_dir):
    ...     (run_dir / LOCK_NAME).exists()
    True
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from contextlib import contextmanager
from pathlib import Path

from ccrl.training.checkpoint import CHECKPOINT_NAME, resolve_checkpoint
from ccrl.settings import ConfigError

LOCK_NAME = ".ccrl.lock"
#: What a run writes that a new run would overwrite.
RESULTS = ("metrics.csv", CHECKPOINT_NAME, "summary.json")


class RunDirError(ConfigError):
    """A run directory that belongs to another run; the message is one line."""


def run_of(checkpoint: str | Path) -> Path:
    """The run directory a checkpoint (or a run directory) belongs to."""
    path = resolve_checkpoint(checkpoint).resolve()
    return path.parent.parent if path.parent.name == Path(CHECKPOINT_NAME).parent.name \
        else path.parent


def check_new_run(run_dir: Path, resume: str | None, restart: bool = False) -> None:
    """Refuses ``run_dir`` if it holds another run's results: those of a run that is not
    the one ``resume`` continues, nor (``restart``) one that stopped before its first
    checkpoint and so has nothing to continue (:func:`never_checkpointed`)."""
    held = [name for name in RESULTS if (run_dir / name).exists()]
    if not held:
        return
    if resume is not None and run_of(resume) == run_dir.resolve():
        return
    if restart and never_checkpointed(run_dir):
        return
    raise RunDirError(
        f"{run_dir} already holds a run ({', '.join(held)}): continue it with "
        f"resume={run_dir}, or give another hydra.run.dir")


def never_checkpointed(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds results of a run stopped before its first checkpoint
    (killed, or failed at its start): rows it would write again, nothing learned."""
    return (not (run_dir / CHECKPOINT_NAME).is_file()
            and any((run_dir / name).exists() for name in RESULTS))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


def _read_or_empty(path: str) -> str:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return ""


def lock_owner() -> dict:
    """Who this process is, as a lock records it: the host name, the kernel's boot id
    (another after a reboot), the pid namespace (another in a container or under
    ``unshare --pid``, where pids mean other processes) and the pid."""
    try:
        namespace = os.readlink("/proc/self/ns/pid")
    except OSError:
        namespace = ""
    return {"host": socket.gethostname(),
            "boot": _read_or_empty("/proc/sys/kernel/random/boot_id"),
            "pid_namespace": namespace, "pid": os.getpid()}


def _read_lock(lock: Path) -> dict | None:
    """The owner a lock names; a lock of the pid-only format counts as this host's, and
    an unreadable one (empty, cut short) as None."""
    try:
        text = lock.read_text().strip()
    except FileNotFoundError:
        return None
    if text.isdigit():
        return {**lock_owner(), "pid": int(text)}
    try:
        owner = json.loads(text)
    except json.JSONDecodeError:
        return None
    return owner if isinstance(owner, dict) and isinstance(owner.get("pid"), int) else None


def check_not_in_use(run_dir: Path) -> None:
    """Refuses ``run_dir`` in one line (:class:`RunDirError`) while its lock may belong to
    a live process: one on this host, or any on another host or pid namespace. Returns if
    there is no lock, or a stale one (its owner gone), which :func:`owned` takes over."""
    lock = run_dir / LOCK_NAME
    owner = _read_lock(lock)
    if owner is None:
        return
    me = lock_owner()
    if owner == me:
        return
    here = (owner.get("host"), owner.get("pid_namespace")) == (me["host"], me["pid_namespace"])
    if here and owner.get("boot") == me["boot"]:
        if _alive(owner["pid"]):
            raise RunDirError(f"{run_dir} is in use by process {owner['pid']} (its lock "
                              f"{lock}); wait for that run or stop it")
        return
    if here:
        return  # this host has rebooted since: its owner is gone
    try:
        age = f", last written {time.time() - lock.stat().st_mtime:.0f} s ago"
    except OSError:
        age = ""
    raise RunDirError(
        f"{run_dir} is in use by process {owner['pid']} on host {owner.get('host')} "
        f"(pid namespace {owner.get('pid_namespace') or '?'}{age}), which cannot be checked "
        f"from here; if that run is gone (its node or job ended), delete {lock} and run again")


@contextmanager
def owned(run_dir: Path):
    """Holds ``run_dir``'s lock for the duration; a lock that may be a live process's is
    a one-line :class:`RunDirError` (:func:`check_not_in_use`), a stale one (its process
    gone, e.g. after a kill -9) is taken over."""
    lock = run_dir / LOCK_NAME
    try:
        descriptor = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        check_not_in_use(run_dir)
        descriptor = os.open(lock, os.O_WRONLY | os.O_TRUNC)
    with os.fdopen(descriptor, "w") as file:
        file.write(json.dumps(lock_owner()) + "\n")
    try:
        yield
    finally:
        # Only our own lock: one that another process took over (after a wrong manual
        # release, say) is left to it.
        if _read_lock(lock) == lock_owner():
            lock.unlink(missing_ok=True)


class StopSignals:
    """While active, SIGINT and SIGTERM set :attr:`received` instead of killing the run;
    a second one of either acts as usual (a KeyboardInterrupt or the default exit).

    Only the main thread can install handlers; elsewhere (a launcher's worker thread)
    this does nothing and the signals keep their usual effect.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received: int | None = None
        self._previous: dict = {}

    def _handle(self, signum, frame):
        if self.received is not None:  # the second time: stop now
            signal.signal(signum, self._previous.get(signum, signal.SIG_DFL))
            signal.raise_signal(signum)
            return
        self.received = signum

    def __enter__(self) -> StopSignals:
        try:
            for signum in self.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        except ValueError:  # not the main thread
            self._previous.clear()
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    @property
    def name(self) -> str | None:
        return None if self.received is None else signal.Signals(self.received).name


class TrainingError(RuntimeError):
    """Training cannot go on (a NaN, a dead env worker); the message is one line naming
    the step or the worker, and the run's last checkpoint is its last good one."""


class Interrupted(Exception):
    """The run in ``run_dir`` stopped on a signal after saving its checkpoint;
    ``exit_code`` is the shell's convention, 128 + the signal number (130 for SIGINT, 143
    for SIGTERM)."""

    def __init__(self, signum: int, run_dir: Path):
        self.signum, self.run_dir = signum, run_dir
        super().__init__(f"stopped by {signal.Signals(signum).name}; its checkpoint is in "
                         f"{run_dir}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum
