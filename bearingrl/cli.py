"""The ``bearingrl`` console script: ``train | evaluate | compare | render | export | bench | sweep | demo``.

Each sub-command lives in the module that owns it; that module exposes
``add_arguments(parser)`` and ``run(args) -> int``. Modules are imported only when their
command is used (or for ``--help``), so ``bearingrl bench --help`` stays quick.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("bearingrl.training.cli", "train a DQN, DDPG or TD3 agent from a YAML config"),
    "evaluate": ("bearingrl.evaluation.cli_evaluate", "evaluate one policy on the fixed evaluation set"),
    "compare": ("bearingrl.evaluation.cli_compare", "evaluate several policies; write table and figures"),
    "render": ("bearingrl.evaluation.cli_render", "render one episode of a policy as an animated GIF"),
    "export": ("bearingrl.training.cli_export", "write a training checkpoint's policy as a small file"),
    "bench": ("bearingrl.bench.cli", "throughput and latency benchmarks, printed as tables"),
    "sweep": ("bearingrl.sweep.cli", "grid or random search of training settings and seeds on Ray Tune"),
    "sweep-report": ("bearingrl.sweep.cli_report", "a sweep's table across seeds (Markdown + CSV) and figures"),
    "demo": ("bearingrl.demo", "a short, self-explaining run for newcomers (what `make demo` runs)"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="bearingrl", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = argv[0] if argv else None
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == chosen:
            importlib.import_module(module).add_arguments(p)
    args = parser.parse_args(argv)
    if args.version:
        from bearingrl import __version__

        print(__version__)
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
