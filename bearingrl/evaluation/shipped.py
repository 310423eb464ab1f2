"""Result folders that ship their episodes, and the tables regenerated from them.

A claim in README.md or docs rests on a result folder under ``bearingrl/data/results/``. A folder
made by ``ship_result`` holds, beside the suite's ``summary.csv``, ``paired_summary.csv`` and (with
seed groups) ``seed_groups_summary.csv``, each scenario's per-episode values,
``<scenario>/episodes.csv.gz``: one row per policy and episode with the columns of
``SHIPPED_EPISODE_COLUMNS`` and, where the run wrote it, ``OPTIONAL_EPISODE_COLUMNS`` (6
significant digits, gzip with a fixed header time, so the same run ships the same bytes).
``regenerate`` recomputes the three summary files from those episodes alone; a test checks that
every shipped folder with episodes gives its files back (to the precision the episodes are stored
at) and the same markers, so anyone can recompute an interval, an IQM or a bootstrap of their own
from the repository.

Size budget (docs/evaluation.md): at most ``FOLDER_BUDGET_BYTES`` of episodes per folder.
"""

from __future__ import annotations

import csv
import gzip
import io
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from bearingrl.files import atomic_write_bytes

SHIPPED_EPISODE_COLUMNS = (
    "return_eq10",
    "tracking_error_burn_in_m",
    "near_collision_step_fraction",
    "any_near_collision",
    "lost_track",
)
# shipped where the run wrote it (folders scored before it existed lack it): the lost-track flag
# at any other threshold is ``tracking_error_last_min_m > threshold``
OPTIONAL_EPISODE_COLUMNS = (
    "tracking_error_last_min_m",
    "shield_replaced_step_fraction",
    "rmse_burn_in_m",
    "pcrb_rmse_burn_in_m",
)
BOOLEAN_COLUMNS = ("any_near_collision", "lost_track")
EPISODES_FILE = "episodes.csv.gz"
SUMMARY_FILES = ("summary.csv", "paired_summary.csv", "seed_groups_summary.csv", "summary.md")
FOLDER_BUDGET_BYTES = 3 * 1024 * 1024


def compress_episodes(csv_text: str) -> bytes:
    """``episodes.csv`` text (``bearingrl compare``'s) -> the shipped gzip bytes (only the
    ``SHIPPED_EPISODE_COLUMNS``; ``ValueError`` naming a missing column)."""
    reader = csv.DictReader(io.StringIO(csv_text))
    missing = [c for c in ("policy", "episode", *SHIPPED_EPISODE_COLUMNS) if c not in (reader.fieldnames or [])]
    if missing:
        raise ValueError(f"episodes.csv lacks the columns {missing}")
    columns = [*SHIPPED_EPISODE_COLUMNS, *(c for c in OPTIONAL_EPISODE_COLUMNS if c in reader.fieldnames)]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["policy", "episode", *columns])
    for row in reader:
        writer.writerow([row["policy"], row["episode"], *(row[c] for c in columns)])
    return gzip.compress(buf.getvalue().encode(), compresslevel=9, mtime=0)


