"""Comparison figures: error and confidence over time, and the tracking-error vs
near-collision trade-off. Okabe-Ito colours plus distinct markers and line styles, so the
policies stay distinguishable in grey scale and for colour-blind readers.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bearingrl.evaluation.episode_plot import pyplot, save_figure
from bearingrl.evaluation.evaluator import EvaluationResult
from bearingrl.stats.metrics import per_step_mean_ci

POLICY_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X")  # as many as colours: 49 distinct pairs (``style``)
LINESTYLES = ("-", "--", "-.", ":")

# The precursor report (greedy, DQN, DDPG, TD3) on the same world, 100 episodes
# (tracking error in m, near collisions in %). Drawn as grey references.
PRECURSOR_REFERENCE = {"greedy": (30.5, 1.8), "DQN": (5.4, 62.0), "DDPG": (20.1, 0.0), "TD3": (13.5, 0.0)}
PRECURSOR_NAME = "precursor report: the earlier study of this world (100 episodes; its published numbers)"
ERROR_LABEL = r"tracking error $\|E[b]-\theta\|$ (m)"


def style(i: int) -> dict:
    """Colour, marker and line style of the ``i``-th policy. The marker steps once more every
    full round of colours, so the first 49 policies get 49 distinct colour-and-marker pairs."""
    n = len(POLICY_COLOURS)
    return {
        "color": POLICY_COLOURS[i % n],
        "marker": MARKERS[(i + i // n) % len(MARKERS)],
        "ls": LINESTYLES[(i + i // n) % len(LINESTYLES)],
    }


OUTSIDE = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0}  # legends beside the data


def is_precursor_world(config) -> bool:
    """Whether ``config`` is the precursor report's world (the default world, any backend): only
    there are its published numbers a reference."""
    import dataclasses

    from bearingrl.config import EnvConfig

    if config is None:
        return False
    ignore = {"backend"}
    default = EnvConfig()
    return all(
        getattr(config, f.name) == getattr(default, f.name)
        for f in dataclasses.fields(EnvConfig)
        if f.name not in ignore
    )


def plot_time_series(results: Sequence[EvaluationResult], path: str | Path, burn_in_steps: int | None = None) -> Path:
    """Tracking error (m) and H_n per step: mean over episodes with its 95% CI band."""
    plt = pyplot()
    fig, (ax_err, ax_ent) = plt.subplots(1, 2, figsize=(13, 4))
    for i, r in enumerate(results):
        s = style(i)
        steps = np.arange(1, r.records.steps + 1)
        for ax, values in ((ax_err, r.records.tracking_error_m), (ax_ent, r.records.entropy_norm)):
            mean, low, high = per_step_mean_ci(values)
            ax.plot(
                steps, mean, color=s["color"], ls=s["ls"], lw=1.6, marker=s["marker"], ms=5,
                markevery=max(1, len(steps) // 8), label=r.label,
            )  # fmt: skip
            ax.fill_between(steps, np.maximum(low, 0.0), high, color=s["color"], alpha=0.2, lw=0)
    if burn_in_steps:
        ax_err.axvline(burn_in_steps, color="grey", lw=0.8, ls=":", label=f"burn-in ({burn_in_steps} steps)")
    ax_ent.axhline(0.5, color="grey", lw=0.8, ls=":", label=r"$H_n = 0.5$")
    ax_err.set_ylabel(ERROR_LABEL)
    ax_ent.set_ylabel(r"normalised confidence $H_n$")
    for ax in (ax_err, ax_ent):
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    handles, labels = ax_ent.get_legend_handles_labels()
    extra = [(h, lab) for h, lab in zip(*ax_err.get_legend_handles_labels()) if lab.startswith("burn-in")]
    for h, lab in extra:
        handles.append(h), labels.append(lab)
    ax_ent.legend(handles, labels, fontsize=8, **OUTSIDE)  # one legend beside the data: the same policies in both
    ax_err.set_ylim(bottom=0)
    n = len(results[0].per_episode["return_eq10"]) if results else 0
    fig.suptitle(f"mean over {n} episodes, shaded: 95% CI of the mean", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def _tradeoff_points(ax, results: Sequence[EvaluationResult], legend: bool) -> None:
    """Our policies: tracking error after burn-in against near-collision steps, 95% CI bars."""
    for i, r in enumerate(results):
        s = style(i)
        err = r.summary["tracking_error_burn_in_m"]
        near = r.summary["near_collision_step_fraction"]
        x, y = 100 * near.value, err.value
        xerr = [[100 * (near.value - near.low)], [100 * (near.high - near.value)]]
        yerr = [[err.value - err.low], [err.high - err.value]]
        ax.errorbar(
            x,
            y,
            xerr=xerr,
            yerr=yerr,
            fmt=s["marker"],
            color=s["color"],
            ms=8,
            capsize=3,
            label=r.label if legend else None,
        )


def _precursor_points(ax) -> None:
    for j, (name, (err, near)) in enumerate(PRECURSOR_REFERENCE.items()):
        ax.plot(near, err, MARKERS[j % len(MARKERS)], mfc="none", mec="grey", ms=8, label=f"{name} (precursor)")
        ax.annotate(name, (near, err), textcoords="offset points", xytext=(5, 4), fontsize=7, color="grey")


def plot_tradeoff(results: Sequence[EvaluationResult], path: str | Path, reference: bool | None = None) -> Path:
    """Tracking error after burn-in (y) against the near-collision step rate (x), one point
    per policy with 95% CI error bars. With ``reference``, a second panel adds the precursor
    report's numbers (grey, open markers) on axes wide enough for both, the first panel's
    region outlined, so neither set is squeezed into a corner. By default (None) the reference
    is drawn only in the precursor's own world (``is_precursor_world``)."""
    plt = pyplot()
    if reference is None:
        reference = bool(results) and is_precursor_world(results[0].env_config)
    d = results[0].env_config.safe_distance_m if results else None
    xlabel = "near-collision steps (%)\n" + (
        f"(true target within d = {d:g} m of the seeker)" if d is not None else "(true target within d of the seeker)"
    )
    ylabel = f"{ERROR_LABEL}\nafter burn-in"
    if reference:
        fig, (ax, ax_all) = plt.subplots(1, 2, figsize=(11, 4.8), gridspec_kw={"width_ratios": (1, 1)})
    else:
        fig, ax = plt.subplots(figsize=(6, 4.8))
    _tradeoff_points(ax, results, legend=not reference)
    ax.set_xlim(left=min(-0.5, ax.get_xlim()[0]))
    ax.set_ylim(bottom=0)
    ax.set_title("this comparison (lower left is better); bars: 95% CI", fontsize=9)
    for a in (ax, ax_all) if reference else (ax,):
        a.set_xlabel(xlabel)
        a.set_ylabel(ylabel)
        a.grid(alpha=0.3)
    if not reference:
        ax.legend(fontsize=8, **OUTSIDE)
    if reference:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        _tradeoff_points(ax_all, results, legend=True)  # one legend for both panels, beside the right one
        _precursor_points(ax_all)
        ax_all.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", lw=0.8, color="black"))
        ax_all.annotate("left panel", (x1, y1), textcoords="offset points", xytext=(3, 3), fontsize=7)
        far = max([x1] + [near for _, near in PRECURSOR_REFERENCE.values()])
        ax_all.set_xlim(-2, 1.15 * far)  # room for the labels right of the points
        ax_all.set_ylim(bottom=0)
        ax_all.set_title("with the precursor report (grey, open markers)", fontsize=9)
        ax_all.legend(fontsize=7, **OUTSIDE)
        fig.text(0.5, 0.005, PRECURSOR_NAME, ha="center", va="bottom", fontsize=7, color="grey")
        fig.tight_layout(rect=(0, 0.03, 1, 1))
    else:
        fig.tight_layout()
    return save_figure(fig, path)


__all__ = ["PRECURSOR_NAME", "PRECURSOR_REFERENCE", "plot_time_series", "plot_tradeoff", "style"]
