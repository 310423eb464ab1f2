"""``bearingrl bench NAME [options]``: run one of the registered benchmarks.

``BENCHMARKS`` is the registry (the one place that lists them). Every benchmark module, in
``bearingrl/bench/``, exposes ``add_arguments(parser)`` and ``run(args) -> int``; add a new
one with a line here. A
benchmark's module (and torch) is imported only when that benchmark is parsed.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from bearingrl.cli.common import LazyParser, UsageError, writable_file, writable_folder

# name -> (module, one-line help)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "env": (
        "bearingrl.bench.env_throughput",
        "env-steps/s and particle-updates/s: TorchRL env, bare sim step, naive per-env loop",
    ),
    "backends": (
        "bearingrl.bench.backends",
        "simulator backends head to head (eager, compiled, fused) and the TorchRL wrapper cost",
    ),
    "greedy": ("bearingrl.bench.greedy_latency", "greedy planner ms per decision for K samples and N particles"),
    "train": (
        "bearingrl.bench.train",
        "the training loop's frames/s, updates/s and wall time per phase, for variants of a config",
    ),
    "sanity": (
        "bearingrl.bench.sanity",
        "the learners on Pendulum-v1 (DDPG, TD3) and CartPole-v1 (DQN): frames to a return threshold",
    ),
    "update": (
        "bearingrl.bench.update",
        "ms per gradient update: the direct loss, TorchRL's loss module, and it under torch.compile",
    ),
    "planners": ("bearingrl.bench.planner_latency", "ms per decision at B = 1 and per env at B = 64 for planner specs"),
    "quality": (
        "bearingrl.bench.quality",
        "time to quality of trained recipes: each seed's training minutes and frames/s, from its logs",
    ),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(
        dest="benchmark", metavar="NAME", help=f"one of {list(BENCHMARKS)}", parser_class=LazyParser
    )
    for name, (module, help_text) in BENCHMARKS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, module=module)
        p.set_defaults(_bench_module=module)


def run(args: argparse.Namespace) -> int:
    module = getattr(args, "_bench_module", None)
    if module is None:
        print(f"bearingrl bench: choose a benchmark, one of {list(BENCHMARKS)} (see bearingrl bench --help)")
        return 2
    check_common_arguments(args)
    return int(importlib.import_module(module).run(args) or 0)


def check_common_arguments(args: argparse.Namespace) -> None:
    """The options several benchmarks share, checked before any timing: ``--reps`` and the
    other counts at least 1, ``--out`` writable (a file, or the sanity benchmark's folder)."""
    for flag in ("reps", "warmup", "decisions", "repeats"):
        value = getattr(args, flag, None)
        low = 0 if flag == "warmup" else 1
        if value is not None and (not isinstance(value, int) or value < low):
            raise UsageError(f"--{flag}", f"must be an integer >= {low}, got {value!r}")
    out = getattr(args, "out", None)
    if out not in (None, ""):
        if isinstance(out, Path) or getattr(args, "benchmark", "") == "sanity":
            writable_folder(out, "--out")
        else:
            writable_file(out, "--out")