def read_episodes(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """A shipped ``episodes.csv.gz`` (or a plain ``episodes.csv``) -> label -> metric -> ``[E]``
    (policies in file order; episodes in their index order)."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    columns: dict[str, dict[str, list]] = {}
    order: dict[str, list[int]] = {}
    with opener(path, "rt", newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        metrics = [c for c in (reader.fieldnames or []) if c not in ("policy", "episode")]
        for row in reader:
            label = row["policy"]
            cols = columns.setdefault(label, {m: [] for m in metrics})
            order.setdefault(label, []).append(int(row["episode"]))
            for m in metrics:
                cols[m].append(row[m] == "true" if m in BOOLEAN_COLUMNS else float(row[m]))
    out = {}
    for label, cols in columns.items():
        index = np.argsort(np.asarray(order[label]), kind="stable")
        out[label] = {m: np.asarray(v)[index] for m, v in cols.items()}
    return out


def ship_result(run_folder: str | Path, dest: str | Path) -> list[Path]:
    """Copy a suite run's summary files from ``run_folder`` into ``dest`` and each scenario's
    ``episodes.csv`` as ``<scenario>/episodes.csv.gz``; returns the files written. The summary
    CSVs are written as ``regenerate`` computes them from the shipped episodes (their 6 digits can
    move a rank test's p-value in the fourth), so a shipped folder always gives its files back.
    ``ValueError`` before anything is written when a file is missing or the episodes exceed the
    budget."""
    run_folder, dest = Path(run_folder), Path(dest)
    if not (run_folder / "summary.csv").is_file():
        raise ValueError(f"{run_folder}: no summary.csv (the --out folder of `bearingrl compare --eval-set SUITE`)")
    with open(run_folder / "summary.csv", newline="", encoding="utf-8") as fh:
        scenarios = list(dict.fromkeys(row["scenario"] for row in csv.DictReader(fh)))
    packed = {}
    for scenario in scenarios:
        source = run_folder / scenario / "episodes.csv"
        if not source.is_file():
            raise ValueError(f"{source}: missing (every scenario's episodes ship)")
        packed[scenario] = compress_episodes(source.read_text(encoding="utf-8"))
    size = sum(len(b) for b in packed.values())
    if size > FOLDER_BUDGET_BYTES:
        raise ValueError(f"the episodes take {size} bytes compressed, over the budget of {FOLDER_BUDGET_BYTES}")
    with tempfile.TemporaryDirectory() as tmp:  # the CSVs as the shipped episodes give them back
        staged = Path(tmp)
        for name in SUMMARY_FILES:
            if (run_folder / name).is_file():
                shutil.copyfile(run_folder / name, staged / name)
        for scenario, data in packed.items():
            atomic_write_bytes(staged / scenario / EPISODES_FILE, data)
        for name, text in regenerate(staged).items():
            (staged / name).write_text(text, encoding="utf-8")
        written = []
        dest.mkdir(parents=True, exist_ok=True)
        for name in SUMMARY_FILES:
            if (staged / name).is_file():
                written.append(atomic_write_bytes(dest / name, (staged / name).read_bytes()))
        for scenario, data in packed.items():
            written.append(atomic_write_bytes(dest / scenario / EPISODES_FILE, data))
    return written


def _summary_row(scenario: str, label: str, per: Mapping[str, np.ndarray], steps: int) -> dict:
    from bearingrl.stats.metrics import mean_ci, quantile_ci, step_fraction_ci, wilson_ci

    flags = {name: np.asarray(per[name], dtype=bool) for name in BOOLEAN_COLUMNS}
    return {
        "scenario": scenario,
        "policy": label,
        "episodes": len(per["return_eq10"]),
        "status": "ok",
        "note": "",
        "tracking_error_burn_in_m": mean_ci(per["tracking_error_burn_in_m"], low=0.0),
        "near_collision_step_fraction": step_fraction_ci(per["near_collision_step_fraction"], steps),
        "any_near_collision": wilson_ci(int(flags["any_near_collision"].sum()), flags["any_near_collision"].size),
        "return_eq10": mean_ci(per["return_eq10"]),
        "tracking_error_burn_in_median_m": quantile_ci(per["tracking_error_burn_in_m"], 0.5),
        "lost_track": wilson_ci(int(flags["lost_track"].sum()), flags["lost_track"].size),
    }


def regenerate(folder: str | Path) -> dict[str, str]:
    """The summary CSVs of a shipped folder recomputed from its episodes alone: file name ->
    text (``summary.csv``, ``paired_summary.csv`` and, where the folder has one,
    ``seed_groups_summary.csv``), the reference and the seed groups read from the shipped files."""
    from bearingrl.evaluation import paired_report, seed_groups
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.evaluation.suite import summary_csv

    folder = Path(folder)
    with open(folder / "summary.csv", newline="", encoding="utf-8") as fh:
        labels_by_scenario: dict[str, list[str]] = {}
        for row in csv.DictReader(fh):
            labels_by_scenario.setdefault(row["scenario"], []).append(row["policy"])
    with open(folder / "paired_summary.csv", newline="", encoding="utf-8") as fh:
        references = {row["scenario"]: row["reference"] for row in csv.DictReader(fh)}
    groups: dict[str, dict[str, list[str]]] = {}
    if (folder / "seed_groups_summary.csv").is_file():
        with open(folder / "seed_groups_summary.csv", newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                members = groups.setdefault(row["scenario"], {}).setdefault(row["group"], [])
                special = (seed_groups.ACROSS_ROW, *seed_groups.BOOTSTRAP_ROWS)
                if row["row"] not in special and row["row"] not in members:
                    members.append(row["row"])
    rows, paired_lines, group_lines = [], [], []
    for scenario, labels in labels_by_scenario.items():
        per_episode = read_episodes(folder / scenario / EPISODES_FILE)
        steps = load_eval_set(scenario).env.horizon
        rows += [_summary_row(scenario, label, per_episode[label], steps) for label in labels]
        table = paired_report.table_of_episodes(per_episode, references.get(scenario))
        paired_lines += [f"{scenario},{line}" for line in paired_report.paired_csv(table).splitlines()[1:]]
        defined = [seed_groups.SeedGroup(g, tuple(m)) for g, m in groups.get(scenario, {}).items()]
        stats = seed_groups.compute_groups(defined, per_episode, references.get(scenario))
        if stats:
            group_lines += seed_groups.groups_csv(stats, scenario).splitlines()[1:]
    out = {
        "summary.csv": summary_csv(rows),
        "paired_summary.csv": "\n".join([",".join(["scenario", *paired_report.PAIRED_CSV_HEADER]), *paired_lines])
        + "\n",
    }
    if groups:
        header = ",".join(["scenario", *seed_groups.GROUP_CSV_HEADER])
        out["seed_groups_summary.csv"] = "\n".join([header, *group_lines]) + "\n"
    return out


def shipped_folders(root: str | Path) -> list[Path]:
    """The result folders under ``root`` that ship episodes."""
    return sorted({p.parent.parent for p in Path(root).glob(f"*/*/{EPISODES_FILE}") if p.is_file()})


__all__ = [
    "EPISODES_FILE",
    "FOLDER_BUDGET_BYTES",
    "SHIPPED_EPISODE_COLUMNS",
    "compress_episodes",
    "read_episodes",
    "regenerate",
    "ship_result",
    "shipped_folders",
]
