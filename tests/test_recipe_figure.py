"""The recipes' figure is drawn from the shipped seed-group folders: each point is the file's
mean over seeds (the mean of its seeds' differences), in the axis's unit."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from bearingrl import cli
from bearingrl.evaluation.recipe_figure import PANELS, RECIPE_FOLDERS, plot_recipes, recipe_points

RESULTS = Path(__file__).resolve().parents[1] / "bearingrl" / "data" / "results"


def _seeds_in_file(folder: str, world: str) -> int:
    """How many seeds the folder's seed groups hold in ``world``: every one trained is drawn."""
    from bearingrl.evaluation.seed_groups import ACROSS_ROW, BOOTSTRAP_ROWS

    with open(RESULTS / folder / "seed_groups_summary.csv", newline="") as fh:
        rows = {r["row"] for r in csv.DictReader(fh) if r["scenario"] == f"v2_{world}"}
    return len(rows - {ACROSS_ROW, *BOOTSTRAP_ROWS})


def test_every_recipe_of_the_figure_is_shipped_and_each_point_is_the_mean_of_its_seeds(tmp_path):
    points = recipe_points({label: RESULTS / name for label, name in RECIPE_FOLDERS.items()})
    assert {p.recipe for p in points} == set(RECIPE_FOLDERS)
    assert {p.metric for p in points} == {stem for stem, _, _ in PANELS}
    for p in points:
        assert len(p.seeds) == _seeds_in_file(RECIPE_FOLDERS[p.recipe], p.world) >= 3, (p.recipe, p.world)
        assert p.mean == pytest.approx(float(np.mean(p.seeds)), abs=1e-5)
        assert p.low < p.mean < p.high
    sac = next(p for p in points if (p.recipe, p.world, p.metric) == ("discrete SAC", "default", "d_mean_error"))
    assert sac.high < 0  # the shipped claim the figure shows: every seed group ahead of greedy there
    steps = next(p for p in points if (p.recipe, p.world, p.metric) == ("TD3", "fast", "d_near_collision_steps"))
    with open(RESULTS / RECIPE_FOLDERS["TD3"] / "seed_groups_summary.csv", newline="") as fh:
        (row,) = [r for r in csv.DictReader(fh) if (r["scenario"], r["row"], r["metric"])
                  == ("v2_fast", "mean over seeds", "d_near_collision_steps")]  # fmt: skip
    assert steps.mean == pytest.approx(100 * float(row["value"]))  # a fraction in the file, pp on the axis
    out = plot_recipes(points, tmp_path / "f.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_folder_without_seed_groups_is_named(tmp_path):
    with pytest.raises(ValueError, match="no seed_groups_summary.csv"):
        recipe_points({"plain": RESULTS / "suite-v2"})


def test_tables_figures_names_a_missing_folder_and_draws_nothing(tmp_path, capsys):
    (tmp_path / "bearingrl" / "data" / "results").mkdir(parents=True)
    (tmp_path / "README.md").write_text("nothing\n")
    code = cli.main(["tables", "--root", str(tmp_path), "--documents", "README.md", "--figures"])
    assert code == 2
    assert "--figures" in capsys.readouterr().err
    assert not (tmp_path / "docs").exists()


def test_expert_iterations_curves_come_from_the_shipped_rounds(tmp_path):
    from bearingrl.evaluation.recipe_figure import ROUNDS_FOLDER, write_rounds_figure
    from bearingrl.evaluation.tables import RoundsFiles

    files = RoundsFiles.read(RESULTS / ROUNDS_FOLDER)
    assert files.runs and all(len(rows) >= 5 for rows in files.runs.values())  # five rounds or more per run
    for rows in files.runs.values():
        assert [int(r["round"]) for r in rows] == list(range(1, len(rows) + 1))
    (tmp_path / "bearingrl" / "data" / "results").mkdir(parents=True)
    with pytest.raises(ValueError, match="no expert-iteration rounds"):
        write_rounds_figure(tmp_path, "bearingrl/data/results")
    (tmp_path / "docs" / "figures").mkdir(parents=True)
    link = tmp_path / "bearingrl" / "data" / "results" / ROUNDS_FOLDER
    link.symlink_to(RESULTS / ROUNDS_FOLDER)
    assert write_rounds_figure(tmp_path, "bearingrl/data/results").stat().st_size > 10_000


def test_the_readmes_episode_is_drawn_from_its_seeded_episode(tmp_path):
    from bearingrl.evaluation.recipe_figure import EPISODE, EPISODE_FIGURE, write_episode_figure

    (tmp_path / "docs" / "figures").mkdir(parents=True)
    path = write_episode_figure(tmp_path)
    assert path == tmp_path / EPISODE_FIGURE and path.stat().st_size > 10_000
    readme = (RESULTS.parents[2] / "README.md").read_text(encoding="utf-8")
    assert EPISODE_FIGURE in readme and EPISODE["policy"].startswith("greedy")
