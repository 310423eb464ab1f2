"""``bearingrl export``: write the policy of a training checkpoint as a small file.

The file holds the policy's weights, its training config and the frame count (not the
optimisers, targets, replay buffer or env state a checkpoint keeps for resuming);
``bearingrl compare --policies random,<file>`` and ``load_policy`` read it like a checkpoint.
"""

from __future__ import annotations

import argparse

from bearingrl.cli.common import describe


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument("checkpoint", help="a ckpt_*.pt file, or a run directory (its latest checkpoint)")
    parser.add_argument("out", help="where to write the policy (e.g. policies/dqn.pt)")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from bearingrl.training.policy_io import export_policy, load_policy

    try:
        out = export_policy(args.checkpoint, args.out)
        loaded = load_policy(out)  # proves the file is readable before we say so
    except (FileNotFoundError, ValueError) as err:
        print(f"bearingrl export: {err}", file=sys.stderr)
        return 2
    size_kb = Path(out).stat().st_size / 1024
    print(f"wrote {out} ({size_kb:.0f} kB): {loaded.name}, {loaded.frames} frames, {loaded.config.algorithm}")
    return 0
