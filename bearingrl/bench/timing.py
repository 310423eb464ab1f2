"""The one timing helper of the benchmarks: repeated, round-robin measurements with their spread.

A benchmark hands ``measure`` its contenders (closures, one call each = one unit of work) and
gets back, for each, a ``Timing``: the per-call wall-clock and process-CPU seconds of every
repetition (each repetition is the mean over ``inner`` calls, or over as many calls as fill
``min_time`` seconds). Tables print the median with the min-max range next to it
(``Timing.cell``) and flag a cell whose range exceeds ``NOISY_SPREAD`` times its median (a
``*``, explained by ``spread_note`` under the table): on a shared machine such a cell is mostly
the neighbours' load.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from typing import Any

import torch

NOISY_SPREAD = 0.5  # a cell is flagged when (max - min) / median exceeds this


def sync_device() -> None:
    """Wait for queued CUDA work; without it a clock measures only the kernel launches."""
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()


@dataclass(frozen=True)
class Timing:
    """Seconds per call, one sample per repetition: ``wall_s`` (wall clock) and ``cpu_s``
    (process CPU time, all threads; it stops while the process is descheduled, so a busy
    machine disturbs it less)."""

    wall_s: tuple[float, ...]
    cpu_s: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.wall_s or len(self.wall_s) != len(self.cpu_s):
            raise ValueError(
                f"Timing.wall_s and Timing.cpu_s must be equally long and not empty, got "
                f"{len(self.wall_s)} and {len(self.cpu_s)} samples"
            )

    @property
    def median(self) -> float:
        """Median wall-clock seconds per call."""
        return statistics.median(self.wall_s)

    @property
    def cpu_median(self) -> float:
        """Median process-CPU seconds per call."""
        return statistics.median(self.cpu_s)

    def spread(self, cpu: bool = False) -> float:
        """``(max - min) / median`` of the wall (or CPU) samples; 0 for one sample, inf for a 0 median."""
        samples = self.cpu_s if cpu else self.wall_s
        mid = statistics.median(samples)
        width = max(samples) - min(samples)
        if width == 0:
            return 0.0
        return width / mid if mid > 0 else math.inf

    def noisy(self, threshold: float = NOISY_SPREAD, cpu: bool = False) -> bool:
        """Whether the spread exceeds ``threshold`` (the ``*`` of a table cell)."""
        return self.spread(cpu) > threshold

    def cell(self, scale: float = 1e3, digits: int = 3, cpu: bool = False, threshold: float = NOISY_SPREAD) -> str:
        """``"median (min-max)"`` in seconds times ``scale`` (ms by default), ``*`` appended when
        the cell is noisy: e.g. ``"1.234 (1.100-2.010)*"``."""
        samples = self.cpu_s if cpu else self.wall_s
        mid = statistics.median(samples)
        text = f"{mid * scale:.{digits}f} ({min(samples) * scale:.{digits}f}-{max(samples) * scale:.{digits}f})"
        return text + ("*" if self.noisy(threshold, cpu) else "")


def write_table(text: str, out: str | None) -> None:
    """``--out``: the benchmark's table written atomically to ``out`` (its folder made), and a
    line saying where; nothing when ``out`` is empty. (Every benchmark prints its table too.)"""
    if not out:
        return
    from pathlib import Path

    from bearingrl.files import atomic_write_text

    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text if text.endswith("\n") else text + "\n")
    print(f"table: {path}")


def stamp(args: Any, what: str) -> str:
    """A benchmark table's first lines: the command as typed, then ``what`` and the UTC time
    (``"<what>, YYYY-MM-DD HH:MM UTC"``), which the caller may go on after."""
    from datetime import UTC, datetime

    from bearingrl.cli.common import command_line

    return f"{command_line(args)}\n{what}, {datetime.now(UTC):%Y-%m-%d %H:%M} UTC"


def spread_note(threshold: float = NOISY_SPREAD) -> str:
    """The line under a table that explains its timing cells."""
    return (
        "Timing cells: median (min-max) over the repetitions; * = the range exceeds "
        f"{threshold:g} x the median (max - min > {threshold:g} median): mostly other processes' load, "
        "read that cell as noise."
    )


def calls_to_fill(fn: Callable[[], Any], min_time: float) -> int:
    """How many calls of ``fn`` last at least ``min_time`` seconds, from one timed call (>= 1)."""
    sync_device()
    start = time.perf_counter()
    fn()
    sync_device()
    one = time.perf_counter() - start
    return max(1, math.ceil(min_time / max(one, 1e-7)))


def time_calls(
    fn: Callable[..., Any],
    inner: int | None = None,
    min_time: float = 0.0,
    setup: Callable[[], Any] | None = None,
) -> tuple[float, float]:
    """One repetition: mean wall-clock and process-CPU seconds per call of ``fn``, over
    ``inner`` calls or, without ``inner``, over as many calls as fill ``min_time`` seconds
    (at least one). With ``setup``, each call is ``fn(setup())`` and only ``fn`` is timed."""
    if inner is not None and (not isinstance(inner, int) or isinstance(inner, bool) or inner < 1):
        raise ValueError(f"inner must be None or an integer >= 1, got {inner!r}")
    if not (isinstance(min_time, int | float) and math.isfinite(min_time) and min_time >= 0):
        raise ValueError(f"min_time must be a finite number >= 0, got {min_time!r}")
    calls, wall, cpu = 0, 0.0, 0.0
    if setup is None:
        sync_device()
        c0, t0 = time.process_time(), time.perf_counter()
        while True:
            fn()
            calls += 1
            if (inner is not None and calls >= inner) or (inner is None and time.perf_counter() - t0 >= min_time):
                break
        sync_device()
        return (time.perf_counter() - t0) / calls, (time.process_time() - c0) / calls
    while True:
        arg = setup()
        sync_device()
        c0, t0 = time.process_time(), time.perf_counter()
        fn(arg)
        sync_device()
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        calls += 1
        if (inner is not None and calls >= inner) or (inner is None and wall >= min_time):
            return wall / calls, cpu / calls


def measure(
    contenders: Mapping[Hashable, Callable[..., Any]],
    reps: int,
    inner: int | Mapping[Hashable, int] | None = None,
    min_time: float = 0.0,
    warmup: int = 0,
    on_repetition: Callable[[int], None] | None = None,
    setup: Callable[[], Any] | Mapping[Hashable, Callable[[], Any]] | None = None,
) -> dict[Hashable, Timing]:
    """Time every contender ``reps`` times, round-robin (repetition r of every contender before
    repetition r + 1 of any), so the machine's load hits them alike; ``warmup`` untimed calls
    of each first. ``inner``: calls per repetition (one number, or one per contender); without
    it each repetition lasts at least ``min_time`` seconds. ``on_repetition(r)`` is called after
    repetition ``r`` (1-based) of every contender, e.g. for a progress line. With ``setup`` (one
    for all, or one per contender) every call, warm-up ones too, is ``fn(setup())`` and only
    ``fn`` is timed (``time_calls``)."""
    if not isinstance(reps, int) or isinstance(reps, bool) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if not isinstance(warmup, int) or isinstance(warmup, bool) or warmup < 0:
        raise ValueError(f"warmup must be an integer >= 0, got {warmup!r}")
    calls = {k: inner.get(k) if isinstance(inner, Mapping) else inner for k in contenders}
    setups = {k: setup.get(k) if isinstance(setup, Mapping) else setup for k in contenders}
    for key, fn in contenders.items():
        for _ in range(warmup):
            fn() if setups[key] is None else fn(setups[key]())
    samples: dict[Hashable, list[tuple[float, float]]] = {k: [] for k in contenders}
    for rep in range(reps):
        for key, fn in contenders.items():
            samples[key].append(time_calls(fn, calls[key], min_time, setups[key]))
        if on_repetition is not None:
            on_repetition(rep + 1)
    return {k: Timing(tuple(w for w, _ in s), tuple(c for _, c in s)) for k, s in samples.items()}


__all__ = [
    "NOISY_SPREAD",
    "Timing",
    "calls_to_fill",
    "measure",
    "spread_note",
    "sync_device",
    "time_calls",
    "write_table",
]
