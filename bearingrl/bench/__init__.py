"""Benchmarks (``bearingrl bench NAME``), printed as Markdown tables; the one home of them all.

- ``env`` (:mod:`bearingrl.bench.env_throughput`): env-steps/s and particle-updates/s of the
  TorchRL env, the bare simulator step and a naive per-environment loop;
- ``backends`` (:mod:`bearingrl.bench.backends`): the simulator backends head to head;
- ``greedy`` (:mod:`bearingrl.bench.greedy_latency`): the greedy planner's ms per decision;
- ``train`` (:mod:`bearingrl.bench.train`): the training loop's frames/s, updates/s and phases;
- ``sanity`` (:mod:`bearingrl.bench.sanity`): the learners on Pendulum-v1 and CartPole-v1;
- ``planners`` (:mod:`bearingrl.bench.planner_latency`): ms per decision of planner specs.

Each module exposes ``add_arguments(parser)`` and ``run(args) -> int``; the one way to run
them is ``bearingrl bench NAME`` (the registry is ``BENCHMARKS`` in :mod:`bearingrl.cli.bench`,
which checks the options they share). ``cuda_check.sh`` here is the prepared GPU check (CUDA tests and
throughput on a GPU machine).
"""
