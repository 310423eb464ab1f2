"""The scenario suite: the packaged sets (v1, noisy, fast, front_back) and
``bearingrl compare --eval-set suite`` (one report per scenario, the summary table, a policy
that cannot run on one scenario reported in its row)."""

from __future__ import annotations

import csv
import json

import pytest

from bearingrl import cli
from bearingrl.config import to_dict
from bearingrl.evaluation.eval_set import load_eval_set
from bearingrl.evaluation.suite import SUITE_SETS, load_suite
from bearingrl.policies import PLANNERS, RandomPolicy
from bearingrl.training.config import load_train_config

# What each scenario changes in v1's world (docs/evaluation.md, "The scenario suite").
CHANGES = {"noisy": {"sigma_deg": 10.0}, "fast": {"target_speed_mps": 2.5}, "front_back": {"sensor": "front_back"}}
SMALL = ["--set", "n_particles=200", "--set", "bins=20", "--set", "obs_bins=10", "--set", "horizon=22"]


def test_the_suite_is_v1_and_the_three_scenarios():
    assert SUITE_SETS == ("v1", "noisy", "fast", "front_back")
    assert [s.name for s in load_suite()] == list(SUITE_SETS)


@pytest.mark.parametrize("name", sorted(CHANGES))
def test_a_scenario_differs_from_v1_only_in_its_world_change_and_seed(name):
    v1, scenario = load_eval_set("v1").to_dict(), load_eval_set(name).to_dict()
    v1_env, env = v1.pop("env"), scenario.pop("env")
    assert {k for k in env if env[k] != v1_env[k]} == set(CHANGES[name])
    assert all(env[k] == v for k, v in CHANGES[name].items())
    assert {k for k in scenario if scenario[k] != v1[k]} == {"name", "description", "seed"}
    assert scenario["name"] == name and scenario["episodes"] == 100
    assert load_eval_set(name).env.p_correct == 0.9  # the front/back sensor's p (the default)


def test_every_set_of_the_suite_has_its_own_seed_unseen_in_training():
    seeds = [s.seed for s in load_suite()]
    assert len(set(seeds)) == len(seeds)
    # A training run evaluates on seed + eval.seed_offset; the shipped configs and sweeps use seeds 0-2.
    training = {
        cfg.seed + k + cfg.eval.seed_offset for cfg in map(load_train_config, ("dqn", "ddpg", "td3")) for k in range(3)
    }
    training |= {cfg.seed + k for cfg in map(load_train_config, ("dqn", "ddpg", "td3")) for k in range(3)}
    assert not set(seeds) & training


def test_suite_changes_apply_to_every_set():
    sets = load_suite({"n_particles": 300}, episodes=4, chunk_size=None)
    assert all(s.env.n_particles == 300 and s.episodes == 4 and s.chunk_size == 50 for s in sets)
    assert [s.env.sigma_deg for s in sets] == [5.0, 10.0, 5.0, 5.0]


def _suite(out, policies="random,greedy:K=1", extra=()):
    argv = [
        "compare",
        "--eval-set",
        "suite",
        "--policies",
        policies,
        "--episodes",
        "2",
        "--chunk-size",
        "2",
        "--latency-batches",
        "1",
        "--no-progress",
        "--out",
        str(out),
        *SMALL,
        *extra,
    ]
    return cli.main(argv)


def _summary(out) -> list[dict[str, str]]:
    with open(out / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_compare_suite_writes_every_table_and_the_summary(tmp_path):
    assert _suite(tmp_path) == 0
    for name in SUITE_SETS:
        for file in ("table.md", "table.csv", "episodes.csv", "latency.csv", "episodes.png", "tradeoff.png"):
            assert (tmp_path / name / file).is_file(), f"{name}/{file}"
        policy = json.loads((tmp_path / name / "policies" / "greedy_K_1.json").read_text())
        expected = {**to_dict(load_eval_set(name).env), "n_particles": 200, "bins": 20, "obs_bins": 10, "horizon": 22}
        assert policy["env"] == expected  # each policy ran in the scenario's world
        table = list(csv.DictReader(open(tmp_path / name / "table.csv", newline="")))
        assert [r["policy"] for r in table] == ["random", "greedy:K=1"]
    rows = _summary(tmp_path)
    expected = [(s, p) for s in SUITE_SETS for p in ("random", "greedy:K=1")]
    assert [(r["scenario"], r["policy"]) for r in rows] == expected
    assert all(r["status"] == "ok" and r["episodes"] == "2" and r["note"] == "" for r in rows)
    # The summary repeats each scenario table's numbers.
    for row in rows:
        table = {r["policy"]: r for r in csv.DictReader(open(tmp_path / row["scenario"] / "table.csv", newline=""))}
        for column in ("tracking_error_burn_in_m", "tracking_error_burn_in_m_ci_low", "return_eq10"):
            assert row[column] == table[row["policy"]][column]
    md = (tmp_path / "summary.md").read_text()
    assert all(f"| {s} | 2 | {load_eval_set(s).seed} |" in md for s in SUITE_SETS)
    assert md.count("| greedy:K=1 | 2 |") == 4


class NoFrontBack(RandomPolicy):
    """A planner that cannot act on the front/back sensor's world."""

    def forward(self, td):
        if self.config.sensor == "front_back":
            raise ValueError("needs bearings")
        return super().forward(td)


def test_a_policy_that_cannot_run_on_a_scenario_gets_a_row_that_says_so(tmp_path, monkeypatch):
    monkeypatch.setitem(PLANNERS, "no_front_back", NoFrontBack)
    assert _suite(tmp_path, "random,no_front_back", ["--no-figures"]) == 1
    rows = {(r["scenario"], r["policy"]): r for r in _summary(tmp_path)}
    assert len(rows) == 8
    failed = rows[("front_back", "no_front_back")]
    assert failed["status"] == "failed" and "needs bearings" in failed["note"]
    assert failed["tracking_error_burn_in_m"] == "" and failed["episodes"] == "0"
    assert all(r["status"] == "ok" for key, r in rows.items() if key != ("front_back", "no_front_back"))
    assert "needs bearings" in (tmp_path / "summary.md").read_text()
    assert "needs bearings" in (tmp_path / "front_back" / "table.md").read_text()


def test_a_spec_that_runs_on_no_scenario_or_a_seed_is_a_usage_error(tmp_path, capsys):
    assert _suite(tmp_path / "a", "random,greedy:K=0") == 2
    assert "--policies" in capsys.readouterr().err and not (tmp_path / "a" / "summary.csv").exists()
    assert _suite(tmp_path / "b", extra=["--seed", "3"]) == 2
    assert "--seed" in capsys.readouterr().err and not (tmp_path / "b").exists()
