"""Comparison figures: error and confidence over time, and the tracking-error vs
near-collision trade-off. Okabe-Ito colours plus distinct markers and line styles, so the
policies stay distinguishable in grey scale and for colour-blind readers.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bearingrl.evaluation.episode_plot import _pyplot, _save
from bearingrl.evaluation.evaluate import EvaluationResult
from bearingrl.evaluation.metrics import per_step_mean_ci

POLICY_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X")
LINESTYLES = ("-", "--", "-.", ":")

# The precursor report (greedy, DQN, DDPG, TD3) on the same world, 100 episodes
# (tracking error in m, near collisions in %). Drawn as grey references.
PRECURSOR_REFERENCE = {"greedy": (30.5, 1.8), "DQN": (5.4, 62.0), "DDPG": (20.1, 0.0), "TD3": (13.5, 0.0)}


def style(i: int) -> dict:
    return {
        "color": POLICY_COLOURS[i % len(POLICY_COLOURS)],
        "marker": MARKERS[i % len(MARKERS)],
        "ls": LINESTYLES[i % len(LINESTYLES)],
    }


def plot_time_series(results: Sequence[EvaluationResult], path: str | Path, burn_in_steps: int | None = None) -> Path:
    """Tracking error (m) and H_n per step: mean over episodes with its 95% CI band."""
    plt = _pyplot()
    fig, (ax_err, ax_ent) = plt.subplots(1, 2, figsize=(11, 4))
    for i, r in enumerate(results):
        s = style(i)
        steps = np.arange(1, r.records.steps + 1)
        for ax, values in ((ax_err, r.records.tracking_error_m), (ax_ent, r.records.entropy_norm)):
            mean, low, high = per_step_mean_ci(values)
            ax.plot(steps, mean, color=s["color"], ls=s["ls"], lw=1.6, label=r.label)
            ax.fill_between(steps, np.maximum(low, 0.0), high, color=s["color"], alpha=0.2, lw=0)
    if burn_in_steps:
        ax_err.axvline(burn_in_steps, color="grey", lw=0.8, ls=":", label=f"burn-in ({burn_in_steps} steps)")
    ax_ent.axhline(0.5, color="grey", lw=0.8, ls=":", label="H_n = 0.5")
    ax_err.set_ylabel("tracking error |E[b] - theta| (m)")
    ax_ent.set_ylabel("normalised confidence H_n")
    for ax in (ax_err, ax_ent):
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_err.set_ylim(bottom=0)
    n = len(results[0].per_episode["return_eq10"]) if results else 0
    fig.suptitle(f"mean over {n} episodes, shaded: 95% CI of the mean", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_tradeoff(results: Sequence[EvaluationResult], path: str | Path, reference: bool = True) -> Path:
    """Tracking error after burn-in (y) against the near-collision step rate (x), one point
    per policy with 95% CI error bars; the precursor report's numbers as grey references."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if reference:
        for j, (name, (err, near)) in enumerate(PRECURSOR_REFERENCE.items()):
            ax.plot(
                near,
                err,
                MARKERS[j % len(MARKERS)],
                mfc="none",
                mec="grey",
                ms=8,
                label="precursor report (greedy, DQN, DDPG, TD3)" if j == 0 else None,
            )
            ax.annotate(
                f"{name} (precursor)", (near, err), textcoords="offset points", xytext=(5, 4), fontsize=7, color="grey"
            )
    for i, r in enumerate(results):
        s = style(i)
        err = r.summary["tracking_error_burn_in_m"]
        near = r.summary["near_collision_step_fraction"]
        x, y = 100 * near.value, err.value
        xerr = [[100 * (near.value - near.low)], [100 * (near.high - near.value)]]
        yerr = [[err.value - err.low], [err.high - err.value]]
        ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt=s["marker"], color=s["color"], ms=8, capsize=3, label=r.label)
    ax.set_xlabel("near-collision steps (%) (true target within d)")
    ax.set_ylabel("tracking error after burn-in (m)")
    ax.set_xlim(left=-1)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("trade-off (lower left is better); bars: 95% CI", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


__all__ = ["PRECURSOR_REFERENCE", "plot_time_series", "plot_tradeoff", "style"]
