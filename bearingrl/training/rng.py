"""The process-wide random number generators a training run uses: torch's, numpy's
(prioritized replay samples with it) and Python's.

``seed_everything(seed)`` seeds them; ``capture_rng`` / ``restore_rng`` save and put back their
states (checkpoints store them, so a resumed run draws the same numbers); ``isolated_rng()``
runs a block on its own copy of them and leaves the caller's streams as they were.
"""

from __future__ import annotations

import random
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's (CPU and every CUDA device's) global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def capture_rng() -> dict[str, Any]:
    """torch's (CPU), numpy's and Python's global RNG states, as tensors and containers
    (loadable with ``torch.load(weights_only=True)``)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "python": random.getstate(),
    }


def restore_rng(state: dict[str, Any]) -> None:
    """Put back what ``capture_rng`` returned."""
    torch.set_rng_state(state["torch"])
    if "numpy" in state:
        n = state["numpy"]
        np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    if "python" in state:
        version, internal, gauss = state["python"]
        random.setstate((version, tuple(internal), gauss))


@contextmanager
def isolated_rng() -> Iterator[None]:
    """Run the block on the current generators, then put their states back (CUDA's included),
    so whatever the block seeds or draws does not reach the caller's streams."""
    saved = capture_rng()
    with torch.random.fork_rng(devices=list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []):
        try:
            yield
        finally:
            restore_rng(saved)


__all__ = ["capture_rng", "isolated_rng", "restore_rng", "seed_everything"]
