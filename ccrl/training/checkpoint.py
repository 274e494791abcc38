"""Training checkpoints: one ``torch.save`` file, written atomically, and the RNG states.

A checkpoint is a dict (its ``format``, the network's weights, the learner's state,
curriculum state, counters, metrics rows, RNG states, config; older formats are read
through :mod:`ccrl.training.formats`); :func:`save_checkpoint` writes it beside its destination and renames it
into place, so an interrupted write never leaves a broken ``last.pt``.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import random
from pathlib import Path

import numpy as np
import torch

from ccrl.training.formats import FormatError, upgrade_checkpoint

CHECKPOINT_NAME = "checkpoints/last.pt"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read; the message is one line naming the path."""


def save_checkpoint(path: str | Path, state: dict) -> None:
    """Writes ``state`` to ``path`` through :func:`partial_path`. A write that fails (a full
    disk: torch's ``unexpected pos``; a directory one may not write in) is a one-line
    :class:`CheckpointError`, and the checkpoint already at ``path`` is kept."""
    path = Path(path)
    partial = partial_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(state, partial)
        os.replace(partial, path)
    except BaseException as error:
        with contextlib.suppress(OSError):  # no directory to hold it: nothing to remove
            partial.unlink(missing_ok=True)
        if not isinstance(error, (OSError, RuntimeError)):
            raise
        reason = str(error).strip().splitlines()[0] if str(error).strip() else repr(error)
        kept = "the previous checkpoint is kept" if path.is_file() else "nothing was saved"
        raise CheckpointError(f"cannot write {path} ({reason}); {kept}") from None


def partial_path(path: Path) -> Path:
    """Where :func:`save_checkpoint` writes before the rename."""
    return path.with_name(path.name + ".partial")


def discard_partial(path: str | Path) -> bool:
    """Removes the half-written file a killed :func:`save_checkpoint` left beside
    ``path``; returns whether there was one. Call it only while owning the run."""
    partial = partial_path(Path(path))
    if partial.is_file():
        partial.unlink()
        return True
    return False


def resolve_checkpoint(path: str | Path) -> Path:
    """``path`` itself if it is a file, else the run directory's ``checkpoints/last.pt``."""
    path = Path(path).expanduser()
    if path.is_dir():
        path = path / CHECKPOINT_NAME
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    return path


def load_checkpoint(path: str | Path) -> dict:
    """The state dict of a ccrl training checkpoint (a file or a run directory); a file
    that is empty, cut short, someone else's pickle or not a training checkpoint is a
    one-line :class:`CheckpointError` naming it."""
    path = resolve_checkpoint(path)
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: empty file, not a checkpoint")
    try:
        # The file holds our own plain state (dicts, tensors, lists): weights_only is enough.
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        # weights_only refuses any object but plain state: someone else's pickle.
        raise CheckpointError(f"{path}: not a ccrl checkpoint (it holds other objects "
                              "than tensors and plain values)") from None
    except Exception as error:  # noqa: BLE001 - a cut-short or foreign file, however it fails
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else repr(error)
        raise CheckpointError(f"{path}: cannot read it as a checkpoint, truncated or not a "
                              f"torch file ({first_line})") from None
    if not isinstance(state, dict) or not {"agent", "config"} <= state.keys():
        raise CheckpointError(f"{path}: not a ccrl training checkpoint (no 'agent' weights)")
    try:
        return upgrade_checkpoint(state, str(path))
    except FormatError as error:
        raise CheckpointError(str(error)) from None


def rng_states() -> dict:
    """The states of every generator training draws from (torch, numpy, random)."""
    name, keys, position, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        # numpy's key array as a tensor: weights_only loading accepts no numpy arrays.
        "numpy": (name, torch.from_numpy(keys.astype(np.int64)), position, has_gauss, cached),
        "python": random.getstate(),
    }


def set_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    name, keys, position, has_gauss, cached = states["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), position, has_gauss, cached))
    random.setstate(states["python"])
