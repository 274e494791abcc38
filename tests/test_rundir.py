import json
import os
import shutil
import subprocess
import sys

import pytest

from ccrl.training.rundir import LOCK_NAME, RunDirError, lock_owner, owned


def _dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_the_lock_names_host_boot_pid_namespace_and_pid(tmp_path):
    with owned(tmp_path):
        held = json.loads((tmp_path / LOCK_NAME).read_text())
    assert held == lock_owner() and held["pid"] == os.getpid() and held["host"]
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_lock_of_another_host_is_refused_naming_it_and_how_to_release_it(tmp_path):
    # As a run on a second node of a shared disk leaves it: its pid means nothing here.
    other = {**lock_owner(), "host": "node-b", "pid": _dead_pid()}
    (tmp_path / LOCK_NAME).write_text(json.dumps(other) + "\n")
    with pytest.raises(RunDirError) as error, owned(tmp_path):
        pass
    message = str(error.value)
    assert "\n" not in message and "node-b" in message and str(other["pid"]) in message
    assert f"delete {tmp_path / LOCK_NAME}" in message
    assert json.loads((tmp_path / LOCK_NAME).read_text()) == other
    # Deleting the lock, as the message says, releases the directory.
    (tmp_path / LOCK_NAME).unlink()
    with owned(tmp_path):
        pass


@pytest.mark.parametrize("pid_only", [True, False], ids=["pid-only lock", "host lock"])
def test_a_lock_of_a_dead_process_on_this_host_is_taken_over(tmp_path, pid_only):
    pid = _dead_pid()
    text = f"{pid}\n" if pid_only else json.dumps({**lock_owner(), "pid": pid})
    (tmp_path / LOCK_NAME).write_text(text)
    with owned(tmp_path):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()


def test_a_lock_from_before_the_hosts_last_boot_is_taken_over(tmp_path):
    (tmp_path / LOCK_NAME).write_text(json.dumps({**lock_owner(), "boot": "another-boot",
                                                  "pid": os.getppid()}))
    with owned(tmp_path):
        pass


def _unshare_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "--pid", "--fork", "true"], capture_output=True,
                          check=False).returncode == 0


@pytest.mark.skipif(not _unshare_works(), reason="needs unshare --pid (root)")
def test_a_process_in_another_pid_namespace_never_takes_over_a_live_run(tmp_path):
    # What a second node on a shared disk sees: a live run's pid is no process of its own.
    (tmp_path / "checkpoints").mkdir()
    partial = tmp_path / "checkpoints" / "last.pt.partial"
    # What train() does first: own the directory, then drop a killed run's partial file.
    script = ("import sys; from pathlib import Path\n"
              "from ccrl.training.checkpoint import CHECKPOINT_NAME, discard_partial\n"
              "from ccrl.training.rundir import owned\n"
              "with owned(Path(sys.argv[1])): discard_partial(Path(sys.argv[1]) / CHECKPOINT_NAME)")
    with owned(tmp_path):
        partial.write_bytes(b"being written")
        other = subprocess.run(["unshare", "--pid", "--fork", sys.executable, "-c", script,
                                str(tmp_path)], capture_output=True, text=True, timeout=120,
                               check=False)
        assert other.returncode != 0
        assert "RunDirError" in other.stderr and "cannot be checked from here" in other.stderr
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert partial.read_bytes() == b"being written"
