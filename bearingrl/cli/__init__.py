"""The ``bearingrl`` console script: ``train | evaluate | compare | render | export | distil | ...``.

One module per sub-command in this package (``bearingrl.cli.train``, ``.evaluate``, ...); each
exposes ``add_arguments(parser)`` and ``run(args) -> int``. A module is imported only when its
command is used (or for its ``--help``), so ``bearingrl --help`` and ``bearingrl bench --help``
stay quick. Options shared by several commands are declared once, in ``bearingrl.cli.common``.
"""

from __future__ import annotations

import argparse
import sys

from bearingrl.cli.common import LazyParser, UsageError, describe

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("bearingrl.cli.train", "train a DQN, DDPG, TD3 or SAC agent from a YAML config"),
    "evaluate": ("bearingrl.cli.evaluate", "evaluate one policy on the fixed evaluation set"),
    "compare": ("bearingrl.cli.compare", "evaluate several policies; write table and figures"),
    "render": ("bearingrl.cli.render", "render one episode of a policy as an animated GIF"),
    "export": ("bearingrl.cli.export", "write a training checkpoint's policy as a small file"),
    "distil": ("bearingrl.cli.distil", "train a network to choose what a planner chooses (DAgger)"),
    "expert-iteration": (
        "bearingrl.cli.expert_iteration",
        "the tree improves a policy-and-value network, the network guides the tree (BetaZero)",
    ),
    "bench": ("bearingrl.cli.bench", "throughput and latency benchmarks, printed as tables"),
    "sweep": ("bearingrl.cli.sweep", "grid or random search of training settings and seeds on Ray Tune"),
    "sweep-report": ("bearingrl.cli.sweep_report", "a sweep's table across seeds (Markdown + CSV) and figures"),
    "zoo": ("bearingrl.cli.zoo", "the shipped policies and their model cards"),
    "recipe": ("bearingrl.cli.recipe", "a shipped recipe end to end: every seed trained, chosen on validation, tested"),
    "tables": ("bearingrl.cli.tables", "regenerate the results tables of README and docs from result files"),
    "demo": ("bearingrl.cli.demo", "a short, self-explaining run for newcomers (what `make demo` runs)"),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``bearingrl`` parser; a sub-command's own options are added when it is parsed."""
    parser = LazyParser(prog="bearingrl", description=describe(__doc__))
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=LazyParser)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, module=module)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``bearingrl ARGV...`` (``sys.argv[1:]`` by default); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args._argv = argv  # the command line record of result files (see common.command_line)
    if args.version:
        from bearingrl import __version__

        print(__version__)
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    import importlib

    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except UsageError as err:  # found before any work: one line naming the flag
        print(f"bearingrl {args.command}: error: {err} (see bearingrl {args.command} --help)", file=sys.stderr)
        return 2
