"""The scenario suite: every policy on every packaged scenario, one report each, one summary.

``SUITE_SETS`` names the evaluation sets of the suite (``bearingrl/data/eval_set_NAME.yaml``):
``v1`` (the default world), ``noisy`` (bearing noise sigma = 10 deg), ``fast`` (target at
2.5 m/s) and ``front_back`` (the boolean front/back sensor, p = 0.9), 100 episodes each with its
own seed. ``run_suite`` runs ``run_comparison`` once per scenario, each policy prepared for that
scenario's world (a learned policy keeps only its interface fields, ``INTERFACE_FIELDS``, and
acts in the scenario's world), into ``OUT/<scenario>/``, and writes ``OUT/summary.md`` and
``OUT/summary.csv``: one row per policy x scenario with the main metrics and their 95 % CIs. A
policy that cannot run on a scenario gets a row that says why; the other rows still run.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bearingrl.config import EnvConfig, to_dict
from bearingrl.evaluation.compare import Comparison, progress_bar_over, run_comparison
from bearingrl.evaluation.eval_set import EvalSet, load_eval_set
from bearingrl.evaluation.policy_spec import PolicyError, parse_policy_list, prepare_policy
from bearingrl.evaluation.report import fmt, md_cell, reference_label
from bearingrl.files import FolderLock, atomic_write_text
from bearingrl.stats.metrics import metric_columns

SUITE_NAME = "suite"  # the --eval-set value that runs every set of SUITE_SETS
SUITE_SETS = ("v1", "noisy", "fast", "front_back")
V2_WORLDS = ("default", "noisy", "fast", "front_back")
V2_HW_WORLDS = ("antenna", "two_targets")
# Every suite by its --eval-set name: v1's (100 episodes a world), and suite v2's test sets
# (2,000 episodes a world, scored once per frozen policy), validation sets (1,000 a world, for
# every choice made while developing) and second test sets (front_back's, 2,000 episodes).
SUITES = {
    SUITE_NAME: SUITE_SETS,
    "suite-v2": tuple(f"v2_{w}" for w in V2_WORLDS),
    "suite-v2-val": tuple(f"v2val_{w}" for w in V2_WORLDS),
    # a second test set where the first had been looked at by several choices in turn
    "suite-v2b": ("v2b_front_back",),
    "suite-v2c": ("v2c_front_back",),  # a third, after the second had been looked at twice
    # the hardware worlds: the pseudo-bearing antenna sensor and two emitters (2,000 / 1,000 episodes)
    "suite-v2-hw": tuple(f"v2_{w}" for w in V2_HW_WORLDS),
    "suite-v2-hw-val": tuple(f"v2val_{w}" for w in V2_HW_WORLDS),
}
# fields an evaluation set's world may differ in from a policy's training world (how it runs, not the world)
WORLD_IRRELEVANT = ("backend", "action_space")


def validation_set_of(env: EnvConfig) -> str | None:
    """The suite v2 validation set (``v2val_<world>``) whose world is ``env``'s, up to the
    backend and the action space, or ``None`` when no set has that world."""
    mine = {k: v for k, v in to_dict(env).items() if k not in WORLD_IRRELEVANT}
    for world in (*V2_WORLDS, *V2_HW_WORLDS):
        theirs = to_dict(load_eval_set(f"v2val_{world}").env)
        if mine == {k: v for k, v in theirs.items() if k not in WORLD_IRRELEVANT}:
            return f"v2val_{world}"
    return None


SUMMARY_FILES = ("summary.md", "summary.csv", "paired_summary.csv", "seed_groups_summary.csv")
# (summary key, CSV column stem, Markdown header, scale for Markdown, Markdown format), the
# names, scales and formats from ``metrics.METRICS``
SUMMARY_COLUMNS = metric_columns(
    (
        ("tracking_error_burn_in_m", "tracking_error_burn_in_m"),
        ("near_collision_step_fraction", "near_collision_step_fraction"),
        ("any_near_collision", "episodes_with_near_collision"),
        ("return_eq10", "return_eq10"),
        ("tracking_error_burn_in_median_m", "tracking_error_burn_in_median_m"),
        ("lost_track", "lost_track"),
    )
)


@dataclass
class SuiteResult:
    """What ``run_suite`` produced: each scenario's ``Comparison``, the summary rows and files."""

    comparisons: dict[str, Comparison] = field(default_factory=dict)
    rows: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def failures(self) -> list[str]:
        """``"<scenario>: policy '<label>': <why>"`` for every policy that did not run on a scenario."""
        return [f"{r['scenario']}: {r['note']}" for r in self.rows if r["status"] != "ok"]


