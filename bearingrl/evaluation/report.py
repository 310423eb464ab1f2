"""Tables and result files: ``table.csv`` (deterministic), ``table.md``, ``episodes.csv``,
``latency.csv`` and one JSON per policy.

Paired differences: every policy ran on the same seeded episodes, so for the main metrics
(``PAIRED_COLUMNS``) the table also gives the mean per-episode difference ``policy - reference``
with its paired t interval (``metrics.paired_difference``). The reference is ``greedy`` when it
is among the results, else the first policy, unless one is named (``reference_label``).

``table.csv`` holds only quantities that are deterministic functions of the seeded episodes,
formatted with a fixed precision, so the same seed gives a bit-identical file. Decision
latency is wall time and lives in ``latency.csv`` (and in ``table.md``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bearingrl.config import to_dict
from bearingrl.evaluation.evaluator import EvaluationResult
from bearingrl.files import atomic_write_text
from bearingrl.stats.metrics import EPISODE_METRICS, METRICS, Estimate, metric_columns, paired_difference

# (summary key, CSV column stem, Markdown header, scale for Markdown, Markdown format); the
# names, scales and formats are ``metrics.METRICS``'
COLUMNS = metric_columns(
    (
        ("return_eq10", "return_eq10"),
        ("tracking_error_burn_in_m", "tracking_error_burn_in_m"),
        ("tracking_error_all_m", "tracking_error_all_m"),
        ("tracking_error_final_m", "tracking_error_final_m"),
        ("near_collision_step_fraction", "near_collision_step_fraction"),
        ("any_near_collision", "episodes_with_near_collision"),
        ("time_to_confidence_steps", "time_to_confidence_median_steps"),
        ("reached_confidence", "reached_confidence"),
        ("shield_replaced_step_fraction", "shield_replaced_step_fraction"),
        ("rmse_burn_in_m", "rmse_burn_in_m"),
        ("pcrb_rmse_burn_in_m", "pcrb_rmse_burn_in_m"),
    )
)

# (per-episode metric, CSV column stem, Markdown header before " vs <reference>", scale, format)
PAIRED_COLUMNS = tuple(
    (key, f"{key}_diff", METRICS[key].delta_header(), METRICS[key].scale, METRICS[key].delta_format)
    for key in ("tracking_error_burn_in_m", "near_collision_step_fraction")
)
DEFAULT_REFERENCE = "greedy"


def reference_label(labels: Sequence[str], reference: str | None = None) -> str | None:
    """The policy the paired differences are taken against: ``reference`` when given (it must
    be one of ``labels``: ``ValueError`` otherwise), else ``greedy`` if present, else the first
    label (None when there is none)."""
    labels = list(labels)
    if reference is not None:
        reference = reference.strip()
        if reference not in labels:
            raise ValueError(f"reference must be one of the policies {labels}, got {reference!r}")
        return reference
    if DEFAULT_REFERENCE in labels:
        return DEFAULT_REFERENCE
    return labels[0] if labels else None


def paired_differences(results: Sequence[EvaluationResult], reference: str | None) -> dict[str, dict[str, Estimate]]:
    """Label -> metric -> the paired difference to the reference's result (``PAIRED_COLUMNS``);
    empty when the reference is not among ``results`` (it failed, or none was named)."""
    by_label = {r.label: r for r in results}
    if reference not in by_label:
        return {}
    ref = by_label[reference].per_episode
    return {
        r.label: {key: paired_difference(r.per_episode[key], ref[key]) for key, *_ in PAIRED_COLUMNS} for r in results
    }


def fmt(x: float) -> str:
    """Fixed-precision float for CSV (6 significant digits; ``inf``, ``nan`` spelled out)."""
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.6g}"


def table_rows(results: Sequence[EvaluationResult], reference: str | None = None) -> list[dict[str, str]]:
    """One CSV row per result: every ``COLUMNS`` estimate and, against ``reference`` (a label;
    nan where it is not among the results), every ``PAIRED_COLUMNS`` difference."""
    diffs = paired_differences(results, reference)
    nan = Estimate(math.nan, math.nan, math.nan, 0)
    rows = []
    for r in results:
        row = {"policy": r.label, "episodes": str(len(r.per_episode["return_eq10"]))}
        estimates = [(stem, r.summary[key]) for key, stem, *_ in COLUMNS]
        estimates += [(stem, diffs.get(r.label, {}).get(key, nan)) for key, stem, *_ in PAIRED_COLUMNS]
        for stem, est in estimates:
            row[stem] = fmt(est.value)
            row[f"{stem}_ci_low"] = fmt(est.low)
            row[f"{stem}_ci_high"] = fmt(est.high)
        row["paired_reference"] = reference or ""
        rows.append(row)
    return rows


def _csv_text(rows: list[dict[str, Any]], header: list[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write_table_csv(results: Sequence[EvaluationResult], path: str | Path, reference: str | None = None) -> Path:
    """``table.csv``: ``table_rows`` with a fixed header (the paired columns last)."""
    header = ["policy", "episodes"]
    for _, stem, *_ in (*COLUMNS, *PAIRED_COLUMNS):
        header += [stem, f"{stem}_ci_low", f"{stem}_ci_high"]
    header.append("paired_reference")
    return atomic_write_text(path, _csv_text(table_rows(results, reference), header))


def write_episodes_csv(results: Sequence[EvaluationResult], path: str | Path) -> Path:
    """One row per (policy, episode): every per-episode metric."""
    header = ["policy", "episode", *EPISODE_METRICS]
    rows = []
    for r in results:
        n = len(r.per_episode["return_eq10"])
        for i in range(n):
            row = {"policy": r.label, "episode": str(i)}
            for name in EPISODE_METRICS:
                value = r.per_episode[name][i]
                row[name] = str(bool(value)).lower() if value.dtype == bool else fmt(value)
            rows.append(row)
    return atomic_write_text(path, _csv_text(rows, header))


def write_latency_csv(results: Sequence[EvaluationResult], path: str | Path) -> Path:
    header = ["policy", "batch_size", "decisions", "ms_per_call", "ms_per_env"]
    rows = []
    for r in results:
        for entry in r.latency.values():
            rows.append(
                {
                    "policy": r.label,
                    **{k: fmt(entry[k]) if isinstance(entry[k], float) else entry[k] for k in header[1:]},
                }
            )
    return atomic_write_text(path, _csv_text(rows, header))


def md_cell(est, scale: float, pattern: str, horizon: int | None = None) -> str:
    def one(x: float) -> str:
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            return f"> {horizon}" if horizon is not None else "inf"
        return pattern.format(x * scale)

    if math.isnan(est.low):
        return one(est.value)
    return f"{one(est.value)} [{one(est.low)}, {one(est.high)}]"


def markdown_table(
    results: Sequence[EvaluationResult], latency_batches: Sequence[int] = (), reference: str | None = None
) -> str:
    """The Markdown table: ``COLUMNS``, the paired differences against ``reference`` (when it
    is among the results) and the latency columns."""
    diffs = paired_differences(results, reference)
    headers = ["policy", "episodes"] + [c[2] for c in COLUMNS]
    if diffs:
        headers += [f"{c[2]} vs {reference}" for c in PAIRED_COLUMNS]
    headers += [f"ms/decision (B={b})" if b == 1 else f"ms/env (B={b})" for b in latency_batches]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for r in results:
        horizon = r.env_config.horizon
        cells = [r.label, str(len(r.per_episode["return_eq10"]))]
        for key, _, _, scale, pattern in COLUMNS:
            cells.append(md_cell(r.summary[key], scale, pattern, horizon))
        for key, _, _, scale, pattern in PAIRED_COLUMNS if diffs else ():
            cells.append("(reference)" if r.label == reference else md_cell(diffs[r.label][key], scale, pattern))
        for b in latency_batches:
            entry = r.latency.get(str(b))
            cells.append(
                "n/a" if entry is None else (f"{entry['ms_per_call']:.2f}" if b == 1 else f"{entry['ms_per_env']:.3f}")
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_table_md(
    results: Sequence[EvaluationResult],
    path: str | Path,
    meta: dict[str, Any],
    failures: Sequence[str] = (),
    figures: Sequence[str] = (),
    latency_batches: Sequence[int] = (),
    reference: str | None = None,
    extra: str = "",
) -> Path:
    """``table.md``: the set and command, how every interval is computed, the table, the
    ``extra`` Markdown (the heavy-tail and paired sections), failed policies and figures."""
    paired = (
        f"Columns marked Δ are paired: the mean over episodes of the per-episode difference policy - {reference} "
        "(every policy runs on the same seeded episodes), with a paired Student-t 95% CI; below 0 is lower than "
        f"{reference}; pp = percentage points. "
        if paired_differences(results, reference)
        else ""
    )
    lines = [
        f"# Policy comparison on evaluation set {meta.get('eval_set', '?')}",
        "",
        f"World: {meta['description']}" if meta.get("description") else "",
        "",
        f"`{meta.get('command', '')}`" if meta.get("command") else "",
        "",
        f"{meta.get('episodes', '?')} episodes, seed {meta.get('seed', '?')}, "
        f"chunk size {meta.get('chunk_size', '?')}, burn-in {meta.get('burn_in_steps', '?')} steps. "
        "Mean [95% CI] over episodes (Student t for means, "
        "Wilson for shares, order statistics for the median; episodes that never reach H_n >= 0.5 are censored "
        "at the horizon). Near-collision steps: the pooled share of steps with a Wilson 95% CI on the effective "
        "number of steps (steps / design effect, the design effect from the spread of the per-episode shares, "
        "between 1 and the horizon), so steps of one episode do not count as independent draws and "
        "0 steps still has an upper bound above 0. " + paired + "The return is eq. 10 with lambdas 1, 1, 1 "
        "computed from the reward terms, whatever reward trained the policy. Latency is wall time on this machine "
        "(not deterministic).",
        "",
        markdown_table(results, latency_batches, reference),
    ]
    if extra:
        lines += [extra]
    if failures:
        lines += ["## Failed policies", ""] + [f"- {f}" for f in failures] + [""]
    if figures:
        lines += ["## Figures", ""] + [f"- [{Path(f).name}]({Path(f).name})" for f in figures] + [""]
    return atomic_write_text(path, "\n".join(lines))


def result_json(result: EvaluationResult) -> dict[str, Any]:
    return {
        "policy": result.label,
        "description": result.description,
        "episodes": len(result.per_episode["return_eq10"]),
        "chunk_seeds": [list(s) for s in result.seeds],
        "env": to_dict(result.env_config),
        "summary": {
            k: {"value": v.value, "ci_low": v.low, "ci_high": v.high, "n": v.n} for k, v in result.summary.items()
        },
        "latency": result.latency,
        "wall_s": result.wall_s,
    }


RESULT_KEYS = ("policy", "episodes", "chunk_seeds", "env", "summary")


def is_result_json(path: str | Path) -> bool:
    """Whether ``path`` is a file ``write_result_json`` wrote (a JSON object with its keys)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(data, dict) and all(k in data for k in RESULT_KEYS)


def write_result_json(result: EvaluationResult, path: str | Path) -> Path:
    text = json.dumps(result_json(result), indent=2, allow_nan=True)
    return atomic_write_text(path, text + "\n")


__all__ = [
    "COLUMNS",
    "DEFAULT_REFERENCE",
    "PAIRED_COLUMNS",
    "md_cell",
    "fmt",
    "is_result_json",
    "markdown_table",
    "paired_differences",
    "reference_label",
    "result_json",
    "table_rows",
    "write_episodes_csv",
    "write_latency_csv",
    "write_result_json",
    "write_table_csv",
    "write_table_md",
]
