"""The ledger of test-set looks, seed groups on the command line, and the shipped episodes."""

from __future__ import annotations

import csv
import gzip
import os
from pathlib import Path

import pytest

from bearingrl import cli
from bearingrl.evaluation import ledger
from bearingrl.evaluation.shipped import (
    EPISODES_FILE,
    FOLDER_BUDGET_BYTES,
    compress_episodes,
    read_episodes,
    regenerate,
    ship_result,
    shipped_folders,
)

SMALL = ["--set", "n_particles=200", "--set", "bins=20", "--set", "obs_bins=10", "--set", "horizon=22"]
RESULTS = Path(__file__).resolve().parents[1] / "bearingrl" / "data" / "results"
LEDGERS = Path(__file__).resolve().parents[1] / "bearingrl" / "data" / "ledger"


@pytest.mark.parametrize(
    "label, family",
    [
        ("greedy", "greedy"),
        ("greedy:K=16", "greedy"),
        ("mcts:iterations=20:depth=9", "mcts"),
        ("pretrained:sac_entropy_shield_avg5", "sac_entropy_shield"),
        ("runs/sac_entropy_shield_s3/policy_avg5.pt", "sac_entropy_shield"),
        ("runs/sac_entropy_shield_s3", "sac_entropy_shield"),
        ("runs/sac_es_s1/checkpoints/ckpt_0000153600.pt", "sac_es"),
        ("runs/recipes/sac_entropy_shield/seeds/s3/policy_avg5.pt", "sac_entropy_shield"),
        ("runs/recipes/sac_entropy_shield/seeds/s3", "sac_entropy_shield"),
        ("mcts:iterations=20+prior:pretrained:sac_fb_avg5", "mcts+prior:sac_fb"),
        ("pretrained:dqn_entropy_shield_avg5+shield:threshold=0.01", "dqn_entropy_shield+shield"),
    ],
)
def test_a_policys_family_drops_its_seed_averaging_and_parameters(label, family):
    assert ledger.policy_family(label) == family


def test_looks_are_recorded_and_the_second_look_of_a_family_warns(tmp_path):
    ledger.record_looks("v2_x", [("runs/a_s0/policy_avg5.pt", "fp0"), ("greedy", "g")], 100, "cmd", tmp_path)
    looks = ledger.read_ledger(tmp_path / "v2_x.csv")
    assert [(k.policy, k.family, k.episodes, k.command) for k in looks] == [
        ("runs/a_s0/policy_avg5.pt", "a", 100, "cmd"),
        ("greedy", "greedy", 100, "cmd"),
    ]
    lines = ledger.look_warnings("v2_x", [("runs/a_s1/policy_avg5.pt", "fp1"), ("orbit", "o")], tmp_path)
    assert len(lines) == 1 and "look 2 of the family 'a'" in lines[0] and "rerun" not in lines[0]
    again = ledger.look_warnings("v2_x", [("runs/a_s0/policy_avg5.pt", "fp0")], tmp_path)
    assert "a rerun" in again[0]
    counts = ledger.ledger_counts(tmp_path)
    assert counts[0]["looks"] == 2 and counts[0]["families"] == 2 and counts[0]["runs"] == 1


