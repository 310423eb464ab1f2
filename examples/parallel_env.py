"""Several batched radiolocation envs in TorchRL's ``SerialEnv`` / ``ParallelEnv``, each with the
belief features a learner reads, stepped by the greedy planner: the way to spread simulation
over processes when one batched env per process is not enough.

    python examples/parallel_env.py                          # 2 workers x 32 envs, 100 steps
    python examples/parallel_env.py --workers 2 --envs 2 --steps 5   # a smoke run (what the tests do)

Each worker builds its own env from a function (``make_env``): a ``RadiolocationEnv`` of ``--envs``
environments with its own seed, under ``BeliefMeanCovariance`` (``"belief_features"``: the belief
mean, spread and offset in the seeker's frame) and the particle state the planner reads
(``emit_state=True``). ``SerialEnv`` runs the workers one after the other in this process (the
same numbers, for debugging); ``ParallelEnv`` runs each in its own process. The batch is
``[workers, envs]``. ``import torchrl`` switches multiprocessing to ``spawn``: keep the main guard.
"""

from __future__ import annotations

import argparse
import functools
import time

import torch


def make_env(seed: int, envs: int):
    """One worker's env: ``envs`` batched environments with the belief features."""
    from torchrl.envs import TransformedEnv

    from bearingrl import EnvConfig, RadiolocationEnv
    from bearingrl.envs.features import BeliefMeanCovariance

    torch.set_num_threads(1)
    config = EnvConfig(backend="fused")
    base = RadiolocationEnv(config, batch_size=[envs], seed=seed, emit_state=True)
    return TransformedEnv(base, BeliefMeanCovariance(config))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="worker envs (default: %(default)s)")
    parser.add_argument("--envs", type=int, default=32, help="batched environments per worker (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=100, help="steps (default: %(default)s, one episode)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from torchrl.envs import ParallelEnv, SerialEnv

    from bearingrl import EnvConfig
    from bearingrl.policies import GreedyPolicy

    factories = [functools.partial(make_env, seed, args.envs) for seed in range(args.workers)]
    for name, cls in (("SerialEnv", SerialEnv), ("ParallelEnv", ParallelEnv)):
        env = cls(args.workers, factories)
        planner = GreedyPolicy(EnvConfig(backend="fused"), seed=0)  # the particle state of any batch shape
        start = time.perf_counter()
        with torch.no_grad():
            rollout = env.rollout(args.steps, planner, break_when_any_done=False)
        seconds = time.perf_counter() - start
        env.close()
        error = rollout["next", "info", "tracking_error"]
        features = rollout["belief_features"]
        frames = error.numel()
        print(
            f"{name}: batch {list(rollout.batch_size[:-1])}, belief_features {list(features.shape[-1:])}, "
            f"mean tracking error at the last step {error[..., -1, :].mean():.2f} m, "
            f"{frames / seconds:.0f} env-steps/s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
