"""Children end with their command: SIGTERM runs the cleanup, kill -9 of the parent ends them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux's")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): read its state
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _wait_gone(pid: int, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


def _wait_for_file(path, seconds: float = 30.0) -> str:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if path.is_file() and path.read_text().strip():
            return path.read_text().strip()
        time.sleep(0.05)
    raise AssertionError(f"{path} never appeared")


PARENT = """
import subprocess, sys, time
from bearingrl.processes import die_with_parent
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"], preexec_fn=die_with_parent)
open(sys.argv[1], "w").write(str(child.pid))
time.sleep(120)
"""


def test_a_child_ends_when_its_parent_is_killed_with_sigkill(tmp_path):
    pid_file = tmp_path / "child.pid"
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(pid_file)])
    try:
        child = int(_wait_for_file(pid_file))
        assert _alive(child)
        parent.kill()  # no handler runs: only the kernel can tell the child
        parent.wait()
        assert _wait_gone(child), "the child outlived its killed parent"
    finally:
        parent.kill()


CLEANUP = """
import sys, time
from bearingrl.processes import terminate_raises
with terminate_raises():
    try:
        open(sys.argv[1], "w").write("started")
        time.sleep(120)
    finally:
        open(sys.argv[2], "w").write("cleaned up")
"""


def test_sigterm_raises_so_that_cleanup_runs_and_the_status_is_143(tmp_path):
    started, cleaned = tmp_path / "started", tmp_path / "cleaned"
    proc = subprocess.Popen([sys.executable, "-c", CLEANUP, str(started), str(cleaned)])
    _wait_for_file(started)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 143
    assert cleaned.read_text() == "cleaned up"


RECIPE = """
import sys
from pathlib import Path
from bearingrl import recipe as R
from bearingrl.processes import terminate_raises

pid_file = Path(sys.argv[2])
R._train_command = lambda run, seed: [
    sys.executable, "-c",
    f"import os, time; open({str(pid_file)!r} + str({seed}), 'w').write(str(os.getpid())); time.sleep(120)",
]
run = R.RecipeRun(R.load_recipe("sac_entropy_shield"), Path(sys.argv[1]), workers=2, log=lambda line: None)
with terminate_raises():
    R.train_seeds(run)
"""


def test_a_recipe_stopped_by_sigterm_stops_the_seeds_it_was_training(tmp_path):
    pid_file = tmp_path / "seed.pid"
    proc = subprocess.Popen([sys.executable, "-c", RECIPE, str(tmp_path / "recipe"), str(pid_file)])
    try:
        children = [int(_wait_for_file(tmp_path / f"seed.pid{seed}")) for seed in (0, 1)]
        assert all(_alive(pid) for pid in children)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 143
        assert all(_wait_gone(pid) for pid in children), "a seed kept training after its recipe stopped"
    finally:
        proc.kill()


def _workers_of(pid: int) -> list[int]:
    """The multiprocessing workers (spawned ``python -c 'from multiprocessing.spawn ...'``) whose parent is ``pid``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid = int(fh.read().split(")")[-1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmdline = fh.read()
        except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
            continue
        if ppid == pid and b"spawn_main" in cmdline:
            found.append(int(entry))
    return found


COMPARE = [
    "compare", "--eval-set", "v2val_default", "--episodes", "8", "--chunk-size", "4", "--set", "n_particles=300",
    "--policies", "mcts:iterations=60:depth=4:particles=100", "--latency-batches", "", "--no-figures",
    "--no-progress", "--workers", "2",
]  # fmt: skip


@pytest.mark.parametrize("stop", ["SIGTERM", "SIGKILL"])
def test_a_stopped_compare_leaves_no_worker_running(tmp_path, stop):
    proc = subprocess.Popen(
        [sys.executable, "-m", "bearingrl.cli", *COMPARE, "--out", str(tmp_path / "out")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            workers = _workers_of(proc.pid)
        assert len(workers) == 2, textwrap.shorten(proc.stderr.read().decode() if proc.poll() is not None else "", 500)
        time.sleep(1.0)  # the workers are inside their first chunk
        proc.send_signal(getattr(signal, stop))
        status = proc.wait(timeout=60)
        assert status == (143 if stop == "SIGTERM" else -signal.SIGKILL)
        assert all(_wait_gone(pid, 20) for pid in workers), "a worker outlived its compare"
    finally:
        proc.kill()
