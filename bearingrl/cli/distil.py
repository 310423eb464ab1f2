"""``bearingrl distil``: train a network to choose what a planner chooses (DAgger).

The student is the categorical actor of a discrete SAC config (``--config``, default
``sac_entropy_shield_front_back``: its world, features, shield and network shapes); the
teacher a planner spec (default ``mcts:iterations=20:depth=9``). Each round runs
``--num-envs`` episodes of the config's world: the teacher labels every state, and, after the
first ``--teacher-rounds``, the student's own actions choose where the episodes go; the student
is then fitted to all labels so far. The run folder (``RUN_DIR/NAME``) gets ``policy.pt`` (an
exported policy: ``bearingrl compare --policies runs/NAME/policy.pt``), ``rounds.csv`` (one
row per round) and ``distil_state.pt``, all rewritten atomically after every round; a killed
run continues with ``--resume`` from its last finished round, with the same numbers.
Example: ``bearingrl distil --name fb_student --rounds 8`` (about 2 min per round on one CPU core
with the default teacher).
"""

from __future__ import annotations

import argparse
import sys

from bearingrl.cli.common import UsageError, describe, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bearingrl.distil import DistilConfig

    d = DistilConfig()
    parser.description = describe(__doc__)
    parser.add_argument(
        "--config",
        nargs="+",
        default=["sac_entropy_shield_front_back"],
        metavar=("CONFIG", "key=value"),
        help="the student's discrete SAC config (a shipped name or a YAML path), then optional overrides "
        "(default: sac_entropy_shield_front_back)",
    )
    parser.add_argument("--teacher", default=d.teacher, help=f"the planner spec to imitate (default: {d.teacher})")
    parser.add_argument("--rounds", type=positive_int, default=d.rounds, help=f"DAgger rounds (default: {d.rounds})")
    parser.add_argument(
        "--num-envs", type=positive_int, default=d.num_envs, help=f"episodes per round (default: {d.num_envs})"
    )
    parser.add_argument(
        "--teacher-rounds",
        type=int,
        default=d.teacher_rounds,
        help=f"first rounds driven by the teacher alone (default: {d.teacher_rounds})",
    )
    parser.add_argument(
        "--beta",
        type=float,
        default=d.beta,
        help=f"in the k-th student round a step follows the teacher with probability beta**k (default: {d.beta})",
    )
    parser.add_argument("--epochs", type=positive_int, default=d.epochs, help=f"passes per fit (default: {d.epochs})")
    parser.add_argument("--batch-size", type=positive_int, default=d.batch_size, help="mini-batch size")
    parser.add_argument("--lr", type=float, default=d.lr, help=f"Adam's learning rate (default: {d.lr})")
    parser.add_argument("--seed", type=int, default=d.seed, help="seed of the episodes, the teacher and the fits")
    parser.add_argument("--init", default=None, help="start the student from this policy (a file or pretrained:NAME)")
    parser.add_argument("--name", required=True, help="the run folder's name (RUN_DIR/NAME)")
    parser.add_argument("--run-dir", default="runs", help="where run folders go (default: runs)")
    parser.add_argument("--resume", action="store_true", help="continue the run NAME from its last finished round")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bearingrl.cli.common import set_threads, writable_folder
    from bearingrl.distil import DistilConfig, Distiller
    from bearingrl.training.config import load_train_config

    try:
        settings = DistilConfig(
            teacher=args.teacher,
            rounds=args.rounds,
            num_envs=args.num_envs,
            teacher_rounds=args.teacher_rounds,
            beta=args.beta,
            epochs=args.epochs,
            batch_size=args.batch_size,
            lr=args.lr,
            seed=args.seed,
            init=args.init,
        )
    except ValueError as err:
        flag = "--" + str(err).split(".", 1)[1].split(" ", 1)[0].replace("_", "-")
        raise UsageError(flag, str(err)) from None
    try:
        cfg = load_train_config("sac", args.config[0], args.config[1:])
    except (ValueError, FileNotFoundError) as err:
        raise UsageError("--config", str(err)) from None
    from bearingrl.training.config import RUN_NAME_RULE, is_run_name

    if not is_run_name(args.name):
        raise UsageError("--name", f"must be {RUN_NAME_RULE.removeprefix('null or ')}, got {args.name!r}")
    writable_folder(Path(args.run_dir), "--run-dir")
    set_threads(cfg.threads)
    try:
        distiller = Distiller(cfg, settings, Path(args.run_dir) / args.name, resume=args.resume)
    except ValueError as err:
        print(f"bearingrl distil: {err}", file=sys.stderr)
        return 2
    from bearingrl.files import FolderBusyError

    try:
        policy = distiller.run(log=lambda line: print(line, flush=True))
    except (ValueError, FolderBusyError) as err:  # another distillation writes there
        print(f"bearingrl distil: {err}", file=sys.stderr)
        return 2
    print(f"wrote {policy} (rounds: {distiller.run_dir / 'rounds.csv'})")
    return 0
