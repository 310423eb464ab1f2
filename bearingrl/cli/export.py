"""``bearingrl export``: write the policy of a training checkpoint as a small file.

The file holds the policy's weights, its training config and the frame count (not the
optimisers, targets, replay buffer or env state a checkpoint keeps for resuming);
``bearingrl compare --policies random,<file>`` and ``load_policy`` read it like a checkpoint.
``--average K`` writes the mean of the weights of the run's last K checkpoints instead
(weight averaging: it smooths the checkpoint-to-checkpoint noise of a final policy). It never
overwrites a training checkpoint (or its buffer), nor any existing file without ``--force``;
the file is written atomically. ``--shield threshold=0.01,d=18`` changes the safety shield the
policy is evaluated with (its weights unchanged; the shield's mode stays the training one).
"""

from __future__ import annotations

import argparse

from bearingrl.cli.common import UsageError, describe, writable_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument(
        "checkpoint", help="a ckpt_*.pt file, a run directory (its latest checkpoint), or pretrained:<name>"
    )
    parser.add_argument("out", help="where to write the policy (e.g. policies/dqn.pt); never a training checkpoint")
    parser.add_argument("--force", action="store_true", help="replace an existing file at OUT")
    parser.add_argument(
        "--average",
        type=int,
        default=1,
        metavar="K",
        help="average the weights of the run's last K checkpoints up to CHECKPOINT (1: that one alone)",
    )
    parser.add_argument(
        "--shield",
        default=None,
        metavar="threshold=X,d=Y",
        help="evaluate the policy with this shield (threshold: largest predicted collision mass in [0, 1); "
        "d: the shield's safe distance in m); either key may be left out",
    )


def parse_shield(text: str | None) -> dict:
    """``"threshold=0.01,d=18"`` -> ``{"threshold": 0.01, "distance_m": 18}`` (the ``+shield``
    spec suffix's parser, ``evaluation.spec_modifiers.shield_params``; ``UsageError`` naming --shield)."""
    if text is None:
        return {}
    from bearingrl.evaluation.spec_modifiers import shield_params

    try:
        out = shield_params(text.split(","), "")
    except ValueError as err:
        raise UsageError("--shield", str(err).strip()) from None
    if not out:
        raise UsageError("--shield", "give threshold=X and/or d=Y")
    return out


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bearingrl.training.policy_io import (
        check_export_target,
        export_loadable_policy,
        last_checkpoints,
        pretrained_path,
    )

    source = args.checkpoint
    shield = parse_shield(args.shield)
    if args.average < 1:
        raise UsageError("--average", f"must be an integer >= 1, got {args.average}")
    if source.startswith("pretrained:"):
        if args.average != 1:
            raise UsageError("--average", "needs a run's checkpoints; a pretrained policy has none")
        try:
            source = str(pretrained_path(source[len("pretrained:") :]))
        except ValueError as err:
            raise UsageError("checkpoint", str(err)) from None
    # The output is checked before the checkpoint is read: no work is done for a path we cannot write.
    try:
        out = check_export_target(source, args.out, args.force)
    except ValueError as err:
        raise UsageError("out", str(err)) from None
    if args.average > 1:
        try:
            last_checkpoints(source, args.average)  # enough checkpoints, before anything is written
        except (FileNotFoundError, ValueError) as err:
            raise UsageError("--average", str(err)) from None
    if shield:
        from bearingrl.training.policy_io import with_shield

        try:
            with_shield({}, shield)  # the values' ranges, before the checkpoint is read
        except (TypeError, ValueError) as err:
            raise UsageError("--shield", str(err)) from None
    writable_file(out, "out")
    try:  # the file counts once its policy rebuilds
        loaded = export_loadable_policy(source, out, force=args.force, average=args.average, shield=shield)
    except (FileNotFoundError, ValueError) as err:
        raise UsageError("checkpoint", str(err)) from None
    size_kb = Path(out).stat().st_size / 1024
    print(f"wrote {out} ({size_kb:.0f} kB): {loaded.name}, {loaded.frames} frames, {loaded.config.algorithm}")
    return 0
