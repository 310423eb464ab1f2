"""Timing helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable

import torch


def sync_device() -> None:
    """Wait for queued CUDA work; without it a clock measures only the kernel launches."""
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()


def timed(fn: Callable[[], object], inner: int) -> tuple[float, float]:
    """Mean wall-clock and process-CPU seconds per call over ``inner`` calls. On a shared
    machine the CPU time is the less disturbed of the two (it stops while descheduled)."""
    sync_device()
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(inner):
        fn()
    sync_device()
    return (time.perf_counter() - t0) / inner, (time.process_time() - c0) / inner
