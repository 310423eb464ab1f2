"""``bearingrl sweep-report``: one row per setting, mean and 95% CI across seeds.

Reads a sweep folder (see ``bearingrl.sweep.runner``): ``sweep.json`` for the trials and each
``trials/<trial>/evaluation.json`` for the final evaluation. Every trial of the sweep appears:
finished ones in the table, failed ones by name with their last error, the others as
unfinished. Writes into ``<sweep>/report/`` (or ``out``):

- ``table.md`` and ``table.csv``: the columns of ``bearingrl compare``; a cell is the mean
  over seeds of each seed's mean over the evaluation episodes, with a Student-t 95% interval
  across seeds (NaN with a single seed);
- ``tradeoff.png``: tracking error after burn-in against near-collision steps, one point per
  setting with its across-seed intervals;
- ``curves.png``: the in-training evaluation curves per setting, mean over seeds with a 95%
  band across seeds.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bearingrl.stats.metrics import METRICS
from bearingrl.sweep import adapter

# Metrics whose across-seed interval is unbounded; the others are clipped to their ``METRICS``
# range ([0, 1] for shares, [0, inf) for distances and times)
UNBOUNDED = ("return_eq10", "return_raw")
# (the trainer's metric names, docs/training.md; tests check that a trial logs each of them)
CURVES = (
    ("eval/tracking_error_burn_in_m", "tracking error after burn-in (m)"),
    ("eval/near_collision_step_fraction", "near-collision steps (share)"),
    ("eval/return_raw", "return (eq. 10)"),
)
TRIAL_KEYS = ("tracking_error_burn_in_m", "near_collision_step_fraction", "return_eq10")  # per-trial table


@dataclass
class SettingRow:
    """One setting: its trials that finished, and per metric the per-seed values and estimate."""

    id: str
    label: str
    values: dict[str, Any]
    trials: list[str] = field(default_factory=list)
    seeds: list[int | None] = field(default_factory=list)
    per_seed: dict[str, list[float]] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)  # metric -> Estimate
    per_trial: dict[str, dict[str, Any]] = field(default_factory=dict)  # trial -> its evaluation's summary
    wall_s: dict[str, float] = field(default_factory=dict)  # trial -> training wall seconds, all attempts


@dataclass
class SweepResults:
    name: str
    sweep_dir: Path
    sweep: dict[str, Any]
    rows: list[SettingRow]
    failed: dict[str, str]  # trial -> last error line
    unfinished: list[str]
    episodes: int | None
    eval_set: str | None


def _bounds(key: str) -> tuple[float, float]:
    if key in UNBOUNDED:
        return -math.inf, math.inf
    metric = METRICS.get(key)
    return (metric.low, metric.high) if metric is not None else (0.0, math.inf)


def _estimate(key: str, values: list[float]):
    low, high = _bounds(key)
    return adapter.mean_ci(values, low=low, high=high)


def _last_error(trial_dir: Path, state: dict[str, Any]) -> str | None:
    """The error of a trial that used up its retries (the sweep recorded it as failed); None
    for one that is only unfinished (an interrupted attempt leaves errors.log too)."""
    if state.get("state") != "failed":
        return None
    log = trial_dir / "errors.log"
    lines = [line for line in log.read_text().splitlines() if line.strip()] if log.is_file() else []
    return state.get("error") or (lines[-1].strip() if lines else "failed")


def _training_wall_s(trial_dir: Path) -> float | None:
    """Training wall seconds of a trial over all its attempts (``attempts.jsonl``), or None."""
    log = trial_dir / "attempts.jsonl"
    if not log.is_file():
        return None
    walls = []
    for line in log.read_text().splitlines():
        try:
            walls.append(float(json.loads(line)["wall_s"]))
        except (ValueError, KeyError, TypeError):
            continue
    return sum(walls) if walls else None


def _read_evaluation(path: Path) -> dict[str, Any] | str:
    """A trial's ``evaluation.json``, or a one-line error when it is damaged."""
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
        for est in result["summary"].values():
            float(est["value"])
        int(result["episodes"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError) as err:
        return f"{path} is damaged ({type(err).__name__}); this trial is left out of the table"
    return result


def collect(sweep_dir: str | Path) -> SweepResults:
    """Every trial of the sweep in ``sweep_dir``, grouped by setting."""
    sweep_dir = Path(sweep_dir)
    index = sweep_dir / "sweep.json"
    if not index.is_file():
        raise FileNotFoundError(f"{sweep_dir} is not a sweep folder (no sweep.json); run `bearingrl sweep` first")
    try:
        data = json.loads(index.read_text(encoding="utf-8"))
        data["trials"], data["sweep"]["name"]  # noqa: B018 (what the report needs)
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        raise ValueError(
            f"{index} is damaged ({type(err).__name__}); `bearingrl sweep --config SWEEP.yaml` with the same "
            "--out writes it again (finished trials are not rerun)"
        ) from None
    states = data.get("states", {})
    rows: dict[str, SettingRow] = {}
    failed: dict[str, str] = {}
    unfinished: list[str] = []
    episodes = None
    for trial in data["trials"]:
        row = rows.setdefault(trial["setting"], SettingRow(trial["setting"], trial["label"], trial["values"]))
        trial_dir = sweep_dir / "trials" / trial["name"]
        evaluation = trial_dir / "evaluation.json"
        result = _read_evaluation(evaluation) if evaluation.is_file() else None
        if isinstance(result, str):  # damaged: reported as the trial's error, the others still count
            failed[trial["name"]] = result
            continue
        if result is not None:
            episodes = result["episodes"]
            row.trials.append(trial["name"])
            row.seeds.append(trial["seed"])
            for key, est in result["summary"].items():
                row.per_seed.setdefault(key, []).append(float(est["value"]))
            row.per_trial[trial["name"]] = result["summary"]
            wall = _training_wall_s(trial_dir)
            if wall is not None:
                row.wall_s[trial["name"]] = wall
            continue
        error = _last_error(trial_dir, states.get(trial["name"], {}))
        if error is not None:
            failed[trial["name"]] = error
        else:
            unfinished.append(trial["name"])
    for row in rows.values():
        row.summary = {key: _estimate(key, values) for key, values in row.per_seed.items()}
    name = data["sweep"]["name"]
    set_name = data["sweep"].get("evaluation", {}).get("set")
    return SweepResults(name, sweep_dir, data["sweep"], list(rows.values()), failed, unfinished, episodes, set_name)


# --------------------------------------------------------------------------- tables


def table_rows(results: SweepResults) -> list[dict[str, str]]:
    fmt = adapter.fmt
    keys = swept_keys(results)
    out = []
    for row in results.rows:
        if not row.trials:
            continue
        line = {"setting": row.label, "seeds": str(len(row.trials))}
        for key, stem, *_ in adapter.table_columns():
            est = row.summary.get(key)
            if est is None:
                line.update({stem: "nan", f"{stem}_ci_low": "nan", f"{stem}_ci_high": "nan"})
                continue
            line.update({stem: fmt(est.value), f"{stem}_ci_low": fmt(est.low), f"{stem}_ci_high": fmt(est.high)})
        for key in keys:
            value = row.values.get(key)
            line[key] = fmt(value) if isinstance(value, float) else json.dumps(value)
        line["trials"] = " ".join(row.trials)
        out.append(line)
    return out


def csv_header(results: SweepResults) -> list[str]:
    header = ["setting", "seeds"]
    for _, stem, *_ in adapter.table_columns():
        header += [stem, f"{stem}_ci_low", f"{stem}_ci_high"]
    return header + swept_keys(results) + ["trials"]


def swept_keys(results: SweepResults) -> list[str]:
    """The config keys the sweep varies (``seed`` excluded), one CSV column each."""
    return [k.strip() for entry in results.sweep["space"] if entry != "seed" for k in entry.split(",")]


def _cell(est, scale: float, pattern: str) -> str:
    def one(x: float) -> str:
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            return "> horizon" if x > 0 else "-inf"
        return pattern.format(x * scale)

    if est is None:
        return "n/a"
    if math.isnan(est.low):
        return one(est.value)
    return f"{one(est.value)} [{one(est.low)}, {one(est.high)}]"


def markdown_table(results: SweepResults) -> str:
    columns = list(adapter.table_columns())
    headers = ["setting", "seeds"] + [c[2] for c in columns]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row in results.rows:
        if not row.trials:
            continue
        cells = [row.label, str(len(row.trials))]
        cells += [_cell(row.summary.get(key), scale, pattern) for key, _, _, scale, pattern in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def trials_table(results: SweepResults) -> str:
    """One row per finished trial: its seed, its mean [95% CI over episodes] of the main metrics
    and its training wall time."""
    columns = [c for key in TRIAL_KEYS for c in adapter.table_columns() if c[0] == key]
    headers = ["trial", "setting", "seed"] + [c[2] for c in columns] + ["training wall (s)"]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row in results.rows:
        for trial, seed in zip(row.trials, row.seeds, strict=True):
            summary = row.per_trial.get(trial, {})
            cells = [trial, row.label, "" if seed is None else str(seed)]
            for key, _, _, scale, pattern in columns:
                est = summary.get(key)
                cells.append(_cell(None if est is None else adapter.estimate_from_json(est), scale, pattern))
            wall = row.wall_s.get(trial)
            cells.append("n/a" if wall is None else f"{wall:.0f}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown(results: SweepResults, command: str | None, figures: list[Path]) -> str:
    s = results.sweep
    lines = [
        f"# Sweep {results.name} on evaluation set {results.eval_set or '?'}",
        "",
        f"`{command}`" if command else "",
        "",
        f"{s['algorithm']}, {s['search']} search over {swept_keys(results) or 'seeds only'}; "
        f"every cell: mean [95% CI] across seeds (Student t) of each seed's mean over "
        f"{results.episodes or '?'} evaluation episodes (the same episodes for every trial; metrics as in "
        "`bearingrl compare`). Intervals need two seeds or more.",
        "",
        markdown_table(results),
        "## Trials",
        "",
        "Each finished trial: mean [95% CI over its evaluation episodes] and its training wall time "
        "(all attempts; trials ran side by side, so wall time depends on the machine's load).",
        "",
        trials_table(results),
    ]
    if results.failed:
        lines += ["## Failed trials", ""] + [f"- {name}: {err}" for name, err in results.failed.items()] + [""]
    if results.unfinished:
        lines += ["## Unfinished trials", ""]
        lines += [
            f"- {name} (no final evaluation: interrupted, stopped early or not run yet; "
            "running the sweep again resumes it)"
            for name in results.unfinished
        ]
        lines += [""]
    if figures:
        lines += ["## Figures", ""] + [f"- [{p.name}]({p.name})" for p in figures] + [""]
    return "\n".join(lines)


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


# --------------------------------------------------------------------------- figures


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path, rect: tuple[float, float, float, float] = (0, 0, 1, 1)) -> Path:
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_tradeoff(results: SweepResults, path: Path) -> Path | None:
    """Tracking error after burn-in (y) against near-collision steps in % (x), per setting."""
    from bearingrl.evaluation.figures import style

    rows = [r for r in results.rows if r.trials and "tracking_error_burn_in_m" in r.summary]
    if not rows:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    lowest = 0.0  # the x axis starts just left of 0 or of the lowest interval end, whichever is lower
    for i, row in enumerate(rows):
        s = style(i)
        err, near = row.summary["tracking_error_burn_in_m"], row.summary["near_collision_step_fraction"]
        x, y = 100 * near.value, err.value
        has_ci = not math.isnan(err.low)
        xerr = [[100 * (near.value - near.low)], [100 * (near.high - near.value)]] if has_ci else None
        yerr = [[err.value - err.low], [err.high - err.value]] if has_ci else None
        lowest = min(lowest, 100 * near.low) if has_ci else min(lowest, x)
        label = f"{row.label} ({len(row.trials)} seeds)"
        ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt=s["marker"], color=s["color"], ms=8, capsize=3, label=label)
    ax.set_xlabel("near-collision steps (%) (true target within d)")
    ax.set_ylabel("tracking error after burn-in (m)")
    right = ax.get_xlim()[1]
    ax.set_xlim(left=lowest - 0.03 * (right - lowest), right=right)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"sweep {results.name}: lower left is better; bars: 95% CI across seeds", fontsize=9)
    return _save(plt, fig, path)


