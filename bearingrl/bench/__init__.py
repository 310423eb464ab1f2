"""Throughput and latency benchmarks (``bearingrl bench NAME``), printed as Markdown tables.

``env`` (issue 2, :mod:`bearingrl.bench.env_throughput`): env-steps/s and
particle-updates/s of the TorchRL env, the bare simulator step and a naive per-environment
loop. Each benchmark module exposes ``add_arguments(parser)`` and ``run(args) -> int``;
:mod:`bearingrl.bench.cli` lists them.
"""
