"""``bearingrl tables``: regenerate the results tables of README.md and docs/results.md.

Each document holds blocks between ``<!-- tables:NAME:begin -->`` and ``<!-- tables:NAME:end -->``;
every block is rebuilt from a suite's result files (``summary.csv`` and ``paired_summary.csv``,
as ``bearingrl compare --eval-set suite-v2`` writes them). The shipped files are in
``bearingrl/data/results/<source>/``. ``--check`` writes nothing and exits 1 when a document is not what
its files give (the test suite runs it), so no number in the docs can drift from its file; it also
fails when a figure typed by hand in README.md, docs or the zoo cards differs from
docs/figures.lock (``--lock`` records them after review; ``evaluation.figures_lock``).

Example, after a new suite run: ``bearingrl tables --ship results/my-run=my-run`` copies its
summary files and each scenario's episodes (compressed, ``episodes.csv.gz``) into
bearingrl/data/results/my-run/, then regenerates the documents; every folder there is a source
by its own name (``my-run`` for its blocks; ``--source NAME=FOLDER`` names the sources instead).
A test recomputes every shipped folder's summary files from its episodes. ``--figures`` also
draws the figures made from the shipped folders (``evaluation.recipe_figure``: the recipes' seeds
and expert iteration's rounds).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bearingrl.cli.common import UsageError, describe

DEFAULT_DOCUMENTS = ("README.md", "docs/results.md", "docs/evaluation.md")
RESULTS_FOLDER = "bearingrl/data/results"  # every folder here is a source by its own name
LEDGER_FOLDER = "bearingrl/data/ledger"


def default_sources(root: Path) -> list[str]:
    """``NAME=FOLDER`` for the test-set ledgers (``ledger``) and every shipped result folder under
    ``root`` (named after the folder), so shipping a folder makes it a source: no list to edit."""
    results = Path(root) / RESULTS_FOLDER
    names = sorted(p.name for p in results.iterdir() if p.is_dir()) if results.is_dir() else []
    ledger = [f"ledger={LEDGER_FOLDER}"] if (Path(root) / LEDGER_FOLDER).is_dir() else []
    return [*ledger, *(f"{n}={RESULTS_FOLDER}/{n}" for n in names)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--root", default=".", help="the repository folder (default: .)")
    parser.add_argument(
        "--documents",
        nargs="+",
        default=None,
        help="documents to update, relative to --root (default: README.md, docs/results.md, "
        "docs/evaluation.md and every page of docs/experiments)",
    )
    parser.add_argument(
        "--source",
        action="append",
        default=None,
        metavar="NAME=FOLDER",
        help=f"a result folder by the name its blocks use (default: ledger={LEDGER_FOLDER} and every folder "
        f"of {RESULTS_FOLDER} by its name)",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit 1 if a document would change or a hand-typed figure differs from docs/figures.lock",
    )
    parser.add_argument(
        "--lock",
        action="store_true",
        help="after regenerating, lock the hand-typed figures of README.md, docs and the zoo cards as they are now "
        "(docs/figures.lock; review its diff)",
    )
    parser.add_argument(
        "--figures",
        action="store_true",
        help="also draw the figures of docs/figures made from the shipped folders (recipes_every_seed.png: every "
        "seed of each recipe against greedy; expert_iteration_rounds.png: expert iteration's curves) and the "
        "README's episode.png (one seeded greedy episode)",
    )
    parser.add_argument(
        "--ship",
        action="append",
        default=None,
        metavar="RUN=NAME",
        help="first copy the suite run folder RUN (its summaries and every scenario's episodes, compressed) to "
        "bearingrl/data/results/NAME under --root (repeatable)",
    )


def _ship(root: Path, items: list[str]) -> None:
    """``--ship RUN=NAME`` for each item (every item checked before any is copied)."""
    import re

    from bearingrl.evaluation.shipped import ship_result

    pairs = []
    for item in items:
        run_folder, sep, name = item.rpartition("=")
        if not sep or not run_folder or not re.fullmatch(r"[A-Za-z0-9_.\-]+", name) or name.startswith("."):
            raise UsageError("--ship", f"must look like RUN_FOLDER=NAME (NAME: letters, digits, _ . -), got {item!r}")
        if not (Path(run_folder) / "summary.csv").is_file():
            raise UsageError(
                "--ship", f"{run_folder} has no summary.csv (a `bearingrl compare --eval-set SUITE` folder)"
            )
        pairs.append((Path(run_folder), root / "bearingrl" / "data" / "results" / name))
    for run_folder, dest in pairs:
        try:
            written = ship_result(run_folder, dest)
        except ValueError as err:
            raise UsageError("--ship", str(err)) from None
        print(f"shipped {run_folder} to {dest} ({len(written)} files)")


def run(args: argparse.Namespace) -> int:
    from bearingrl.evaluation.tables import update

    root = Path(args.root)
    _ship(root, args.ship or [])
    sources = {}
    for item in args.source or default_sources(root):
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise UsageError("--source", f"must look like NAME=FOLDER, got {item!r}")
        path = root / folder
        if not path.is_dir():
            raise UsageError("--source", f"{path} is not a folder")
        sources[name] = path
    from bearingrl.evaluation.figures_lock import EXPERIMENTS

    names = args.documents or [
        *DEFAULT_DOCUMENTS,
        *sorted(p.relative_to(root).as_posix() for p in (root / EXPERIMENTS).glob("*.md")),
    ]
    documents = [root / d for d in names]
    missing = [str(d) for d in documents if not d.is_file()]
    if missing:
        raise UsageError("--documents", f"no such file: {', '.join(missing)}")
    try:
        changed = update(documents, sources, check=args.check)
    except ValueError as err:
        raise UsageError("--documents", str(err)) from None
    from bearingrl.evaluation.figures_lock import check_lock, write_lock

    locked = args.documents is None  # the lock covers the project's own documents
    if args.check:
        for doc in changed:
            print(f"{doc}: its tables differ from the result files (run `bearingrl tables`)")
        problems = check_lock(root) if locked else []
        for line in problems:
            print(line + " (check it against its result file, then `bearingrl tables --lock`)")
        return 1 if changed or problems else 0
    print("updated: " + (", ".join(map(str, changed)) if changed else "nothing (already up to date)"))
    if args.figures:
        from bearingrl.evaluation.recipe_figure import write_episode_figure, write_recipe_figure, write_rounds_figure

        try:
            print(f"drew {write_recipe_figure(root, RESULTS_FOLDER)}")
            print(f"drew {write_rounds_figure(root, RESULTS_FOLDER)}")
            print(f"drew {write_episode_figure(root)}")
        except ValueError as err:
            raise UsageError("--figures", str(err)) from None
    if args.lock:
        print(f"locked the hand-typed figures: {write_lock(root)}")
    return 0
