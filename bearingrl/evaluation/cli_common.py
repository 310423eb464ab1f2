"""Command-line options shared by ``bearingrl evaluate``, ``compare`` and ``render``."""

from __future__ import annotations

import argparse
import shlex
import sys

from bearingrl.config import parse_overrides
from bearingrl.evaluation.eval_set import EvalSet, load_eval_set


def add_eval_set_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("evaluation set")
    g.add_argument(
        "--eval-set",
        default="v1",
        help="packaged set name (bearingrl/data/eval_set_NAME.yaml) or a YAML path (default: v1)",
    )
    g.add_argument("--episodes", type=int, default=None, help="number of episodes (default: the set's, 100 for v1)")
    g.add_argument("--seed", type=int, default=None, help="base seed of the episodes (default: the set's)")
    g.add_argument(
        "--chunk-size", type=int, default=None, help="episodes per batched env (default: the set's, 50 for v1)"
    )
    g.add_argument(
        "--set",
        dest="env_overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change an EnvConfig field of the scenario, e.g. --set sigma_deg=3 (repeatable)",
    )
    add_threads_argument(parser)


def add_threads_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (default: 1; fastest on small shared CPUs)"
    )


def eval_set_from_args(args: argparse.Namespace) -> EvalSet:
    overrides = parse_overrides(args.env_overrides)
    base = load_eval_set(args.eval_set, overrides)
    return base.with_overrides(episodes=args.episodes, seed=args.seed, chunk_size=args.chunk_size)


def command_line() -> str:
    """The command as typed (for the record in result files)."""
    return "bearingrl " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def set_threads(n: int) -> None:
    import torch

    torch.set_num_threads(max(1, int(n)))