def load_suite(
    env_overrides: Mapping[str, Any] | None = None, suite: str = SUITE_NAME, **changes: Any
) -> list[EvalSet]:
    """The evaluation sets of the suite ``suite`` (a key of ``SUITES``; default v1's
    ``SUITE_SETS``); ``env_overrides`` (``EnvConfig`` fields) change every scenario's world,
    ``changes`` (``episodes``, ``chunk_size``, ...; ``None`` ignored) every set
    (``EvalSet.with_overrides``)."""
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; suites: {list(SUITES)}")
    return [load_eval_set(name, dict(env_overrides or {})).with_overrides(**changes) for name in SUITES[suite]]


def unusable_specs(specs: Sequence[str], eval_sets: Sequence[EvalSet]) -> dict[str, str]:
    """Prepare every spec for every scenario's world (planners built, checkpoints loaded, no
    episode run): ``{spec: why}`` for the specs that fail on every scenario (a bad spec, not a
    scenario it cannot run on). ``ValueError`` for a malformed list."""
    bad: dict[str, str] = {}
    for spec in parse_policy_list(",".join(specs)):
        errors = []
        for eval_set in eval_sets:
            try:
                prepare_policy(spec, eval_set.env)
            except (PolicyError, ValueError) as err:
                errors.append(str(err))
        if eval_sets and len(errors) == len(eval_sets):
            bad[spec.text] = errors[0]
    return bad


def _failure_note(label: str, comparison: Comparison) -> str:
    prefix = f"policy {label!r}"
    return next((f for f in comparison.failures if f.startswith(prefix)), f"{prefix}: did not run")


def summary_rows(
    labels: Sequence[str], comparisons: Mapping[str, Comparison], eval_sets: Sequence[EvalSet]
) -> list[dict[str, Any]]:
    """One row per policy x scenario (scenario order, then policy order): ``scenario``,
    ``policy``, ``episodes``, ``status`` (``ok`` or ``failed``), ``note`` (why it failed) and
    for each of ``SUMMARY_COLUMNS`` the estimate (``Estimate``: value, low, high) or ``None``."""
    rows = []
    for eval_set in eval_sets:
        comparison = comparisons.get(eval_set.name, Comparison())
        by_label = {r.label: r for r in comparison.results}
        for label in labels:
            result = by_label.get(label)
            row: dict[str, Any] = {"scenario": eval_set.name, "policy": label}
            if result is None:
                row.update(episodes=0, status="failed", note=_failure_note(label, comparison))
                row.update({key: None for key, *_ in SUMMARY_COLUMNS})
            else:
                row.update(episodes=len(result.per_episode["return_eq10"]), status="ok", note="")
                row.update({key: result.summary[key] for key, *_ in SUMMARY_COLUMNS})
            rows.append(row)
    return rows


def summary_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """The rows as CSV (value, ci_low, ci_high per metric; empty for a failed row):
    deterministic functions of the seeded episodes, so the same seeds give the same file."""
    header = ["scenario", "policy", "episodes", "status"]
    for _, stem, *_ in SUMMARY_COLUMNS:
        header += [stem, f"{stem}_ci_low", f"{stem}_ci_high"]
    header.append("note")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        out = {k: row[k] for k in ("scenario", "policy", "episodes", "status", "note")}
        for key, stem, *_ in SUMMARY_COLUMNS:
            est = row[key]
            for suffix, value in (("", "value"), ("_ci_low", "low"), ("_ci_high", "high")):
                out[stem + suffix] = "" if est is None else fmt(getattr(est, value))
        writer.writerow(out)
    return buf.getvalue()


