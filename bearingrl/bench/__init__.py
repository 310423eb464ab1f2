"""Benchmarks (``bearingrl bench NAME``), printed as Markdown tables; the one home of them all.

- ``env`` (:mod:`bearingrl.bench.env_throughput`): env-steps/s and particle-updates/s of the
  TorchRL env, the bare simulator step and a naive per-environment loop;
- ``backends`` (:mod:`bearingrl.bench.backends`): the simulator backends head to head;
- ``greedy`` (:mod:`bearingrl.bench.greedy_latency`): the greedy planner's ms per decision;
- ``train`` (:mod:`bearingrl.bench.train`): the training loop's frames/s, updates/s and phases;
- ``sanity`` (:mod:`bearingrl.bench.sanity`): the learners on Pendulum-v1 and CartPole-v1;
- ``planners`` (:mod:`bearingrl.bench.planner_latency`): ms per decision of planner specs.

Each module exposes ``add_arguments(parser)``, ``run(args) -> int`` and ``main()`` (so
``python -m bearingrl.bench.NAME`` works too); the registry is ``BENCHMARKS`` in
:mod:`bearingrl.cli.bench`. ``cuda_check.sh`` here is the prepared GPU check (CUDA tests and
throughput on a GPU machine).
"""
