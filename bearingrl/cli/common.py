"""What several ``bearingrl`` sub-commands share, declared once.

The lazily loaded sub-command parser, the help description taken from a docstring, the
evaluation-set options (``--eval-set``, ``--episodes``, ``--seed``, ``--chunk-size``,
``--set``), ``--threads``, ``--latency-batches`` and the command line recorded in result files.
Nothing heavy is imported at module level: ``bearingrl --help`` imports this module.
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bearingrl.evaluation.eval_set import EvalSet


class LazyParser(argparse.ArgumentParser):
    """A sub-command parser whose options come from ``module.add_arguments(parser)``, called
    the first time the parser is used (parsed or asked for help), so that a command's module,
    and torch behind it, is imported only when that command runs."""

    def __init__(self, *args, module: str | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._arguments_from = module

    def _add_module_arguments(self) -> None:
        module, self._arguments_from = self._arguments_from, None
        if module is not None:
            importlib.import_module(module).add_arguments(self)

    def parse_known_args(self, args=None, namespace=None):
        self._add_module_arguments()
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:
        self._add_module_arguments()
        return super().format_usage()

    def format_help(self) -> str:
        self._add_module_arguments()
        return super().format_help()


def describe(doc: str | None) -> str:
    """The first line of a docstring as a ``--help`` description, without reST's double backticks."""
    lines = (doc or "").strip().splitlines()
    return lines[0].replace("``", "") if lines else ""


# ----------------------------------------------------------------------------- options


def positive_ints(text: str) -> list[int]:
    """``"1,64"`` -> ``[1, 64]``; ``""`` -> ``[]``. An ``argparse`` type: anything else is a usage error."""
    try:
        values = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}") from None
    if any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers (>= 1), got {text!r}")
    return values


def add_latency_batches_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--latency-batches",
        type=positive_ints,
        default=[1, 64],
        metavar="B,B",
        help="batch sizes for the decision-latency measurement; '' to skip (default: 1,64)",
    )


def add_set_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--set FIELD=VALUE`` (repeatable) -> ``args.env_overrides``, a list of strings."""
    parser.add_argument(
        "--set",
        dest="env_overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change an EnvConfig field of the scenario, e.g. --set sigma_deg=3 (repeatable)",
    )


def add_threads_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (default: 1; fastest on small shared CPUs)"
    )


def add_eval_set_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``evaluation set`` option group of ``evaluate`` and ``compare``, and ``--threads``."""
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
    add_set_argument(g)
    add_threads_argument(parser)


# ----------------------------------------------------------------------------- reading them


def scenario_from_args(args: argparse.Namespace) -> EvalSet:
    """The evaluation set named by ``--eval-set`` with the ``--set`` changes to its world."""
    from bearingrl.config import parse_overrides
    from bearingrl.evaluation.eval_set import load_eval_set

    return load_eval_set(args.eval_set, parse_overrides(args.env_overrides))


def eval_set_from_args(args: argparse.Namespace) -> EvalSet:
    """``scenario_from_args`` with ``--episodes``, ``--seed`` and ``--chunk-size`` applied."""
    base = scenario_from_args(args)
    return base.with_overrides(episodes=args.episodes, seed=args.seed, chunk_size=args.chunk_size)


def command_line(args: argparse.Namespace | None = None) -> str:
    """The command as typed (for the record in result files): the arguments ``bearingrl.cli.main``
    parsed, or ``sys.argv`` when there are none."""
    argv = getattr(args, "_argv", None)
    return "bearingrl " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))


def set_threads(n: int) -> None:
    import torch

    torch.set_num_threads(max(1, int(n)))
