"""``bearingrl sweep-report NAME [--out runs/sweeps]``: table (Markdown + CSV) and figures of a sweep.

One row per setting, mean and 95% CI across seeds; failed and unfinished trials are named.
Exit status 1 when some trial failed (the table holds the others).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bearingrl.cli.common import describe
from bearingrl.cli.sweep import DEFAULT_OUT


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument("name", help="the sweep's name (its folder under --out) or the path of a sweep folder")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"folder of sweeps (default: {DEFAULT_OUT})")
    parser.add_argument("--report-dir", default=None, help="where to write the report (default: <sweep>/report)")
    parser.add_argument("--no-figures", action="store_true", help="write the tables only")


def sweep_folder(name: str, out: str) -> Path:
    path = Path(name)
    if (path / "sweep.json").is_file():
        return path
    return Path(out) / name


def run(args: argparse.Namespace) -> int:
    from bearingrl.cli.common import command_line
    from bearingrl.sweep.report import write_sweep_report

    folder = sweep_folder(args.name, args.out)
    try:
        results, files = write_sweep_report(
            folder, args.report_dir, figures=not args.no_figures, command=command_line(args)
        )
    except (FileNotFoundError, ValueError) as err:
        print(f"bearingrl sweep-report: {err}", file=sys.stderr)
        return 2
    finished = sum(len(r.trials) for r in results.rows)
    print(f"sweep {results.name}: {len(results.rows)} settings, {finished} finished trials")
    print(f"table: {files['table.md']}  (CSV: {files['table.csv']})")
    figures = [str(p) for n, p in files.items() if n.endswith(".png")]
    if figures:
        print("figures: " + ", ".join(figures))
    for name, error in results.failed.items():
        print(f"  failed: {name}: {error}")
    for name in results.unfinished:
        print(f"  unfinished: {name}")
    return 1 if results.failed else 0