def test_a_ledger_is_never_written_through_a_symlink(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep")
    folder = tmp_path / "ledger"
    folder.mkdir()
    os.symlink(target, folder / "v2_x.csv")
    with pytest.raises(OSError):
        ledger.record_looks("v2_x", [("greedy", "")], 10, "cmd", folder)
    assert target.read_text() == "keep"


def test_a_damaged_ledger_is_named_with_its_line(tmp_path):
    path = tmp_path / "v2_x.csv"
    path.write_text(",".join(ledger.LEDGER_FIELDS) + "\n2026-01-01,abc,greedy,greedy,,notanumber,cmd\n")
    with pytest.raises(ValueError, match="v2_x.csv, line 2"):
        ledger.read_ledger(path)


def test_the_shipped_ledgers_are_readable_and_name_only_test_sets():
    from bearingrl.evaluation.eval_set import load_eval_set

    files = sorted(LEDGERS.glob("*.csv"))
    assert files
    for path in files:
        assert load_eval_set(path.stem).role == "test", path
        assert ledger.read_ledger(path), path


def _compare_test_set(out, extra=()):
    argv = ["compare", "--eval-set", "v2_default", "--episodes", "4", "--chunk-size", "2", "--out", str(out),
            "--latency-batches", "", "--no-progress", "--no-figures", *SMALL, *extra]  # fmt: skip
    return cli.main(argv)


def test_compare_on_a_test_set_records_every_policy_and_warns_the_second_time(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(ledger.LEDGER_ENV, str(tmp_path / "ledger"))
    assert _compare_test_set(tmp_path / "a", ["--policies", "greedy", "--group", "rnd=random:seed={1..3}"]) == 0
    looks = ledger.read_ledger(tmp_path / "ledger" / "v2_default.csv")
    assert [k.policy for k in looks] == ["greedy", "random:seed=1", "random:seed=2", "random:seed=3"]
    assert all(k.fingerprint for k in looks)
    assert "look 2" not in capsys.readouterr().out
    assert _compare_test_set(tmp_path / "b", ["--policies", "greedy"]) == 0
    assert "test set v2_default: look 2 of the family 'greedy'" in capsys.readouterr().out
    # the seed group's files: the mean over 3 seeds, each seed, and the bootstrap rows
    rows = list(csv.DictReader((tmp_path / "a" / "seed_groups.csv").open()))
    names = {r["row"] for r in rows}
    assert {"mean over seeds", "random:seed=1", "random:seed=3", "iqm", "p_improvement"} <= names
    across = [r for r in rows if r["row"] == "mean over seeds" and r["metric"] == "d_mean_error"][0]
    assert across["n"] == "3" and float(across["value"]) > 0  # random is behind greedy
    assert "Seed group `rnd`: 3 seeds against `greedy`" in (tmp_path / "a" / "table.md").read_text()


def test_a_validation_set_records_no_look(tmp_path, monkeypatch):
    monkeypatch.setenv(ledger.LEDGER_ENV, str(tmp_path / "ledger"))
    argv = ["compare", "--eval-set", "v2val_default", "--episodes", "2", "--chunk-size", "2", "--out",
            str(tmp_path / "v"), "--latency-batches", "", "--no-progress", "--no-figures", "--policies", "random",
            *SMALL]  # fmt: skip
    assert cli.main(argv) == 0
    assert not (tmp_path / "ledger").exists()


@pytest.mark.parametrize("group", ["rnd", "rnd=random:seed={1..1}", "a b=random:seed={1,2}"])
def test_a_malformed_group_is_refused_naming_the_flag(tmp_path, capsys, group):
    argv = ["compare", "--policies", "greedy", "--group", group, "--out", str(tmp_path / "o"), *SMALL]
    assert cli.main(argv) == 2
    assert "--group" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _fake_suite(folder: Path, episodes: int = 60):
    """A suite folder as compare writes it, from two policies' seeded per-episode values."""
    import numpy as np

    from bearingrl.evaluation import paired_report
    from bearingrl.evaluation.suite import summary_csv
    from bearingrl.stats.metrics import aggregate

    rng = np.random.default_rng(0)
    rows, paired = [], []
    for scenario in ("v2_default", "v2_noisy"):
        per = {}
        for label, shift in (("greedy", 0.0), ("runs/x_s0", -0.3), ("runs/x_s1", -0.1)):
            err = rng.gamma(2.0, 2.0, episodes) + shift
            near = rng.integers(0, 5, episodes) / 100
            per[label] = {
                "return_eq10": rng.normal(250, 5, episodes),
                "tracking_error_burn_in_m": err,
                "tracking_error_all_m": err,
                "tracking_error_final_m": err,
                "near_collision_step_fraction": near,
                "any_near_collision": near > 0,
                "time_to_confidence_steps": np.full(episodes, 5.0),
                "reached_confidence": np.ones(episodes, bool),
                "lost_track": err > 9,
            }
        (folder / scenario).mkdir(parents=True)
        lines = ["policy,episode," + ",".join(per["greedy"])]
        for label, metrics in per.items():
            from bearingrl.evaluation.report import fmt

            for i in range(episodes):
                cells = [str(bool(v[i])).lower() if v.dtype == bool else fmt(v[i]) for v in metrics.values()]
                lines.append(f"{label},{i}," + ",".join(cells))
            summary = aggregate(metrics, 100)
            row = {"scenario": scenario, "policy": label, "episodes": episodes, "status": "ok", "note": ""}
            row.update({k: summary[k] for k in ("tracking_error_burn_in_m", "near_collision_step_fraction",
                                                "any_near_collision", "return_eq10",
                                                "tracking_error_burn_in_median_m", "lost_track")})  # fmt: skip
            rows.append(row)
        (folder / scenario / "episodes.csv").write_text("\n".join(lines) + "\n")
        table = paired_report.table_of_episodes(per, "greedy")
        paired += [f"{scenario},{line}" for line in paired_report.paired_csv(table).splitlines()[1:]]
    (folder / "summary.csv").write_text(summary_csv(rows))
    header = "scenario," + ",".join(paired_report.PAIRED_CSV_HEADER)
    (folder / "paired_summary.csv").write_text("\n".join([header, *paired]) + "\n")


def _close(a: str, b: str) -> bool:
    """Two CSV texts equal cell by cell: words exactly (markers among them), numbers to 1e-4
    relative or absolute (the episodes keep 6 significant digits; a difference of two errors of
    about 10 m loses up to 1e-5 m to that rounding, a mean of them less)."""
    ra, rb = list(csv.reader(a.splitlines())), list(csv.reader(b.splitlines()))
    if len(ra) != len(rb):
        return False
    for x, y in zip(ra, rb):
        if len(x) != len(y):
            return False
        for u, v in zip(x, y):
            try:
                fu, fv = float(u), float(v)
            except ValueError:
                if u != v:
                    return False
                continue
            if fu != fu and fv != fv:  # both nan: a bound a row does not have
                continue
            if not (fu == fv or abs(fu - fv) <= 1e-4 * max(abs(fu), abs(fv), 1.0)):
                return False
    return True


def test_a_shipped_folder_gives_its_tables_back_from_its_episodes(tmp_path):
    _fake_suite(tmp_path / "run")
    ship_result(tmp_path / "run", tmp_path / "shipped")
    assert (tmp_path / "shipped" / "v2_default" / EPISODES_FILE).is_file()
    again = regenerate(tmp_path / "shipped")
    for name, text in again.items():
        assert _close(text, (tmp_path / "shipped" / name).read_text()), name
        assert text == (tmp_path / "shipped" / name).read_text(), name  # shipped as its episodes give it
        assert _close(text, (tmp_path / "run" / name).read_text()), name  # the run's, to the episodes' digits
    # the same run ships the same bytes (gzip without a time stamp)
    ship_result(tmp_path / "run", tmp_path / "shipped2")
    a = (tmp_path / "shipped" / "v2_noisy" / EPISODES_FILE).read_bytes()
    assert a == (tmp_path / "shipped2" / "v2_noisy" / EPISODES_FILE).read_bytes()
    per = read_episodes(tmp_path / "shipped" / "v2_noisy" / EPISODES_FILE)
    assert list(per) == ["greedy", "runs/x_s0", "runs/x_s1"] and per["greedy"]["lost_track"].dtype == bool


def test_a_tampered_episode_changes_the_regenerated_tables(tmp_path):
    _fake_suite(tmp_path / "run")
    ship_result(tmp_path / "run", tmp_path / "shipped")
    path = tmp_path / "shipped" / "v2_default" / EPISODES_FILE
    lines = gzip.decompress(path.read_bytes()).decode().splitlines()
    cells = lines[5].split(",")
    cells[3] = str(float(cells[3]) + 50.0)  # one episode's tracking error
    lines[5] = ",".join(cells)
    path.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode(), mtime=0))
    again = regenerate(tmp_path / "shipped")
    assert not _close(again["summary.csv"], (tmp_path / "shipped" / "summary.csv").read_text())


