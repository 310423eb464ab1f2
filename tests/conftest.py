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
