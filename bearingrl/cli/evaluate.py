"""``bearingrl evaluate``: evaluate one policy on the fixed evaluation set; write JSON and CSV.

Example: ``bearingrl evaluate --policy greedy:K=4 --episodes 100 --out results/greedy``.
Writes ``<slug>.json`` (summary with 95% CIs, seeds, config, latency), ``episodes.csv``
(per-episode metrics) and ``table.csv`` / ``table.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bearingrl.cli.common import (
    UsageError,
    add_eval_set_arguments,
    add_latency_batches_argument,
    command_line,
    describe,
    eval_set_from_args,
    policies_from_args,
    set_threads,
    writable_folder,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument(
        "--policy", required=True, help="policy spec: random, greedy, greedy:K=16, or a checkpoint path"
    )
    parser.add_argument("--out", default=None, help="output folder (default: results/eval/<policy>)")
    add_eval_set_arguments(parser)
    add_latency_batches_argument(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from bearingrl.evaluation import report
    from bearingrl.evaluation.compare import (
        ForeignFilesError,
        check_report_folder,
        clear_report,
        evaluate_on_set,
        report_meta,
        write_manifest,
    )
    from bearingrl.evaluation.policy_spec import PolicyError

    eval_set = eval_set_from_args(args)
    (policy,) = policies_from_args(args.policy, "--policy", eval_set.env, single=True)
    out = writable_folder(args.out or Path("results") / "eval" / policy.slug, "--out")
    try:
        check_report_folder(out)
    except ForeignFilesError as err:
        raise UsageError("--out", str(err)) from None
    batches = args.latency_batches
    try:
        result = evaluate_on_set(policy, eval_set, batches, record_episode=False, progress=not args.no_progress)
    except PolicyError as err:
        print(f"error: {err}")
        return 1
    meta = report_meta(eval_set, command_line(args))
    # a reused --out holds this run's report only: an earlier run's tables and result files go
    # (files the report did not write stay), as with `bearingrl compare`
    clear_report(out)
    for stale in out.glob("*.json"):
        if report.is_result_json(stale):
            stale.unlink()
    paths = [
        report.write_result_json(result, out / f"{result.slug}.json"),
        report.write_episodes_csv([result], out / "episodes.csv"),
        report.write_table_csv([result], out / "table.csv"),
        report.write_table_md([result], out / "table.md", meta, latency_batches=batches),
    ]
    write_manifest(out, {p.name: p for p in paths})
    print(report.markdown_table([result], batches))
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
