"""``bearingrl compare``: evaluate several policies on the same episodes; write tables and figures.

Example: ``bearingrl compare --policies random,greedy --episodes 100 --out results/``.
``--eval-set suite`` runs every scenario of the suite (v1, noisy, fast, front_back) into
``--out/<scenario>/`` and writes ``--out/summary.md`` and ``summary.csv`` (one row per policy
and scenario); each set keeps its own seed (no ``--seed``), ``--episodes`` and ``--set`` apply to all.
``--eval-set suite-v2`` runs the high-power test sets (2,000 episodes in each of four worlds,
fused backend, paired tests with Holm-corrected markers; score a policy on them once, after its
choices are frozen), ``suite-v2-val`` the validation sets (1,000 episodes a world) for every
choice made while developing, ``suite-v2b`` and ``suite-v2c`` a second and a third front_back
test set (each its own seed) for policies chosen after the earlier ones had been looked at. A
killed v2 run resumes: the same command continues from the finished chunks
(``--out/<scenario>/chunks``) and writes the same tables.
Policies are specs: ``random``, ``greedy``, ``greedy:K=16`` (planner parameters after colons),
``pretrained:sac_entropy_shield_avg5`` or a checkpoint path. Every argument, policy and the output folder are
checked first (exit status 2 with one line naming the flag); a report already in ``--out``
is replaced (its tables, figures and ``policies/*.json``; other files stay). Exit status 1 if
a policy failed while running (the others' results are written).
"""

from __future__ import annotations

import argparse
import errno
import sys
from pathlib import Path
from typing import Any

from bearingrl.cli.common import (
    UsageError,
    add_eval_set_arguments,
    add_latency_batches_argument,
    check_beliefs_fit,
    check_records_fit,
    command_line,
    describe,
    eval_set_from_args,
    policies_from_args,
    positive_int,
    set_threads,
    writable_folder,
)

# bearingrl.evaluation.suite.SUITES' names, without importing torch for --help
SUITE_NAMES = ("suite", "suite-v2", "suite-v2-val", "suite-v2b", "suite-v2c", "suite-v2-hw", "suite-v2-hw-val")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bearingrl.evaluation.spec_modifiers import modifiers_help
    from bearingrl.policies import describe_planners

    parser.description = describe(__doc__)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "planner specs name[:key=value...], parameters, defaults:\n" + describe_planners() + modifiers_help()
    )
    parser.add_argument(
        "--policies", default="random,greedy", help="comma-separated policy specs (default: random,greedy)"
    )
    parser.add_argument("--out", default="results", help="output folder (default: results)")
    parser.add_argument(
        "--reference",
        metavar="SPEC",
        default=None,
        help="the policy of --policies the paired differences are taken against (default: greedy if listed, "
        "else the first)",
    )
    add_eval_set_arguments(parser)
    add_latency_batches_argument(parser)
    parser.add_argument(
        "--worlds",
        default=None,
        help="with a suite: only these of its worlds, comma-separated (e.g. front_back; default: all)",
    )
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="worker processes for the episodes of a set with independent chunks (suite v2, its validation "
        "and later test sets): each runs whole chunks with --threads torch threads and stores them; the "
        "tables equal a one-process run's (default: 1)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="run those chunks as tasks of the Ray cluster at this address (ray://host:10001, host:6379 or "
        "auto), --threads CPUs each; the calling process stores what they return, so the tables equal a "
        "one-process run's (default: no cluster)",
    )
    parser.add_argument(
        "--group",
        action="append",
        default=None,
        metavar="LABEL=PATTERN",
        help="a seed group: one recipe's networks, one per training seed, e.g. "
        "'sac=runs/sac_s{0..4}/policy_avg5.pt' (brace ranges {A..B} and lists {x,y} expand; quote it); its "
        "members join --policies and the report adds the algorithm-level result: the mean over seeds with "
        "its across-seed interval, every seed's row, the IQM, the probability of improvement and performance "
        "profiles (repeatable)",
    )
    parser.add_argument("--no-figures", action="store_true", help="write tables only")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


