"""``bearingrl sweep --config SWEEP.yaml [--address auto --storage DIR] [--cpus-per-trial N]``: run or resume a sweep.

Every trial's config is validated before Ray starts; a sweep started again with the same name
resumes (finished trials are not rerun). Exit status: 0 when every trial finished, 1 when some
failed (named, and listed by ``bearingrl sweep-report``) or were interrupted, 2 for a bad sweep
file, 3 without Ray Tune.
"""

from __future__ import annotations

import argparse
import shlex
import sys

from bearingrl.cli.common import describe

DEFAULT_OUT = "runs/sweeps"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument("--config", required=True, metavar="SWEEP.yaml", help="the sweep file (see docs/sweeps.md)")
    parser.add_argument(
        "--out", default=DEFAULT_OUT, help=f"folder of sweeps; this one goes to OUT/<name> (default: {DEFAULT_OUT})"
    )
    parser.add_argument(
        "--address",
        default=None,
        help="join a running Ray cluster: 'auto' or 'ray://host:port' (default: start Ray on this machine's cores)",
    )
    parser.add_argument(
        "--storage",
        default=None,
        metavar="DIR_OR_URI",
        help="where Ray Tune keeps the experiment and the trials' run folders: on a cluster, a folder "
        "every node mounts or a URI such as s3://bucket/sweeps (default: OUT/<name>/tune, one machine)",
    )
    parser.add_argument(
        "--cpus-per-trial", type=float, default=None, help="CPUs reserved per trial (default: the sweep file's, 1)"
    )
    parser.add_argument(
        "--seeds",
        default=None,
        metavar="LIST",
        help="other seeds than the sweep file's: 0-4, or 0,1,2; the sweep then runs under its own name "
        "(default: <name>-seeds0-4; see --name)",
    )
    parser.add_argument("--name", default=None, help="the sweep's name (its folder under OUT) with --seeds")
    parser.add_argument("--check", action="store_true", help="validate every trial's config, list the trials, exit")
    parser.add_argument("--quiet", action="store_true", help="no Tune progress table")


def same_command(args: argparse.Namespace) -> str:
    """The ``bearingrl sweep`` command that continues this sweep: every option that names its
    folder, its storage or its trials, as given (quoted for a shell)."""
    parts = ["bearingrl", "sweep", "--config", args.config]
    for flag, value in (
        ("--out", args.out if args.out != DEFAULT_OUT else None),
        ("--seeds", args.seeds),
        ("--name", args.name),
        ("--address", args.address),
        ("--storage", args.storage),
        ("--cpus-per-trial", None if args.cpus_per_trial is None else f"{args.cpus_per_trial:g}"),
    ):
        if value is not None:
            parts += [flag, str(value)]
    return " ".join(shlex.quote(p) for p in parts)


def run(args: argparse.Namespace) -> int:
    from bearingrl.sweep.runner import MissingRay, import_tune, run_sweep, validate
    from bearingrl.sweep.spec import SweepError, load_sweep, parse_seeds, with_seeds
    from bearingrl.validation import is_number

    try:
        spec = load_sweep(args.config)
        if args.seeds is not None:
            spec = with_seeds(spec, parse_seeds(args.seeds), args.name)
        elif args.name is not None:
            raise SweepError("--name goes with --seeds (a sweep file's own seeds run under its own name)")
        if args.cpus_per_trial is not None and not (is_number(args.cpus_per_trial) and args.cpus_per_trial > 0):
            raise SweepError(f"--cpus-per-trial must be a finite number > 0, got {args.cpus_per_trial}")
        if args.check:
            from pathlib import Path

            validate(spec, Path(args.out) / spec.name / "trials")
            for trial in spec.trials():
                print(f"{trial.name}: {' '.join(trial.overrides[len(spec.overrides) :]) or '(base config)'}")
            print(f"{len(spec.trials())} trials; sweep file OK")
            return 0
        import_tune()
        outcome = run_sweep(
            spec,
            args.out,
            address=args.address,
            storage=args.storage,
            cpus_per_trial=args.cpus_per_trial,
            verbose=0 if args.quiet else 1,
        )
    except SweepError as err:
        print(f"bearingrl sweep: {err}", file=sys.stderr)
        return 2
    except MissingRay as err:
        print(f"bearingrl sweep: {err}", file=sys.stderr)
        return 3
    print(f"sweep {spec.name}: {len(outcome.finished)} finished, {len(outcome.failed)} failed in {outcome.sweep_dir}")
    for name, error in outcome.failed.items():
        print(f"  failed: {name}: {error}")
    for name in outcome.stopped:
        print(f"  not finished: {name}")
    if outcome.stopped and spec.asha is None:
        print(f"resume the unfinished trials with the same command: {same_command(args)}")
    print(f"report: bearingrl sweep-report {shlex.quote(spec.name)} --out {shlex.quote(str(args.out))}")
    return 1 if outcome.failed or (outcome.stopped and spec.asha is None) else 0
