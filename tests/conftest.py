"""Shared test set-up: one torch thread (the machine is small and shared)."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

import pytest  # noqa: E402


def pytest_configure(config):
    """In the main process only (not in a pytest-xdist worker), and only while the fused
    kernels' numba cache is empty: compile them first (``tests/warm_kernels.py``, two processes
    side by side), so the processes the tests start find them compiled."""
    import subprocess
    import sys
    from pathlib import Path

    if hasattr(config, "workerinput") or os.environ.get("BEARINGRL_NUMBA_CACHE") == "0":
        return
    kernels = Path(__file__).resolve().parents[1] / "bearingrl" / "kernels"
    if list((kernels / "__pycache__").glob("*.nbi")):
        return
    try:
        import numba  # noqa: F401
    except ImportError:  # the fused backends fall back to torch: nothing to compile
        return
    script = Path(__file__).resolve().parent / "warm_kernels.py"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    parts = [subprocess.Popen([sys.executable, str(script), part], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE) for part in ("sim", "planner")]  # fmt: skip
    for part in parts:
        _, err = part.communicate(timeout=600)
        if part.returncode != 0:  # the tests that use the kernels will say what is wrong
            print(f"warm_kernels.py failed ({part.returncode}): {err.decode()[-500:]}", file=sys.stderr)


@pytest.fixture(autouse=True)
def _private_ledger(tmp_path_factory, monkeypatch):
    """Test-set looks made by tests go to a temporary ledger, never the project's."""
    monkeypatch.setenv("BEARINGRL_LEDGER", str(tmp_path_factory.mktemp("ledger")))


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_in_the_test_folder(tmp_path_factory):
    """Stable-Baselines3 makes a folder for its logger at every ``learn`` (in the system's
    temporary folder unless ``SB3_LOGDIR`` names one): the tests' go under pytest's own."""
    os.environ.setdefault("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-logs")))


# The test files that take longest (seconds of a full run on a 2-core machine, measured with
# --durations), started first so that the two test processes finish together: pytest-xdist's
# --dist loadfile hands out whole files in collection order (make test passes
# --no-loadscope-reorder, which would otherwise order them by their number of tests).
LONGEST_FILES = (
    "test_sweep_cluster.py",  # a three-node Ray cluster (100 s)
    "test_sweep.py",  # sweeps on a local Ray (40-70 s)
    "test_examples.py",
    "test_parallel_compare.py",
    "test_install.py",
    "test_direct_updates.py",
    "test_sb3.py",
    "test_processes.py",
    "test_cli_errors.py",
    "test_imports.py",
)


def pytest_collection_modifyitems(config, items):
    """The files in ``LONGEST_FILES`` first (in its order), then the others by their number of
    tests, most first; the tests of a file keep their order."""
    counts: dict[str, int] = {}
    for item in items:
        counts[item.path.name] = counts.get(item.path.name, 0) + 1
    first = {name: i for i, name in enumerate(LONGEST_FILES)}
    order = sorted(counts, key=lambda name: (first.get(name, len(first)), -counts[name], name))
    rank = {name: i for i, name in enumerate(order)}
    items.sort(key=lambda item: rank[item.path.name])  # stable: a file's tests keep their order