def test_episodes_csv_without_a_shipped_column_is_refused():
    with pytest.raises(ValueError, match="lacks the columns"):
        compress_episodes("policy,episode,return_eq10\ngreedy,0,1\n")


def test_every_shipped_folder_with_episodes_regenerates_and_fits_its_budget():
    folders = shipped_folders(RESULTS)
    for folder in folders:
        size = sum(p.stat().st_size for p in folder.glob(f"*/{EPISODES_FILE}"))
        assert size <= FOLDER_BUDGET_BYTES, folder
        for name, text in regenerate(folder).items():
            assert _close(text, (folder / name).read_text()), f"{folder.name}/{name}"


def test_a_run_recording_its_policies_one_by_one_counts_once_and_a_rerun_again():
    def look(second, policy, command="bearingrl compare A", commit="abc"):
        return ledger.Look(f"2026-12-24T16:23:{second:02d}+00:00", commit, policy, policy, "", 4000, command)

    one_run = [look(26, "greedy"), look(27, "s0"), look(28, "s1")]  # scored one after another
    assert ledger.count_runs(one_run) == 1
    rerun = [*one_run, look(40, "greedy"), look(41, "s0")]  # the same command again
    assert ledger.count_runs(rerun) == 2
    other = [*one_run, look(50, "s2", command="bearingrl compare B"), look(51, "s3", commit="def")]
    assert ledger.count_runs(other) == 3


def test_a_suite_run_without_groups_removes_an_earlier_runs_group_summary(tmp_path):
    out = tmp_path / "suite"
    base = ["compare", "--eval-set", "suite-v2-val", "--worlds", "default", "--episodes", "4", "--chunk-size", "2",
            "--out", str(out), "--latency-batches", "", "--no-progress", "--no-figures", *SMALL]  # fmt: skip
    assert cli.main([*base, "--policies", "greedy", "--group", "rnd=random:seed={1..2}"]) == 0
    assert (out / "seed_groups_summary.csv").is_file()
    assert cli.main([*base, "--policies", "greedy,random"]) == 0
    assert not (out / "seed_groups_summary.csv").exists()  # it described the earlier run's policies
    assert "Seed groups" not in (out / "summary.md").read_text()
