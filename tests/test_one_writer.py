"""One writer per folder: a second trainer on a running run, or a second compare into a busy
output folder, is refused with one line naming the folder; a finished or killed writer leaves
no stale lock."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from train_utils import radio_config, run_iterations

from bearingrl.cli import main
from bearingrl.files import FolderBusyError, FolderLock
from bearingrl.training.trainer import OffPolicyTrainer


def test_a_second_resume_of_a_running_run_is_refused(tmp_path):
    first = OffPolicyTrainer(radio_config("dqn", tmp_path, name="run"))
    run_iterations(first, 1)
    path = first.save_checkpoint()
    second = OffPolicyTrainer(resume=path)
    try:
        with pytest.raises(FolderBusyError, match=rf"run directory {tmp_path / 'run'} is in use by another process"):
            second.start()
    finally:
        second.close()
    first.close()  # the first writer is done: the run can be resumed now
    third = OffPolicyTrainer(resume=path)
    try:
        third.start()
    finally:
        third.close()


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    code = f"from bearingrl.files import FolderLock; FolderLock({str(tmp_path)!r}).acquire(); import os; os._exit(9)"
    subprocess.run([sys.executable, "-c", code], check=False)
    with FolderLock(tmp_path):  # the dead process's lock went with it
        assert (tmp_path / FolderLock.NAME).read_text().strip() == str(os.getpid())


def test_a_second_compare_into_a_busy_folder_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    args = ["--episodes", "1", "--latency-batches", "", "--no-figures", "--no-progress", "--set", "n_particles=100"]
    with FolderLock(out):
        status = main(["compare", "--policies", "random", "--out", str(out), *args])
    assert status == 2
    err = capsys.readouterr().err
    assert "--out" in err and "in use by another process" in err and "Traceback" not in err


def test_a_lock_that_is_a_symlink_is_refused_and_its_target_kept(tmp_path, capsys):
    """A crafted folder whose .lock points at another file: the lock is refused before a byte
    is written, by the lock itself and by compare --out (one line naming --out)."""
    import hashlib

    from bearingrl.files import UnsafeLockError

    target = tmp_path / "precious.txt"
    target.write_text("the user's own file\n")
    digest = hashlib.sha256(target.read_bytes()).hexdigest()
    folder = tmp_path / "crafted"
    folder.mkdir()
    os.symlink(target, folder / ".lock")
    with pytest.raises(UnsafeLockError, match="not a plain file"):
        FolderLock(folder).acquire()
    argv = ["compare", "--policies", "random", "--episodes", "1", "--out", str(folder), "--no-progress",
            "--no-figures", "--latency-batches", "", "--set", "n_particles=100", "--set", "horizon=5"]  # fmt: skip
    assert main(argv) == 2
    assert "--out" in capsys.readouterr().err
    (folder / ".lock").unlink()
    (folder / ".lock").mkdir()
    with pytest.raises(UnsafeLockError):
        FolderLock(folder).acquire()
    assert hashlib.sha256(target.read_bytes()).hexdigest() == digest
    assert sorted(p.name for p in folder.iterdir()) == [".lock"]  # nothing else was written
