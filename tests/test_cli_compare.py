"""``bearingrl compare | evaluate | render``: files, bit-identical tables, failing policies."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from bearingrl import cli
from bearingrl.policies import PLANNERS, RandomPolicy

SMALL = ["--set", "n_particles=200", "--set", "bins=20", "--set", "obs_bins=10", "--set", "horizon=22"]


def _compare(out, policies="random,greedy:K=1", extra=()):
    argv = [
        "compare",
        "--policies",
        policies,
        "--episodes",
        "3",
        "--chunk-size",
        "2",
        "--out",
        str(out),
        "--latency-batches",
        "1",
        "--no-progress",
        *SMALL,
        *extra,
    ]
    return cli.main(argv)


def test_compare_writes_tables_and_figures_and_the_csv_is_bit_identical(tmp_path):
    assert _compare(tmp_path / "a") == 0
    for name in (
        "table.md",
        "table.csv",
        "episodes.csv",
        "latency.csv",
        "episodes.png",
        "time_series.png",
        "tradeoff.png",
    ):
        assert (tmp_path / "a" / name).stat().st_size > 0, name
    assert (tmp_path / "a" / "policies" / "greedy_K_1.json").exists()
    assert _compare(tmp_path / "b", extra=["--no-figures"]) == 0
    assert (tmp_path / "a" / "table.csv").read_bytes() == (tmp_path / "b" / "table.csv").read_bytes()
    assert (tmp_path / "a" / "episodes.csv").read_bytes() == (tmp_path / "b" / "episodes.csv").read_bytes()
    rows = (tmp_path / "a" / "table.csv").read_text().splitlines()
    assert rows[0].startswith("policy,episodes,return_eq10,") and [r.split(",")[0] for r in rows[1:]] == [
        "random",
        "greedy:K=1",
    ]


def test_the_paired_columns_are_the_mean_per_episode_differences_to_the_reference(tmp_path):
    assert _compare(tmp_path, extra=["--no-figures", "--reference", "greedy:K=1"]) == 0
    table = {r["policy"]: r for r in csv.DictReader((tmp_path / "table.csv").open())}
    episodes = list(csv.DictReader((tmp_path / "episodes.csv").open()))
    for key in ("tracking_error_burn_in_m", "near_collision_step_fraction"):
        per = {p: np.array([float(e[key]) for e in episodes if e["policy"] == p]) for p in table}
        diff = table["random"]
        assert float(diff[f"{key}_diff"]) == pytest.approx((per["random"] - per["greedy:K=1"]).mean(), rel=1e-4)
        assert float(diff[f"{key}_diff_ci_low"]) <= float(diff[f"{key}_diff"]) <= float(diff[f"{key}_diff_ci_high"])
        ref = table["greedy:K=1"]
        assert float(ref[f"{key}_diff"]) == float(ref[f"{key}_diff_ci_low"]) == float(ref[f"{key}_diff_ci_high"]) == 0
    assert {r["paired_reference"] for r in table.values()} == {"greedy:K=1"}
    md = (tmp_path / "table.md").read_text()
    assert "tracking error after burn-in (m) vs greedy:K=1" in md and "(reference)" in md and "paired" in md


def test_a_reference_that_is_not_a_listed_policy_stops_before_any_work(tmp_path, capsys):
    assert _compare(tmp_path / "out", extra=["--reference", "mcts"]) == 2
    assert "--reference" in capsys.readouterr().err and not (tmp_path / "out").exists()


class Broken(RandomPolicy):
    def forward(self, td):
        raise ValueError("the broken planner always fails")


def test_a_failing_policy_is_named_and_the_others_results_are_kept(tmp_path, monkeypatch):
    monkeypatch.setitem(PLANNERS, "broken", Broken)
    assert _compare(tmp_path, policies="random,broken,greedy:K=1", extra=["--no-figures"]) == 1
    rows = [r.split(",")[0] for r in (tmp_path / "table.csv").read_text().splitlines()[1:]]
    assert rows == ["random", "greedy:K=1"]
    md = (tmp_path / "table.md").read_text()
    assert "policy 'broken': raised ValueError: the broken planner always fails" in md


def test_evaluate_writes_json_and_csv(tmp_path):
    argv = [
        "evaluate",
        "--policy",
        "random",
        "--episodes",
        "2",
        "--out",
        str(tmp_path),
        "--latency-batches",
        "",
        "--no-progress",
        *SMALL,
    ]
    assert cli.main(argv) == 0
    summary = json.loads((tmp_path / "random.json").read_text())
    assert summary["episodes"] == 2 and "tracking_error_burn_in_m" in summary["summary"]
    assert len((tmp_path / "episodes.csv").read_text().splitlines()) == 3
    # the command recorded is the one given to main, not the test runner's sys.argv
    assert "`bearingrl evaluate --policy random --episodes 2 --out " in (tmp_path / "table.md").read_text()


def test_render_writes_an_animated_gif(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "ep.gif"
    argv = ["render", "--policy", "greedy:K=1", "--seed", "3", "--out", str(out), "--steps", "4", *SMALL]
    assert cli.main(argv) == 0
    with Image.open(out) as gif:
        assert gif.n_frames == 5
        pixels = []
        for i in range(gif.n_frames):
            gif.seek(i)
            pixels.append(gif.convert("RGB").tobytes())
    # the moving parts are redrawn on every frame over the still ones: each frame is another picture
    assert all(a != b for a, b in zip(pixels, pixels[1:]))
    assert "render greedy:K=1" in capsys.readouterr().err  # the bar over the frames
    assert cli.main([*argv, "--no-progress"]) == 0
    assert "render greedy:K=1" not in capsys.readouterr().err
