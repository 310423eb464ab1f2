"""The heavy-tail and paired sections of a report: ``paired.csv`` and two tables in ``table.md``.

``distribution_markdown``: per policy, the mean, median and 90th percentile of the per-episode
tracking error after burn-in (the quantiles with distribution-free intervals), the lost-track
rate and the near-collision columns. ``paired_markdown``: per policy, the paired tests of
``stats.power`` against the reference with Holm-corrected markers, a footer with each
column's minimum detectable difference, and the headroom line when a privileged reference
(a policy that reads the true target) ran. ``paired_csv``: the same numbers, deterministic
functions of the seeded episodes (fixed precision), one row per (policy, metric).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence

from bearingrl.evaluation.evaluator import EvaluationResult
from bearingrl.evaluation.report import fmt, md_cell
from bearingrl.stats.metrics import LOST_MULTIPLE, LOST_STEPS, METRICS
from bearingrl.stats.power import ALPHA, PAIRED_METRICS, POWER, PairedTable, paired_table

# (summary key, Markdown header, scale, format), from ``metrics.METRICS``
DISTRIBUTION_COLUMNS = tuple(
    (key, METRICS[key].header(short=True), METRICS[key].scale, METRICS[key].format)
    for key in (
        "tracking_error_burn_in_m",
        "tracking_error_burn_in_median_m",
        "tracking_error_burn_in_p90_m",
        "lost_track",
        "near_collision_step_fraction",
        "any_near_collision",
    )
)
PRIVILEGED_NOTE = "privileged: reads the true target; a reference, not a baseline"
PAIRED_CSV_HEADER = ["policy", "metric", "reference", "n", "value", "ci_low", "ci_high", "p", "p_holm", "marker"]


def display_label(result: EvaluationResult) -> str:
    """The policy's label, marked when it is privileged or runs outside its training world."""
    label = f"{result.label} ({PRIVILEGED_NOTE})" if getattr(result, "privileged", False) else result.label
    outside = getattr(result, "outside_training", "")
    return f"{label} (outside its training world: {outside})" if outside else label


def table_of(results: Sequence[EvaluationResult], reference: str | None) -> PairedTable | None:
    """The ``PairedTable`` of ``results`` against ``reference`` (None when it did not run)."""
    return table_of_episodes({r.label: r.per_episode for r in results}, reference)


def table_of_episodes(by_label, reference: str | None) -> PairedTable | None:
    """``table_of`` from per-episode values alone (label -> metric -> ``[E]``)."""
    if reference is None or reference not in by_label or len(by_label) < 2:
        return None
    return paired_table(by_label, reference)


def distribution_markdown(results: Sequence[EvaluationResult]) -> str:
    """The per-policy table of the heavy-tail metrics (module docstring)."""
    headers = ["policy", "episodes"] + [c[1] for c in DISTRIBUTION_COLUMNS]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for r in results:
        cells = [display_label(r), str(len(r.per_episode["return_eq10"]))]
        for key, _, scale, pattern in DISTRIBUTION_COLUMNS:
            est = r.summary.get(key)
            cells.append("n/a" if est is None else md_cell(est, scale, pattern))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _mde_cell(value: float, scale: float, pattern: str) -> str:
    return "n/a" if not math.isfinite(value) else pattern.replace("+", "").format(value * scale)


def paired_markdown(results: Sequence[EvaluationResult], table: PairedTable) -> str:
    """The paired table with corrected markers, its power footer and the headroom line."""
    headers = ["policy"] + [f"{c[3]} vs {table.reference}" for c in PAIRED_METRICS]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for r in results:
        if r.label == table.reference:
            lines.append("| " + " | ".join([r.label] + ["(reference)"] * len(PAIRED_METRICS)) + " |")
            continue
        cells = [display_label(r)]
        for _, _, stem, _, scale, pattern in PAIRED_METRICS:
            test = table.tests.get(r.label, {}).get(stem)
            if test is None:
                cells.append("n/a")
                continue
            cell = md_cell(test, scale, pattern)
            p = table.adjusted[r.label][stem]
            cell += f", p = {p:.2g}" if math.isfinite(p) else ""
            mark = table.markers[r.label][stem]
            cells.append(f"**{cell} {mark}**" if mark else cell)
        lines.append("| " + " | ".join(cells) + " |")
    mde = ["minimum detectable difference (80 % power)"]
    for _, _, stem, _, scale, pattern in PAIRED_METRICS:
        at_alpha, at_holm = table.mde[stem]
        mde.append(f"{_mde_cell(at_alpha, scale, pattern)} ({_mde_cell(at_holm, scale, pattern)} at α/m)")
    lines.append("| " + " | ".join(mde) + " |")
    out = "\n".join(lines) + "\n"
    privileged = [r for r in results if getattr(r, "privileged", False) and r.label in table.tests]
    for r in privileged:
        test = table.tests[r.label]["d_mean_error"]
        out += (
            f"\nHeadroom: {table.reference} minus the privileged reference `{r.label}` in mean error after "
            f"burn-in: {-test.value:+.2f} m [{-test.high:+.2f}, {-test.low:+.2f}] (a positive value is what a "
            f"policy that knew the target's position gains over {table.reference}; the reference is not a bound).\n"
        )
    return out


def paired_explanation(table: PairedTable) -> str:
    """How to read the paired table (for ``table.md``)."""
    return (
        f"Paired against {table.reference} on the same episodes: the mean per-episode difference with a paired "
        "Student-t 95% CI and the t-test p-value (lost track and episodes with a near collision as 0/1 per "
        "episode); for the median, the Hodges-Lehmann shift with its distribution-free CI and the Wilcoxon "
        f"signed-rank p-value. p-values are Holm-corrected within each row (one policy against "
        f"the reference: a family of {table.m} tests; another row cannot move its marker); **better**/**worse** "
        "only where the corrected p < 0.05 (lower is better in every column). "
        f"Minimum detectable difference: (z(1-α/2) + z({POWER:g})) x SE, SE the median over the rows, "
        f"α = {ALPHA:g}, and in brackets at Holm's strictest level α/m. Lost track: the error exceeds "
        f"{LOST_MULTIPLE:g} x the safe distance at every one of the last {LOST_STEPS} steps."
    )


def paired_csv(table: PairedTable | None) -> str:
    """``paired.csv`` (module docstring); only the header when there is no table."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=PAIRED_CSV_HEADER, lineterminator="\n")
    writer.writeheader()
    if table is not None:
        for label, row in table.tests.items():
            for stem, test in row.items():
                writer.writerow(
                    {
                        "policy": label,
                        "metric": stem,
                        "reference": table.reference,
                        "n": test.n,
                        "value": fmt(test.value),
                        "ci_low": fmt(test.low),
                        "ci_high": fmt(test.high),
                        "p": fmt(test.p),
                        "p_holm": fmt(table.adjusted[label][stem]),
                        "marker": table.markers[label][stem],
                    }
                )
        for stem, (at_alpha, at_holm) in table.mde.items():
            writer.writerow(
                {
                    "policy": "(minimum detectable)",
                    "metric": stem,
                    "reference": table.reference,
                    "n": table.m,
                    "value": fmt(at_alpha),
                    "ci_low": "",
                    "ci_high": "",
                    "p": "",
                    "p_holm": fmt(at_holm),
                    "marker": "",
                }
            )
    return buf.getvalue()


__all__ = [
    "DISTRIBUTION_COLUMNS",
    "PAIRED_CSV_HEADER",
    "PRIVILEGED_NOTE",
    "display_label",
    "distribution_markdown",
    "paired_csv",
    "paired_explanation",
    "paired_markdown",
    "table_of",
]
