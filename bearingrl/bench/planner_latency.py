"""Planner latency: milliseconds per decision at ``B = 1`` and per env at ``B = 64``.

Each cell times one call of a policy (any spec the evaluator accepts, e.g. ``greedy:K=4``,
``mcts:iterations=25:depth=3`` or a tree with a learned prior,
``mcts:iterations=20:depth=9+prior:pretrained:sac_entropy_shield_front_back_avg5``) on the
TensorDict of a ``B``-env evaluation env of the world of ``--eval-set`` (the v1 world unless
named), built as the evaluator builds it (the policy's feature transforms over a
``RadiolocationEnv`` that emits the state a planner reads), a few random steps into an episode
(so the belief is no longer the prior). A policy with an action transform (``<spec>+shield``, or
a learner trained with the shield) is timed with its check of the action. A cell is the median
over ``reps`` calls after ``warmup`` calls, with the min-max range next to it and a ``*`` where
that range exceeds half the median (``bearingrl.bench.timing``); on a shared machine absolute
times move with the load, so compare rows of one run only.
"""

from __future__ import annotations

import argparse

import torch

from bearingrl.bench.timing import Timing, measure, spread_note, stamp, write_table
from bearingrl.cli.common import nonnegative_int, positive_int

DEFAULT_SPECS = (
    "greedy:K=1,greedy:K=4,greedy:K=16,mcts:iterations=10:depth=3,mcts:iterations=25:depth=3,mcts:iterations=50:depth=3"
)


def _ints(text: str) -> list[int]:
    return [int(x) for x in str(text).split(",") if x.strip()]


def time_planner(spec, batch: int, reps: int, warmup: int, seed: int = 0, env_config=None) -> Timing:
    """Seconds per call of the policy ``spec`` (a spec string or a ``PreparedPolicy``) on a
    ``batch``-env TensorDict of the world ``env_config`` (default: the v1 world), one sample per
    call (``reps`` calls after ``warmup``; each on a fresh clone of the TensorDict)."""
    from bearingrl.config import EnvConfig
    from bearingrl.evaluation.evaluator import make_eval_env
    from bearingrl.evaluation.policy_spec import prepare_policy

    if not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    prepared = prepare_policy(spec, env_config if env_config is not None else EnvConfig())  # as is if prepared
    module = prepared.make_module(seed)
    env, _ = make_eval_env(prepared, batch, seed)
    n_actions = prepared.env_config.n_actions
    gen = torch.Generator().manual_seed(seed)

    def random_action() -> torch.Tensor:  # a few random steps first, so the belief is not the prior
        if prepared.env_config.action_space == "continuous":
            return torch.rand((batch, 2), generator=gen) * 2 - 1
        return torch.randint(0, n_actions, (batch,), generator=gen)

    with torch.no_grad():
        td = env.reset()
        for _ in range(5):
            td = env.step(td.set("action", random_action()))["next"]
        # The policy's action transforms (a shield's check) run as the env runs them before a step.
        transform = getattr(env, "transform", None)

        def decide(call_td) -> None:
            out = module(call_td)
            if transform is not None:
                transform.inv(call_td if out is None else out)

        return measure({prepared.label: decide}, reps, inner=1, warmup=warmup, setup=td.clone)[prepared.label]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--policies", default=DEFAULT_SPECS, help=f"comma-separated planner specs (default: {DEFAULT_SPECS})"
    )
    parser.add_argument("--batch", type=_ints, default=[1, 64], help="comma-separated B (default: 1,64)")
    parser.add_argument("--reps", type=positive_int, default=5, help="timed calls per cell, median (default: 5)")
    parser.add_argument("--warmup", type=nonnegative_int, default=1, help="untimed calls per cell first (default: 1)")
    parser.add_argument(
        "--eval-set",
        default="v1",
        help="the world the policies decide in: a packaged evaluation set's name (v1, noisy, fast, front_back, "
        "v2val_front_back, ...) or a YAML path (default: v1)",
    )
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")
    parser.add_argument("--out", default=None, help="also write the Markdown table to this file (default: print only)")


def run(args: argparse.Namespace) -> int:
    from bearingrl.cli.common import UsageError, policies_from_args
    from bearingrl.evaluation.eval_set import load_eval_set

    torch.set_num_threads(max(1, args.threads))
    if not args.batch or min(args.batch) < 1:
        raise UsageError("--batch", f"needs batch sizes >= 1, got {args.batch}")
    try:
        world = load_eval_set(args.eval_set).env
    except (ValueError, OSError) as err:
        raise UsageError("--eval-set", str(err)) from None
    prepared = policies_from_args(args.policies, "--policies", world)  # every spec, before any timing
    head = "| planner | " + " | ".join(f"B = {b}: ms/decision | B = {b}: ms per env" for b in args.batch) + " |"
    from bearingrl.bench.env_throughput import machine_line

    lines = [
        stamp(args, "planner latency") + f", {args.threads} thread(s), world of eval set "
        f"{args.eval_set!r} ({world.backend} backend), median (min-max) of {args.reps} after {args.warmup} warm-up",
        f"machine: {machine_line(args.threads)}",
        "",
        head,
        "|---|" + "---|---|" * len(args.batch),
    ]
    print("\n".join(lines), flush=True)
    for policy in prepared:
        cells = []
        for b in args.batch:
            timing = time_planner(policy, b, args.reps, args.warmup)
            cells += [timing.cell(digits=1), timing.cell(scale=1e3 / b, digits=2)]
        row = f"| `{policy.label}` | " + " | ".join(cells) + " |"
        lines.append(row)
        print(row, flush=True)
    lines += ["", spread_note()]
    print("\n" + spread_note(), flush=True)
    write_table("\n".join(lines), args.out)
    return 0
