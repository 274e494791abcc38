"""One run per directory, one process per run, and a clean stop on a signal.

A run directory holds one run's results (``metrics.csv``, ``checkpoints/``). A new run
refuses a directory that already holds results unless it resumes them, and a lock file
(``.ccrl.lock``, the owner's pid) keeps a second process out while a run owns it, so two
runs can never splice or empty each other's files. :class:`StopSignals` turns SIGINT and
SIGTERM into a request that the training loop honours between two updates.

Example:
    >>> import tempfile, pathlib
    >>> run_dir = pathlib.Path(tempfile.mkdtemp())
    >>> check_new_run(run_dir, resume=None)          # empty: a new run may start here
    >>> with owned(run_dir):
    ...     (run_dir / LOCK_NAME).exists()
    True
"""

from __future__ import annotations

import os
import signal
from contextlib import contextmanager
from pathlib import Path

from ccrl.training.checkpoint import CHECKPOINT_NAME, resolve_checkpoint
from ccrl.training.config import ConfigError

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


def check_new_run(run_dir: Path, resume: str | None) -> None:
    """Refuses ``run_dir`` if it holds another run's results: those of a run that is not
    the one ``resume`` continues."""
    held = [name for name in RESULTS if (run_dir / name).exists()]
    if not held:
        return
    if resume is not None and run_of(resume) == run_dir.resolve():
        return
    raise RunDirError(
        f"{run_dir} already holds a run ({', '.join(held)}): continue it with "
        f"resume={run_dir}, or give another hydra.run.dir")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


@contextmanager
def owned(run_dir: Path):
    """Holds ``run_dir``'s lock for the duration; a lock of a live process is a one-line
    :class:`RunDirError`, a stale one (its process gone, e.g. after a kill -9) is taken
    over."""
    lock = run_dir / LOCK_NAME
    try:
        descriptor = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        text = lock.read_text().strip()
        owner = int(text) if text.isdigit() else None
        if owner is not None and owner != os.getpid() and _alive(owner):
            raise RunDirError(f"{run_dir} is in use by process {owner} (its lock {lock}); "
                              "wait for that run or stop it") from None
        descriptor = os.open(lock, os.O_WRONLY | os.O_TRUNC)
    with os.fdopen(descriptor, "w") as file:
        file.write(f"{os.getpid()}\n")
    try:
        yield
    finally:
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
