"""Where a training run's wall time goes: seconds per phase of the loop, accumulated.

``OffPolicyTrainer.clock`` is a ``PhaseClock``; the loop wraps each phase in
``with clock("sample"):``. A phase costs two ``perf_counter`` calls, so the clock is always on;
``bearingrl bench train`` prints it as a table, and the run's summary carries it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

# The loop's phases, in the order a table lists them.
PHASES = (
    "collect",  # the collector's next batch: env steps and the exploring policy
    "buffer_extend",  # writing the batch into the replay buffer
    "sample",  # drawing replay batches
    "update",  # losses, backward passes and optimiser steps (target updates included)
    "policy_sync",  # the collector's copy of the policy weights
    "evaluate",  # the periodic deterministic evaluation
    "log",  # CSV and wandb
    "checkpoint",  # checkpoints (with the replay buffer when it is saved)
)


class PhaseClock:
    """Accumulated wall-clock seconds per named phase (``seconds``) and call counts (``calls``)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    @contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        started = time.perf_counter()
        try:
            yield
        finally:
            self.add(phase, time.perf_counter() - started)

    def add(self, phase: str, seconds: float, calls: int = 1) -> None:
        """Count ``seconds`` (and ``calls``) towards ``phase``."""
        self.seconds[phase] = self.seconds.get(phase, 0.0) + seconds
        self.calls[phase] = self.calls.get(phase, 0) + calls

    def total_s(self) -> float:
        return sum(self.seconds.values())


__all__ = ["PHASES", "PhaseClock"]
