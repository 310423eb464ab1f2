"""``bearingrl bench NAME [options]``: run one of the registered benchmarks.

Every benchmark module exposes ``add_arguments(parser)`` and ``run(args) -> int``; add a
new one by adding a line to ``BENCHMARKS``.
"""

from __future__ import annotations

import argparse
import importlib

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
    "planners": ("bearingrl.bench.planner_latency", "ms per decision at B = 1 and per env at B = 64 for planner specs"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="benchmark", metavar="NAME", help=f"one of {list(BENCHMARKS)}")
    for name, (module, help_text) in BENCHMARKS.items():
        try:
            mod = importlib.import_module(module)
        except ImportError:  # a benchmark whose module is not (yet) there is simply not offered
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_bench_module=module)


def run(args: argparse.Namespace) -> int:
    module = getattr(args, "_bench_module", None)
    if module is None:
        print(f"bearingrl bench: choose a benchmark, one of {list(BENCHMARKS)} (see bearingrl bench --help)")
        return 2
    return int(importlib.import_module(module).run(args) or 0)
