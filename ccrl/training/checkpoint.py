"""Training checkpoints: one ``torch.save`` file, written atomically, and the RNG states.

A checkpoint is a dict (model, optimizer, curriculum state, counters, metrics rows, RNG
states, config); :func:`save_checkpoint` writes it beside its destination and renames it
into place, so an interrupted write never leaves a broken ``last.pt``.
"""

from __future__ import annotations

import os
import random
from pathlib import Path

import numpy as np
import torch

CHECKPOINT_NAME = "checkpoints/last.pt"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read; the message is one line naming the path."""


def save_checkpoint(path: str | Path, state: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    torch.save(state, partial)
    os.replace(partial, path)


def resolve_checkpoint(path: str | Path) -> Path:
    """``path`` itself if it is a file, else the run directory's ``checkpoints/last.pt``."""
    path = Path(path).expanduser()
    if path.is_dir():
        path = path / CHECKPOINT_NAME
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    return path


def load_checkpoint(path: str | Path) -> dict:
    path = resolve_checkpoint(path)
    try:
        # The file holds our own plain state (dicts, tensors, lists): weights_only is enough.
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - any unreadable file gets the same message
        raise CheckpointError(f"cannot read checkpoint {path}: {error}") from None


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
