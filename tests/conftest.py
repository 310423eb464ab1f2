"""Shared test set-up: one torch thread (the machine is small and shared)."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _private_ledger(tmp_path_factory, monkeypatch):
    """Test-set looks made by tests go to a temporary ledger, never the project's."""
    monkeypatch.setenv("BEARINGRL_LEDGER", str(tmp_path_factory.mktemp("ledger")))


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
