"""Checkpoints: atomic writes, and a one-line error for every file that is not one."""

import pickle

import pytest
import torch

from ccrl.training.checkpoint import (
    CheckpointError,
    discard_partial,
    load_checkpoint,
    partial_path,
    save_checkpoint,
)
from ccrl.training.formats import CHECKPOINT_FORMAT

STATE = {"format": CHECKPOINT_FORMAT, "agent": {"weight": torch.ones(2)},
         "config": {"seed": 1}}


def test_a_saved_checkpoint_loads_back_from_the_file_or_the_run_directory(tmp_path):
    save_checkpoint(tmp_path / "checkpoints" / "last.pt", STATE)
    for spec in (tmp_path / "checkpoints" / "last.pt", tmp_path):
        assert torch.equal(load_checkpoint(spec)["agent"]["weight"], torch.ones(2))
    assert not partial_path(tmp_path / "checkpoints" / "last.pt").exists()


def bad_files(tmp_path):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    whole = tmp_path / "whole.pt"
    save_checkpoint(whole, STATE)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(whole.read_bytes()[:200])
    foreign = tmp_path / "foreign.pt"
    foreign.write_bytes(pickle.dumps(pickle.PickleError("someone else's object")))
    other = tmp_path / "other.pt"
    torch.save({"model": torch.ones(1)}, other)
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint\n")
    return {"empty": empty, "truncated": truncated, "foreign": foreign, "other": other,
            "text": text, "missing": tmp_path / "nowhere.pt"}


@pytest.mark.parametrize("kind", ["empty", "truncated", "foreign", "other", "text", "missing"])
def test_a_file_that_is_not_a_checkpoint_is_a_one_line_error_naming_it(tmp_path, kind):
    path = bad_files(tmp_path)[kind]
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(path)
    message = str(error.value)
    assert path.name in message and "\n" not in message
    assert "Errno" not in message


def test_a_failed_write_leaves_the_last_checkpoint_and_no_partial_file(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint(path, STATE)
    with pytest.raises((pickle.PicklingError, AttributeError)):
        save_checkpoint(path, {**STATE, "bad": lambda: None})  # cannot be pickled
    assert not partial_path(path).exists()
    assert load_checkpoint(path)["config"] == {"seed": 1}


def test_a_partial_file_left_by_a_kill_is_discarded(tmp_path):
    path = tmp_path / "last.pt"
    partial_path(path).write_bytes(b"half a checkpoint")
    assert discard_partial(path) and not partial_path(path).exists()
    assert not discard_partial(path)


def test_a_full_disk_is_a_one_line_error_that_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "checkpoints" / "last.pt"
    save_checkpoint(path, STATE)
    before = path.read_bytes()
    # Writes through the partial file land on /dev/full, which answers ENOSPC as a full disk does.
    partial_path(path).symlink_to("/dev/full")
    with pytest.raises(CheckpointError) as error:
        save_checkpoint(path, {**STATE, "agent": {"weight": torch.zeros(100_000)}})
    message = str(error.value)
    assert "\n" not in message and str(path) in message
    assert "the previous checkpoint is kept" in message
    assert path.read_bytes() == before and not partial_path(path).is_symlink()


def test_a_checkpoint_directory_that_cannot_be_made_is_a_one_line_error(tmp_path):
    (tmp_path / "checkpoints").write_text("a file where the directory belongs\n")
    with pytest.raises(CheckpointError, match="cannot write .*nothing was saved$") as error:
        save_checkpoint(tmp_path / "checkpoints" / "last.pt", STATE)
    assert "\n" not in str(error.value)


def test_a_checkpoint_of_the_first_format_reads_as_todays(tmp_path):
    # Format 1 (no "format" key): the loss keys and the optimiser's state where the
    # learner's are now, the schedule by name.
    path = tmp_path / "old.pt"
    save_checkpoint(path, {"agent": {}, "optimizer": {"state": {}, "param_groups": []},
                           "config": {"algorithm": {"name": "cppo", "schedule": "sequential"},
                                      "loss": {"epochs": 3, "drac_coeff": 0.0}}})
    state = load_checkpoint(path)
    assert state["format"] == CHECKPOINT_FORMAT and "optimizer" not in state
    assert state["learner"] == {"optimizer": {"state": {}, "param_groups": []}}
    algorithm = state["config"]["algorithm"]
    assert algorithm["schedule"] == {"_target_": "ccrl.training.curriculum.Sequential"}
    assert algorithm["learner"]["_target_"] == "ccrl.agent.ppo.PPODrAC"
    assert (algorithm["learner"]["epochs"], algorithm["learner"]["drac_coeff"]) == (3, 0.0)
    assert algorithm["learner"]["gamma"] == 0.995  # a key it lacked: the default
    assert "loss" not in state["config"]


def test_a_checkpoint_of_a_newer_format_is_a_one_line_error(tmp_path):
    path = tmp_path / "new.pt"
    save_checkpoint(path, {**STATE, "format": CHECKPOINT_FORMAT + 1})
    with pytest.raises(CheckpointError, match=f"{path}: checkpoint format "
                                              f"{CHECKPOINT_FORMAT + 1} is newer"):
        load_checkpoint(path)