def seed_band(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(frames, mean, low, high) over the frames every seed logged; low/high: 95% CI across
    seeds (equal to the mean with one seed)."""
    common = curves[0][0]
    for steps, _ in curves[1:]:
        common = np.intersect1d(common, steps)
    stacked = []
    for steps, values in curves:
        last = {float(s): float(v) for s, v in zip(steps, values)}  # a repeated step keeps its last value
        stacked.append([last[float(s)] for s in common])
    table = np.asarray(stacked, dtype=np.float64).reshape(len(curves), len(common))
    mean, low, high = adapter.per_step_mean_ci(table)
    return common, mean, low, high


def plot_curves(results: SweepResults, path: Path) -> Path | None:
    """The in-training evaluation curves, one line per setting with its seed band."""
    from bearingrl.evaluation.figures import style

    panels = []
    for metric, label in CURVES:
        per_setting = []
        for row in results.rows:
            curves = [adapter.read_curve(results.sweep_dir / "trials" / t, metric) for t in row.trials]
            curves = [c for c in curves if c is not None and len(c[0])]
            if curves:
                frames, mean, low, high = seed_band(curves)
                lo, hi = _bounds(metric.removeprefix("eval/"))  # a band never leaves the metric's range
                band = (frames, mean, np.clip(low, lo, hi), np.clip(high, lo, hi))
                per_setting.append((row, band, len(curves)))
        if per_setting:
            panels.append((label, per_setting))
    if not panels:
        return None
    plt = _pyplot()
    n_settings = max(len(per_setting) for _, per_setting in panels)
    columns = 1 if n_settings == 1 else 2
    legend_rows = math.ceil(n_settings / columns)
    height = 4 + 0.22 * legend_rows  # one legend under the panels: long setting names fit
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), height), squeeze=False)
    for ax, (label, per_setting) in zip(axes[0], panels):
        for i, (row, (frames, mean, low, high), n) in enumerate(per_setting):
            s = style(i)
            ax.plot(frames, mean, color=s["color"], ls=s["ls"], lw=1.6, label=f"{row.label} ({n} seeds)")
            ax.fill_between(frames, low, high, color=s["color"], alpha=0.2, lw=0)
        ax.set_xlabel("frames")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=columns, fontsize=7, frameon=False)
    fig.suptitle(f"sweep {results.name}: in-training evaluation, mean over seeds, band: 95% CI", fontsize=9)
    return _save(plt, fig, path, rect=(0, (0.22 * legend_rows + 0.1) / height, 1, 0.96))


def write_sweep_report(
    sweep_dir: str | Path, out: str | Path | None = None, *, figures: bool = True, command: str | None = None
) -> tuple[SweepResults, dict[str, Path]]:
    """Write ``table.md``, ``table.csv`` and (with ``figures``) ``tradeoff.png`` and
    ``curves.png`` for the sweep in ``sweep_dir``; returns what was read and the files."""
    results = collect(sweep_dir)
    out = Path(out) if out is not None else Path(sweep_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=csv_header(results), lineterminator="\n")
    writer.writeheader()
    writer.writerows(table_rows(results))
    files["table.csv"] = _write(out / "table.csv", buf.getvalue())
    made: list[Path] = []
    if figures:
        for name, plot in (("tradeoff.png", plot_tradeoff), ("curves.png", plot_curves)):
            path = plot(results, out / name)
            if path is not None:
                files[name] = path
                made.append(path)
    files["table.md"] = _write(out / "table.md", markdown(results, command, made))
    return results, files


__all__ = ["SettingRow", "SweepResults", "collect", "seed_band", "table_rows", "write_sweep_report"]