def summary_markdown(
    rows: Sequence[Mapping[str, Any]], eval_sets: Sequence[EvalSet], command: str | None = None
) -> str:
    """``summary.md``: what each scenario is, then one table row per policy x scenario
    (estimates with their 95 % CI in brackets; a failed row says why)."""
    lines = ["# The scenario suite", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += ["| scenario | episodes | seed | world |", "|---|---:|---:|---|"]
    lines += [f"| {s.name} | {s.episodes} | {s.seed} | {s.description} |" for s in eval_sets]
    headers = ["scenario", "policy", "episodes"] + [c[2] for c in SUMMARY_COLUMNS] + ["note"]
    lines += ["", "| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row in rows:
        cells = [row["scenario"], row["policy"], str(row["episodes"])]
        cells += [
            "-" if row[key] is None else md_cell(row[key], scale, pattern)
            for key, _, _, scale, pattern in SUMMARY_COLUMNS
        ]
        cells.append(row["note"].replace("|", "/"))
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Means over episodes with 95 % CIs in brackets; every policy of a scenario ran on the same "
        "episodes. Each scenario's full table (more metrics, latency, figures) is in its folder.",
    ]
    return "\n".join(lines) + "\n"


def _reference(comparison: Comparison) -> str | None:
    labels = [r.label for r in comparison.results]
    return reference_label(labels) if labels else None


def paired_sections(suite: SuiteResult, eval_sets: Sequence[EvalSet], reference: str | None = None) -> str:
    """Per scenario, the heavy-tail table and the paired table with its corrected markers and
    power footer (``evaluation.paired_report``), for ``summary.md``."""
    from bearingrl.evaluation import paired_report

    parts = []
    for eval_set in eval_sets:
        comparison = suite.comparisons.get(eval_set.name)
        if comparison is None or not comparison.results:
            continue
        ref = reference if reference in {r.label for r in comparison.results} else _reference(comparison)
        parts.append(f"\n## {eval_set.name} ({eval_set.episodes} episodes)\n\n")
        parts.append(paired_report.distribution_markdown(comparison.results))
        table = paired_report.table_of(comparison.results, ref)
        if table is not None:
            parts.append("\n" + paired_report.paired_markdown(comparison.results, table))
    if parts:
        parts.insert(0, "\n# Heavy tails and paired comparisons\n\nEach scenario's table.md says how to read them.\n")
    return "".join(parts)


def paired_summary_csv(suite: SuiteResult, eval_sets: Sequence[EvalSet], reference: str | None = None) -> str:
    """Every scenario's ``paired.csv`` rows with a ``scenario`` column first."""
    from bearingrl.evaluation import paired_report

    header = ["scenario", *paired_report.PAIRED_CSV_HEADER]
    lines = [",".join(header)]
    for eval_set in eval_sets:
        comparison = suite.comparisons.get(eval_set.name)
        if comparison is None or not comparison.results:
            continue
        ref = reference if reference in {r.label for r in comparison.results} else _reference(comparison)
        body = paired_report.paired_csv(paired_report.table_of(comparison.results, ref)).splitlines()[1:]
        lines += [f"{eval_set.name},{line}" for line in body]
    return "\n".join(lines) + "\n"


def groups_sections(suite: SuiteResult, eval_sets: Sequence[EvalSet]) -> str:
    """Per scenario, the seed groups' tables (``seed_groups.groups_markdown``), for ``summary.md``."""
    from bearingrl.evaluation.seed_groups import groups_markdown

    parts = [
        f"\n## {s.name}: seed groups\n\n" + groups_markdown(suite.comparisons[s.name].groups)
        for s in eval_sets
        if s.name in suite.comparisons and suite.comparisons[s.name].groups
    ]
    return ("\n# Seed groups: the recipe, every seed\n" + "".join(parts)) if parts else ""


def groups_summary_csv(suite: SuiteResult, eval_sets: Sequence[EvalSet]) -> str:
    """Every scenario's ``seed_groups.csv`` rows with a ``scenario`` column first."""
    from bearingrl.evaluation.seed_groups import GROUP_CSV_HEADER, groups_csv

    lines = [",".join(["scenario", *GROUP_CSV_HEADER])]
    for eval_set in eval_sets:
        comparison = suite.comparisons.get(eval_set.name)
        if comparison is not None and comparison.groups:
            lines += groups_csv(comparison.groups, eval_set.name).splitlines()[1:]
    return "\n".join(lines) + "\n"


def run_suite(
    specs: Sequence[str],
    eval_sets: Sequence[EvalSet],
    out: str | Path,
    *,
    log: Callable[[str], None] = print,
    command: str | None = None,
    **compare_options: Any,
) -> SuiteResult:
    """Run ``run_comparison(specs, eval_set, out / eval_set.name, ...)`` for every set in
    ``eval_sets`` (each policy prepared for that set's world), then write ``summary.md`` and
    ``summary.csv`` into ``out``. ``compare_options`` go to ``run_comparison``
    (``latency_batches``, ``figures``, ``progress``; ``workers`` > 1 runs every set's missing
    chunks on that many processes first, ``threads`` torch threads each; ``address``: on that Ray
    cluster). A scenario that fails
    outside any one policy (its world cannot be built, ...) is reported in every row of that
    scenario; the next scenario still runs. The summary is rewritten after every scenario."""
    names = [s.name for s in eval_sets]
    if len(set(names)) != len(names):
        raise ValueError(f"the suite's evaluation sets must have distinct names, got {names}")
    labels = [s.label for s in parse_policy_list(",".join(specs))]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    suite = SuiteResult()
    lock = FolderLock(out, "output folder").acquire()  # one writer at a time, before any work
    bar = None
    progress = compare_options.get("progress", True)
    try:
        workers = compare_options.pop("workers", 1)
        address = compare_options.pop("address", None)
        if workers > 1 or address is not None:  # every set's missing chunks on one pool, then the tables
            from bearingrl.evaluation.compare import CHUNKS_FOLDER
            from bearingrl.evaluation.parallel import run_missing_chunks

            folders = [(s, out / s.name / CHUNKS_FOLDER) for s in eval_sets]
            threads = compare_options.get("threads", 1)
            run_missing_chunks(specs, folders, workers, threads=threads, log=log, progress=progress, address=address)
        bar = progress_bar_over(eval_sets, len(labels)) if progress else None
        _run_sets(specs, eval_sets, out, suite, labels, bar, log, command, compare_options)
    finally:
        if bar is not None:
            bar.close()
        lock.release()
    return suite


def _remove_stale_groups(out: Path) -> None:
    """A run without seed groups removes the ``seed_groups_summary.csv`` an earlier suite run
    left in ``out`` (its ``summary.md``, just written, is ours; the file is a plain one of the
    groups' columns), so the folder never pairs this run's tables with another run's groups."""
    stale = out / "seed_groups_summary.csv"
    if not stale.is_file() or stale.is_symlink():
        return
    with open(stale, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    if header[:4] == ["scenario", "group", "reference", "row"]:
        stale.unlink()


def _run_sets(specs, eval_sets, out, suite, labels, bar, log, command, compare_options) -> None:
    for eval_set in eval_sets:
        log(f"scenario {eval_set.name}: {eval_set.description}")
        try:
            comparison = run_comparison(
                list(specs),
                eval_set,
                out / eval_set.name,
                command=command,
                log=log,
                progress_bar=bar,
                **compare_options,
            )
        except Exception as err:  # a whole scenario failed: its rows say so, the others run
            why = f"the scenario failed: {type(err).__name__}: {err}"
            comparison = Comparison(failures=[f"policy {label!r}: {why}" for label in labels])
            log(f"error: scenario {eval_set.name}: {type(err).__name__}: {err}")
        suite.comparisons[eval_set.name] = comparison
        suite.rows = summary_rows(labels, suite.comparisons, eval_sets)
        finished = [s for s in eval_sets if s.name in suite.comparisons]
        done_rows = [r for r in suite.rows if r["scenario"] in suite.comparisons]
        suite.files["summary.csv"] = atomic_write_text(out / "summary.csv", summary_csv(done_rows))
        reference = compare_options.get("reference")  # the scenarios' tables and the summary's agree
        suite.files["summary.md"] = atomic_write_text(
            out / "summary.md",
            summary_markdown(done_rows, finished, command)
            + (paired_sections(suite, finished, reference) if any(s.role for s in finished) else "")  # suite v2's
            + groups_sections(suite, finished),
        )
        suite.files["paired_summary.csv"] = atomic_write_text(
            out / "paired_summary.csv", paired_summary_csv(suite, finished, reference)
        )
        if compare_options.get("groups"):
            suite.files["seed_groups_summary.csv"] = atomic_write_text(
                out / "seed_groups_summary.csv", groups_summary_csv(suite, finished)
            )
        else:
            _remove_stale_groups(out)
        for name, path in comparison.files.items():
            suite.files[f"{eval_set.name}/{name}"] = path


__all__ = [
    "SUITE_NAME",
    "SUITES",
    "SUITE_SETS",
    "V2_HW_WORLDS",
    "WORLD_IRRELEVANT",
    "V2_WORLDS",
    "validation_set_of",
    "SUMMARY_COLUMNS",
    "SUMMARY_FILES",
    "SuiteResult",
    "load_suite",
    "run_suite",
    "summary_csv",
    "summary_markdown",
    "summary_rows",
    "unusable_specs",
]
