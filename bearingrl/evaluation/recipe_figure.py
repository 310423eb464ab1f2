"""The figures made from shipped folders, in the comparison figures' style: every seed of every
recipe against the reference, per world (``seed_groups_summary.csv``), and expert iteration's
curves, round against the validation score (``rounds_<run>.csv``).

``bearingrl tables --figures`` writes ``RECIPE_FIGURE`` from ``RECIPE_FOLDERS`` and
``ROUNDS_FIGURE`` from ``ROUNDS_FOLDER``, each made from the same files as the tables beside it, so
it cannot drift from them, and the README's ``EPISODE_FIGURE``, one seeded episode of greedy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bearingrl.evaluation.episode_plot import pyplot, save_figure
from bearingrl.evaluation.eval_set import world_name
from bearingrl.evaluation.figures import OUTSIDE, style
from bearingrl.evaluation.seed_groups import ACROSS_ROW, BOOTSTRAP_ROWS
from bearingrl.evaluation.tables import RoundsFiles, SuiteFiles
from bearingrl.stats.power import NON_INFERIORITY_MARGINS

RECIPE_FIGURE = "docs/figures/recipes_every_seed.png"
# label -> shipped folder (bearingrl/data/results/), in the order the figure lists them
RECIPE_FOLDERS = {
    "discrete SAC": "sac-group-test",
    "continuous SAC, project": "csac-proj-group-test",
    "continuous SAC, greedy prior": "csac-gp-group-test",
    "DDPG": "ddpg-group-test",
    "DDPG, project": "ddpg-proj-group-test",
    "TD3": "td3-group-test",
    "TD3, project": "td3-proj-group-test",
}
ROUNDS_FIGURE = "docs/figures/expert_iteration_rounds.png"
EPISODE_FIGURE = "docs/figures/episode.png"  # the README's picture: one greedy episode of the default world
EPISODE = {"policy": "greedy:K=4", "eval_set": "v2val_default", "seed": 0, "times": [0, 10, 30, 100]}
ROUNDS_FOLDER = "exit-fb-val"  # expert iteration's runs on front/back validation episodes
PANELS = (  # metric stem, axis label, scale to the axis's unit
    ("d_mean_error", "Δ mean tracking error (m)", 1.0),
    ("d_near_collision_steps", "Δ near-collision steps (pp)", 100.0),
)


@dataclass(frozen=True)
class RecipePoint:
    """One recipe in one world on one metric: the mean over seeds with its t interval and
    each seed's difference, in the axis's unit."""

    recipe: str
    world: str
    metric: str
    mean: float
    low: float
    high: float
    seeds: tuple[float, ...]


def recipe_points(folders: Mapping[str, str | Path]) -> list[RecipePoint]:
    """Every (recipe, world, metric) of ``folders`` (label -> a shipped folder holding one seed
    group), read from its ``seed_groups_summary.csv``."""
    points = []
    for label, folder in folders.items():
        files = SuiteFiles.read(folder)
        if not files.groups:
            raise ValueError(f"{folder}: no seed_groups_summary.csv (score the recipe's seeds with --group)")
        for scenario in files.scenarios:
            groups = files.groups.get(scenario, {})
            if len(groups) != 1:
                raise ValueError(f"{folder}: {scenario} has {len(groups)} seed groups, the figure draws one")
            (rows,) = groups.values()
            members = [row for name, row in rows.items() if name not in (ACROSS_ROW, *BOOTSTRAP_ROWS)]
            for stem, _, scale in PANELS:
                mean = rows[ACROSS_ROW][stem]
                points.append(
                    RecipePoint(
                        label,
                        world_name(scenario),
                        stem,
                        float(mean["value"]) * scale,
                        float(mean["ci_low"]) * scale,
                        float(mean["ci_high"]) * scale,
                        tuple(float(m[stem]["value"]) * scale for m in members),
                    )
                )
    return points


def plot_recipes(points: Sequence[RecipePoint], path: str | Path, reference: str = "greedy") -> Path:
    """A grid of panels, metrics down and worlds across: per recipe its mean over seeds with the
    t interval (bar) and each seed (small markers), against the reference at 0; the
    near-collision panels show the non-inferiority margin."""
    plt = pyplot()
    worlds = list(dict.fromkeys(p.world for p in points))
    recipes = list(dict.fromkeys(p.recipe for p in points))
    fig, axes = plt.subplots(len(PANELS), len(worlds), figsize=(3.2 * len(worlds) + 2.4, 5.6), squeeze=False)
    for row, (stem, label, scale) in enumerate(PANELS):
        for col, world in enumerate(worlds):
            ax = axes[row][col]
            ax.axvline(0.0, color="grey", lw=1.0, label=f"{reference} (0)")
            margin = NON_INFERIORITY_MARGINS.get(stem)
            if margin is not None:
                ax.axvline(margin * scale, color="grey", lw=0.8, ls=":", label=f"margin (+{margin * scale:g} pp)")
            for i, recipe in enumerate(recipes):
                found = [p for p in points if p.recipe == recipe and p.world == world and p.metric == stem]
                if not found:
                    continue
                (p,) = found
                y = len(recipes) - 1 - i
                s = style(i)
                ax.errorbar(p.mean, y, xerr=[[p.mean - p.low], [p.high - p.mean]], color=s["color"],
                            marker=s["marker"], ms=7, capsize=3, lw=2, label=recipe)  # fmt: skip
                ax.plot(p.seeds, [y] * len(p.seeds), s["marker"], color=s["color"], ms=3.5, alpha=0.55, mfc="none")
            _clip_outliers(ax, [p for p in points if p.world == world and p.metric == stem], recipes,
                           (0.0, (margin or 0.0) * scale))  # fmt: skip
            ax.set_yticks(range(len(recipes)), [""] * len(recipes))
            ax.set_ylim(-0.6, len(recipes) - 0.4)
            ax.grid(axis="x", alpha=0.3)
            ax.set_xlabel(label)
            if row == 0:
                ax.set_title(world)
    handles, labels = axes[0][-1].get_legend_handles_labels()
    axes[0][-1].legend(handles, labels, fontsize=8, title="mean over seeds, t interval\n(small: each seed)",
                       title_fontsize=8, **OUTSIDE)  # fmt: skip
    handles, labels = axes[-1][-1].get_legend_handles_labels()
    keep = [(h, lab) for h, lab in zip(handles, labels, strict=True) if lab.startswith("margin")]
    if keep:
        axes[-1][-1].legend(*zip(*keep, strict=True), fontsize=8, **OUTSIDE)
    fig.suptitle(f"Every seed of each recipe against {reference} on the test sets (lower is better)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _clip_outliers(ax, points: Sequence[RecipePoint], recipes: list[str], keep: tuple[float, ...]) -> None:
    """Limit the x axis to where most seeds are (a failed seed would squeeze every other recipe
    into a corner): each seed beyond the limits is drawn at the edge, with its value."""
    values = np.array([v for p in points for v in (*p.seeds, p.mean)] + list(keep))
    q10, q90 = np.percentile(values, [10, 90])
    pad = 0.35 * (q90 - q10) + 0.05
    low, high = min(q10, *keep) - pad, max(q90, *keep) + pad
    for p in points:
        y = len(recipes) - 1 - recipes.index(p.recipe)
        beyond = [(f"seed {v:+.1f}", v) for v in p.seeds if not low <= v <= high]
        beyond += [(f"mean {p.mean:+.1f}", p.mean)] if not low <= p.mean <= high else []
        for side, edge, marker, ha, dx in ((1, high, ">", "right", -4), (-1, low, "<", "left", 4)):
            labels = [label for label, v in beyond if (v > high) == (side == 1)]
            if labels:
                ax.plot([edge], [y], marker, color="grey", ms=6, clip_on=False)
                ax.annotate(", ".join(labels), (edge, y), textcoords="offset points", xytext=(dx, 6), ha=ha,
                            fontsize=7, color="grey")  # fmt: skip
    ax.set_xlim(low, high)


def write_recipe_figure(root: str | Path, results_folder: str) -> Path:
    """``RECIPE_FIGURE`` under ``root`` from ``RECIPE_FOLDERS`` under ``results_folder``."""
    root = Path(root)
    missing = [name for name in RECIPE_FOLDERS.values() if not (root / results_folder / name).is_dir()]
    if missing:
        raise ValueError(f"no shipped folder {', '.join(missing)} under {root / results_folder}")
    folders = {label: root / results_folder / name for label, name in RECIPE_FOLDERS.items()}
    return plot_recipes(recipe_points(folders), root / RECIPE_FIGURE)


def plot_rounds(files: RoundsFiles, path: str | Path, reference: str = "greedy") -> Path:
    """One panel per run: the network alone and the tree with it, each round's paired difference
    from the reference on the validation episodes with its 95 % interval (lower is better)."""
    plt = pyplot()
    runs = list(files.runs)
    cols = min(3, len(runs))
    grid_rows = -(-len(runs) // cols)
    fig, axes = plt.subplots(grid_rows, cols, figsize=(3.8 * cols + 2.0, 3.0 * grid_rows + 0.6), squeeze=False,
                             sharey=True)  # fmt: skip
    for ax in axes.flat[len(runs) :]:
        ax.set_visible(False)
    for ax, run in zip(axes.flat, runs, strict=False):
        rows = files.runs[run]
        rounds = np.array([int(r["round"]) for r in rows])
        ax.axhline(0.0, color="grey", lw=1.0, label=f"{reference} (0)")
        for i, (tag, label) in enumerate((("net", "network alone"), ("tree", "tree + network"))):
            value, low, high = (
                np.array([float(r[f"val_{tag}_delta{s}"]) for r in rows]) for s in ("_m", "_low", "_high")
            )
            st = style(i)
            offset = (i - 0.5) * 0.12
            ax.errorbar(rounds + offset, value, yerr=[value - low, high - value], color=st["color"],
                        marker=st["marker"], capsize=3, lw=1.5, label=label)  # fmt: skip
        ax.set_xticks(rounds)
        ax.set_xlabel("round")
        ax.set_title(run, fontsize=9)
        ax.grid(alpha=0.3)
    for row in axes:
        row[0].set_ylabel(f"Δ mean error vs {reference} (m)")
    axes[0][-1].legend(fontsize=8, **OUTSIDE)
    fig.suptitle("Expert iteration, round against the validation score (lower is better)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def write_rounds_figure(root: str | Path, results_folder: str) -> Path:
    """``ROUNDS_FIGURE`` under ``root`` from ``ROUNDS_FOLDER`` under ``results_folder``."""
    folder = Path(root) / results_folder / ROUNDS_FOLDER
    if not RoundsFiles.holds(folder):
        raise ValueError(f"no expert-iteration rounds (rounds_*.csv) in {folder}")
    return plot_rounds(RoundsFiles.read(folder), Path(root) / ROUNDS_FIGURE)


def write_episode_figure(root: str | Path) -> Path:
    """``EPISODE_FIGURE`` under ``root``: ``EPISODE``'s policy in its set's world (env seed
    ``EPISODE["seed"]``), at its ``times``."""
    from bearingrl.evaluation.episode_plot import plot_episode_snapshots
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.evaluation.evaluator import record_episode

    world = load_eval_set(EPISODE["eval_set"])
    episode = record_episode(EPISODE["policy"], world.env, seed=EPISODE["seed"])
    episode.update(label="greedy (K = 4)", episode_label=f"{world_name(world.name)} world")
    return plot_episode_snapshots(episode, Path(root) / EPISODE_FIGURE, EPISODE["times"])
