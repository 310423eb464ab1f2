"""Planner latency: milliseconds per decision at ``B = 1`` and per env at ``B = 64``.

Each cell times one call of a planner (any policy spec the evaluator accepts, e.g.
``greedy:K=4`` or ``mcts:iterations=25:depth=3``) on the TensorDict of a ``B``-env
``RadiolocationEnv(emit_state=True)`` a few random steps into an episode (so the belief is no
longer the prior); a shielded spec (``<spec>+shield``) includes the shield's check of the
action. A cell is the median over ``reps`` calls after ``warmup`` calls, with the min-max range
next to it and a ``*`` where that range exceeds half the median (``bearingrl.bench.timing``);
on a shared machine absolute times move with the load, so compare rows of one run only.
"""

from __future__ import annotations

import argparse
from datetime import UTC, datetime

import torch

from bearingrl.bench.timing import Timing, measure, spread_note, write_table

DEFAULT_SPECS = (
    "greedy:K=1,greedy:K=4,greedy:K=16,mcts:iterations=10:depth=3,mcts:iterations=25:depth=3,mcts:iterations=50:depth=3"
)


def _ints(text: str) -> list[int]:
    return [int(x) for x in str(text).split(",") if x.strip()]


def time_planner(spec: str, batch: int, reps: int, warmup: int, seed: int = 0) -> Timing:
    """Seconds per call of the planner ``spec`` on a ``batch``-env TensorDict (v1 world), one
    sample per call (``reps`` calls after ``warmup``; each on a fresh clone of the TensorDict)."""
    from bearingrl.config import EnvConfig
    from bearingrl.envs import RadiolocationEnv
    from bearingrl.evaluation.policy_spec import prepare_policy

    if not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    cfg = EnvConfig()
    prepared = prepare_policy(spec, cfg)
    module = prepared.make_module(seed)
    env = RadiolocationEnv(prepared.env_config, batch_size=[batch], seed=seed, emit_state=True)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set("action", torch.randint(0, cfg.n_actions, (batch,), generator=gen)))["next"]
    # A shielded planner spec ("greedy:K=4+shield") is timed with the shield's action check.
    shield = prepared.make_transform() if prepared.make_transform is not None else None

    def decide(call_td) -> None:
        module(call_td)
        if shield is not None:
            shield.inv(call_td)

    with torch.no_grad():
        return measure({spec: decide}, reps, inner=1, warmup=warmup, setup=td.clone)[spec]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--policies", default=DEFAULT_SPECS, help=f"comma-separated planner specs (default: {DEFAULT_SPECS})"
    )
    parser.add_argument("--batch", type=_ints, default=[1, 64], help="comma-separated B (default: 1,64)")
    parser.add_argument("--reps", type=int, default=5, help="timed calls per cell, median (default: 5)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed calls per cell first (default: 1)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    parser.add_argument("--out", default=None, help="also write the Markdown table to this file (default: print only)")


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(max(1, args.threads))
    specs = [s.strip() for s in args.policies.split(",") if s.strip()]
    head = "| planner | " + " | ".join(f"B = {b}: ms/decision | B = {b}: ms per env" for b in args.batch) + " |"
    lines = [
        f"planner latency, {datetime.now(UTC):%Y-%m-%d %H:%M} UTC, torch {torch.__version__}, "
        f"{args.threads} thread(s), median (min-max) of {args.reps} after {args.warmup} warm-up",
        "",
        head,
        "|---|" + "---|---|" * len(args.batch),
    ]
    print("\n".join(lines), flush=True)
    for spec in specs:
        cells = []
        for b in args.batch:
            timing = time_planner(spec, b, args.reps, args.warmup)
            cells += [timing.cell(digits=1), timing.cell(scale=1e3 / b, digits=2)]
        row = f"| `{spec}` | " + " | ".join(cells) + " |"
        lines.append(row)
        print(row, flush=True)
    lines += ["", spread_note()]
    print("\n" + spread_note(), flush=True)
    write_table("\n".join(lines), args.out)
    return 0