WRITE_LIMIT_ERRORS = (errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", -1))  # out of room to write


def run(args: argparse.Namespace) -> int:
    from bearingrl.files import FolderBusyError
    from bearingrl.processes import Terminated, terminate_raises

    try:
        with terminate_raises():  # SIGTERM stops the --workers processes first; finished chunks stay
            return _run(args)
    except FolderBusyError as err:  # another compare writes into --out
        raise UsageError("--out", str(err)) from None
    except Terminated:
        print("bearingrl compare: stopped by SIGTERM; the same command continues from the finished chunks",
              file=sys.stderr)  # fmt: skip
        return 143
    except OSError as err:
        if err.errno not in WRITE_LIMIT_ERRORS:
            raise
        what = err.strerror or str(err)
        if err.errno != errno.ENOSPC and "file-size limit" not in what:  # a write not through files.atomic_write
            where = f" {err.filename}" if err.filename else ""
            what = f"cannot write{where}: {what} (a file-size limit or disk quota)"
        print(f"bearingrl compare: {what}; the finished chunks are kept: the same command writes "
              "the report without running them again once there is room", file=sys.stderr)  # fmt: skip
        return 1


def _run(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    if args.eval_set in SUITE_NAMES:
        return run_suite_command(args)
    if args.worlds is not None:
        raise UsageError("--worlds", f"needs a suite as --eval-set ({', '.join(SUITE_NAMES)}), got {args.eval_set!r}")
    from bearingrl.evaluation.compare import run_comparison

    # Every argument and the output folder are checked before the first episode runs.
    eval_set = eval_set_from_args(args)
    _check_workers(args.workers, [eval_set], args.address)
    groups = _groups_from_args(args)
    policies = policies_from_args(args.policies, "--policies", eval_set.env)
    out = _reference_checked_out_folder([p.label for p in policies], args)
    comparison = run_comparison(policies, eval_set, out, groups=groups, **_report_options(args))
    print(f"table: {comparison.files.get('table.md')}  (CSV: {comparison.files.get('table.csv')})")
    figures = [str(p) for name, p in comparison.files.items() if name.endswith(".png")]
    if figures:
        print("figures: " + ", ".join(figures))
    return _exit_status(comparison.failures, "policy(ies)")


def run_suite_command(args: argparse.Namespace) -> int:
    """``compare --eval-set suite``: every policy on every scenario of the suite; exit status 1
    if a policy failed on some scenario (its summary row says why), 2 for a spec that runs on none."""
    from bearingrl.config import parse_overrides
    from bearingrl.evaluation.suite import SUITES, load_suite, run_suite, unusable_specs

    names = SUITES[args.eval_set]
    if args.seed is not None:
        raise UsageError(
            "--seed", f"each set of the suite ({', '.join(names)}) has its own seed; give one set with --eval-set"
        )
    try:
        eval_sets = load_suite(
            parse_overrides(args.env_overrides), args.eval_set, episodes=args.episodes, chunk_size=args.chunk_size
        )
    except ValueError as err:
        raise UsageError("--set", str(err)) from None
    eval_sets = _only_worlds(eval_sets, args.worlds)
    _check_workers(args.workers, eval_sets, args.address)
    check_records_fit(eval_sets)
    check_beliefs_fit(eval_sets)
    groups = _groups_from_args(args)
    specs = [part.strip() for part in args.policies.split(",") if part.strip()]
    try:
        bad = unusable_specs(specs, eval_sets)
    except ValueError as err:
        raise UsageError("--policies", str(err)) from None
    if bad:
        raise UsageError("--policies", next(iter(bad.values())))
    args._scenario_folders = [s.name for s in eval_sets]
    out = _reference_checked_out_folder(specs, args)
    suite = run_suite(specs, eval_sets, out, groups=groups, **_report_options(args))
    print(f"summary: {suite.files['summary.md']}  (CSV: {suite.files['summary.csv']})")
    print("tables: " + ", ".join(str(out / s.name / "table.md") for s in eval_sets))
    return _exit_status(suite.failures, "policy x scenario row(s)")


def _groups_from_args(args: argparse.Namespace) -> list:
    """The ``--group`` seed groups (``UsageError`` naming the flag for a malformed one); their
    members are appended to ``args.policies`` where not already listed."""
    from bearingrl.evaluation.seed_groups import parse_group

    groups = []
    for text in args.group or []:
        try:
            groups.append(parse_group(text))
        except ValueError as err:
            raise UsageError("--group", str(err)) from None
    labels = [g.label for g in groups]
    if len(set(labels)) != len(labels):
        raise UsageError("--group", f"two groups share a label: {labels}")
    listed = [part.strip() for part in args.policies.split(",") if part.strip()]
    for group in groups:
        listed += [m for m in group.members if m not in listed]
    args.policies = ",".join(listed)
    return groups


def _check_workers(workers: int, eval_sets: list, address: str | None = None) -> None:
    """``UsageError`` naming ``--workers`` (or ``--address``) when more than one worker, or a
    cluster, is asked for a set whose chunks depend on the chunks before them (v1's sets: one
    policy runs through every chunk)."""
    shared = [s.name for s in eval_sets if not s.chunk_policy_seeds]
    if address is not None and shared:
        raise UsageError(
            "--address", f"needs sets with independent chunks (chunk_policy_seeds: true); {', '.join(shared)} are not"
        )
    if workers > 1 and shared:
        raise UsageError(
            "--workers",
            f"needs sets with independent chunks (chunk_policy_seeds: true, as in suite-v2); {', '.join(shared)} "
            "run one policy through every chunk: use --workers 1",
        )


def _only_worlds(eval_sets: list, worlds: str | None) -> list:
    """The sets of ``eval_sets`` whose world is listed in ``worlds`` (a set's world is its
    name, or the part after ``v2_`` / ``v2val_`` / ``v2b_`` / ``v2c_``); all of them when ``worlds`` is None."""
    if worlds is None:
        return eval_sets
    from bearingrl.evaluation.eval_set import world_name

    wanted = [w.strip() for w in worlds.split(",") if w.strip()]
    by_world = {world_name(s.name): s for s in eval_sets}
    unknown = [w for w in wanted if w not in by_world]
    if unknown or not wanted:
        raise UsageError("--worlds", f"must name worlds of the suite {list(by_world)}, got {worlds!r}")
    return [by_world[w] for w in wanted]


def _reference_checked_out_folder(labels: list[str], args: argparse.Namespace) -> Path:
    """``--reference`` checked against the policies' ``labels``, then the ``--out`` folder
    created and proved writable; ``UsageError`` naming the flag otherwise."""
    from bearingrl.evaluation.report import reference_label

    try:
        reference_label(labels, args.reference)
    except ValueError as err:
        raise UsageError("--reference", str(err)) from None
    out = writable_folder(args.out, "--out")
    from bearingrl.evaluation.compare import ForeignFilesError, check_report_folder

    folders = [out] + [out / name for name in getattr(args, "_scenario_folders", [])]
    try:
        for folder in folders:
            check_report_folder(folder)
    except ForeignFilesError as err:
        raise UsageError("--out", str(err)) from None
    return out


def _report_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments ``run_comparison`` and ``run_suite`` both take from the command line."""
    return {
        "latency_batches": args.latency_batches,
        "figures": not args.no_figures,
        "progress": not args.no_progress,
        "command": command_line(args),
        "reference": args.reference,
        "workers": args.workers,
        "threads": args.threads,
        "address": args.address,
    }


def _exit_status(failures: list, what: str) -> int:
    """1 after listing the ``failures`` (``what`` says what failed), 0 when there are none."""
    if failures:
        print(f"{len(failures)} {what} failed:")
        for f in failures:
            print(f"  {f}")
        return 1
    return 0
