"""The planners' quality/latency frontier from ``bearingrl compare`` and ``bearingrl bench planners`` output.

    python experiments/planner_frontier.py --runs results/frontier/baselines results/frontier/mcts \
        --latency results/frontier/latency.md --reference greedy:K=4 --out docs/experiments/figures/planner_frontier.png

Reads every run folder's ``table.csv`` and ``episodes.csv``, the latency table written by
``bearingrl bench planners --out``, and prints a Markdown table (tracking error after burn-in and
near-collision steps with their 95% CIs, ms/decision at B = 1 and per env at B = 64, and the
paired per-episode difference in tracking error from the reference policy with its 95% Student t
CI: every run sees the same episodes, so the paired difference is the sharper test). Writes the
frontier figure (tracking error and near-collision steps against ms per env at B = 64).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from bearingrl.stats.metrics import mean_ci


def read_rows(folder: Path) -> tuple[dict[str, dict], dict[str, np.ndarray]]:
    """``table.csv`` rows by policy and per-episode tracking errors by policy."""
    with open(folder / "table.csv") as f:
        table = {row["policy"]: row for row in csv.DictReader(f)}
    episodes: dict[str, list[float]] = {}
    with open(folder / "episodes.csv") as f:
        for row in csv.DictReader(f):
            episodes.setdefault(row["policy"], []).append(float(row["tracking_error_burn_in_m"]))
    return table, {k: np.asarray(v) for k, v in episodes.items()}


def read_latency(path: Path) -> dict[str, tuple[float, float]]:
    """``{spec: (ms/decision at the first B, ms per env at the last B)}`` from a bench table."""
    out = {}
    for line in path.read_text().splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            out[cells[0].strip("`")] = (float(cells[1]), float(cells[-1]))
    return out


def paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Mean of ``a - b`` and its 95% Student t CI."""
    est = mean_ci(a - b)
    return est.value, est.low, est.high


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--runs", nargs="+", required=True, help="compare output folders")
    parser.add_argument("--latency", default=None, help="bench planners --out table")
    parser.add_argument("--reference", default="greedy:K=4", help="policy for the paired difference")
    parser.add_argument("--out", default=None, help="figure path (PNG)")
    args = parser.parse_args(argv)

    table, episodes = {}, {}
    for folder in args.runs:
        t, e = read_rows(Path(folder))
        table.update(t)
        episodes.update(e)
    latency = read_latency(Path(args.latency)) if args.latency else {}
    ref = episodes.get(args.reference)
    print(
        "| policy | tracking error after burn-in (m) | near-collision steps (%) | ms/decision (B = 1) "
        f"| ms per env (B = 64) | paired difference from {args.reference} (m) |"
    )
    print("|---|---|---|---|---|---|")
    points = []
    for name, row in table.items():
        te = [float(row[f"tracking_error_burn_in_m{s}"]) for s in ("", "_ci_low", "_ci_high")]
        nc = [100 * float(row[f"near_collision_step_fraction{s}"]) for s in ("", "_ci_low", "_ci_high")]
        lat = latency.get(name)
        diff = (
            "-"
            if ref is None or name == args.reference
            else "{:+.2f} [{:+.2f}, {:+.2f}]".format(*paired(episodes[name], ref))
        )
        cells = "{:.1f} | {:.2f}".format(*lat) if lat else "- | -"
        print(
            f"| `{name}` | {te[0]:.2f} [{te[1]:.2f}, {te[2]:.2f}] | {nc[0]:.2f} [{nc[1]:.2f}, {nc[2]:.2f}] "
            f"| {cells} | {diff} |"
        )
        if lat:
            points.append((name, lat[1], te, nc))
    if args.out and points:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker

        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for name, ms, te, nc in points:
            for ax, (v, lo, hi) in zip(axes, (te, nc), strict=True):
                # log axis: sub-microsecond planners (random) drawn at 0.001 ms
                ax.errorbar([max(ms, 1e-3)], [v], yerr=[[v - lo], [hi - v]], fmt="o", capsize=3, label=name)
        for ax, label in zip(axes, ("tracking error after burn-in (m)", "near-collision steps (%)"), strict=True):
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel("ms per env and decision (B = 64)")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle("planners on v1 (100 episodes, 95% CIs)")
        fig.tight_layout()
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=90)
        print(f"\nfigure: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
