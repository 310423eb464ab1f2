"""Sweeps on Ray Tune: validation, a tiny sweep with one failing trial, resume, the report.

One local Ray (2 CPUs) is shared by the module; the tiny sweep (2 settings x 2 seeds, 128 frames
each, 4 evaluation episodes) runs once and the tests read what it left.
"""

from __future__ import annotations

import csv
import json
import os
import sys

import pytest
import yaml
from sweep_utils import FAILING, TINY_EVAL, tiny_sweep

from bearingrl.cli import main as bearingrl_main
from bearingrl.sweep import adapter
from bearingrl.sweep.report import CURVES
from bearingrl.sweep.runner import FAIL_ENV, run_trial, validate
from bearingrl.sweep.spec import SHIPPED_DIR, SweepError, load_sweep, parse_sweep

# --------------------------------------------------------------------------- sweep files


def test_grid_crosses_every_setting_with_every_seed_and_names_trials_by_setting_and_seed(tmp_path):
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    names = [t.name for t in spec.trials()]
    assert names == ["s00-seed0", "s00-seed1", "s01-seed0", "s01-seed1"]
    assert spec.trials()[3].overrides[-2:] == ["env.lambda_collision=5.0", "seed=1"]


def test_random_search_gives_every_seed_the_same_drawn_values_and_repeats_with_the_search_seed():
    data = {
        "name": "r",
        "algorithm": "dqn",
        "search": "random",
        "num_samples": 3,
        "seeds": [0, 1],
        "space": {"algo.lr": {"loguniform": [1e-4, 1e-2]}},
    }
    spec = parse_sweep(data)
    trials = spec.trials()
    assert len(trials) == 6
    by_setting: dict[str, set] = {}
    for t in trials:
        by_setting.setdefault(t.setting.id, set()).add(t.setting.values["algo.lr"])
    assert all(len(v) == 1 for v in by_setting.values())
    lrs = [next(iter(v)) for v in by_setting.values()]
    assert len(set(lrs)) == 3 and all(1e-4 <= lr <= 1e-2 for lr in lrs)
    assert [s.values for s in parse_sweep(data).settings()] == [s.values for s in spec.settings()]


def test_seeds_given_on_the_command_line_make_a_sweep_of_their_own_name(tmp_path, capsys):
    from bearingrl.sweep.spec import parse_seeds, with_seeds

    assert (
        parse_seeds("0-4") == [0, 1, 2, 3, 4]
        and parse_seeds("0,2,7") == [0, 2, 7]
        and parse_seeds("0-1,5") == [0, 1, 5]
    )
    for bad in ("a", "1,1", "-1", "", "3-1"):
        with pytest.raises(SweepError, match="--seeds"):
            parse_seeds(bad)
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    five = with_seeds(spec, parse_seeds("0-4"))
    assert five.name == "tiny-seeds0-4" and five.seeds == [0, 1, 2, 3, 4]
    assert [t.name for t in five.trials()][:5] == ["s00-seed0", "s00-seed1", "s00-seed2", "s00-seed3", "s00-seed4"]
    assert with_seeds(spec, [3, 7]).name == "tiny-seeds3_7" and with_seeds(spec, [0, 1], "mine").name == "mine"
    args = ["sweep", "--config", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "out"), "--check"]
    assert bearingrl_main([*args, "--seeds", "0-2"]) == 0
    out = capsys.readouterr().out
    assert "6 trials" in out and "s01-seed2" in out
    assert bearingrl_main([*args, "--name", "x"]) == 2  # a name of its own only with other seeds
    assert "--name goes with --seeds" in capsys.readouterr().err


def test_keys_listed_together_change_together():
    spec = parse_sweep(
        {"name": "z", "algorithm": "dqn", "space": {"task.reward_params.l3, task.reward_loc": [[1.0, 2.5], [5.0, 6.4]]}}
    )
    assert [s.values for s in spec.settings()] == [
        {"task.reward_params.l3": 1.0, "task.reward_loc": 2.5},
        {"task.reward_params.l3": 5.0, "task.reward_loc": 6.4},
    ]


@pytest.mark.parametrize(
    "changes, named",
    [
        ({"spaces": {"seed": [0]}}, "'spaces'"),
        ({"space": {}, "seeds": None}, "varies nothing"),
        ({"space": {"seed": [0, 1]}}, "seeds are a field of their own"),
        ({"seeds": [0, 0]}, "seeds"),
        ({"seeds": [-1]}, "seeds"),
        ({"seeds": "0-4"}, "seeds"),
        ({"space": {"env.lambda_collision": []}}, "'env.lambda_collision'"),
        ({"space": {"algo.lr": {"uniform": [1e-4, 1e-3]}}}, "'algo.lr'"),  # a distribution in a grid search
        ({"evaluation": {"episode": 4}}, "'episode'"),
        ({"evaluation": {**TINY_EVAL, "average": 0}}, "evaluation.average"),
        ({"asha": {"metric": "eval/return_raw"}, "space": {}}, "asha"),
        ({"cpus_per_trial": float("inf")}, "cpus_per_trial"),
        ({"cpus_per_trial": True}, "cpus_per_trial"),
        ({"search": "random", "space": {"algo.lr": {"uniform": [False, True]}}}, "'algo.lr'"),  # bools are not bounds
        ({"search": "random", "space": {"algo.lr": {"uniform": [0.0, float("inf")]}}}, "'algo.lr'"),
        ({"search": "random", "space": {"collector.init_random_frames": {"randint": [True, 5]}}}, "randint"),
    ],
)
def test_bad_sweep_files_fail_with_one_line_naming_the_key(tmp_path, changes, named):
    path = tiny_sweep(tmp_path / "bad.yaml", **changes)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert named in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "space, named",
    [
        ({"algo.not_a_field": [1.0]}, "'algo.not_a_field'"),
        ({"env.n_particles": [100, 0]}, "n_particles"),  # only the second value is invalid
        ({"name": ["x"]}, "'name'"),  # set by the sweep itself
    ],
)
def test_every_trial_config_is_validated_before_anything_runs(tmp_path, capsys, space, named):
    path = tiny_sweep(tmp_path / "bad.yaml", space=space)
    with pytest.raises(SweepError, match=named):
        validate(load_sweep(path), tmp_path / "out" / "tiny" / "trials")
    assert bearingrl_main(["sweep", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    message = capsys.readouterr().err.strip()
    assert named.strip("'") in message and "\n" not in message
    assert not (tmp_path / "out").exists()  # no trial started, nothing written


def test_without_ray_the_sweep_command_says_how_to_install_and_exits_non_zero(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    monkeypatch.setitem(sys.modules, "ray.tune", None)
    code = bearingrl_main(["sweep", "--config", str(tiny_sweep(tmp_path / "s.yaml")), "--out", str(tmp_path)])
    assert code != 0
    assert 'pip install "bearingrl[sweep]"' in capsys.readouterr().err


# --------------------------------------------------------------------------- one trial, no Ray


class Interrupted(Exception):
    pass


def test_a_trial_restarted_after_an_interruption_continues_from_its_last_checkpoint(tmp_path):
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    trials_dir = tmp_path / "trials"
    trial = spec.trials()[0]
    from bearingrl.sweep.runner import trial_context, trial_overrides

    # 192 frames: the evaluation at 128 is an in-training one (the one at the end of the budget is
    # not reported; the final evaluation is)
    overrides = [*trial_overrides(spec, trial, trials_dir), "logger.wandb_mode=disabled", "collector.total_frames=192"]
    context = trial_context(spec, trials_dir)
    seen: list[dict] = []

    def interrupt_at_128(metrics):  # the checkpoint at 64 frames is on disk by then
        seen.append(metrics)
        if metrics.get("frames") == 128 and "done" not in metrics:
            raise Interrupted

    with pytest.raises(Interrupted):
        run_trial(context, {"name": trial.name, "overrides": overrides}, interrupt_at_128)
    reports: list[dict] = []
    run_trial(context, {"name": trial.name, "overrides": overrides}, reports.append)
    attempts = [json.loads(line) for line in (trials_dir / trial.name / "attempts.jsonl").read_text().splitlines()]
    assert attempts[-1]["started_from_frames"] == 64 and attempts[-1]["frames"] == 192
    assert reports[-1]["done"] and reports[-1]["frames"] == 192
    assert [r["frames"] for r in reports[:-1]] == [128]  # 64 came before the interruption; 192 is the final one
    steps = [row[0] for row in csv.reader((trials_dir / trial.name / "csv/scalars/eval/return_raw.csv").open())]
    assert steps == sorted(set(steps), key=float)  # 64 logged once, not again by the resumed attempt


def test_evaluation_average_scores_the_mean_of_each_trials_last_checkpoints(tmp_path):
    from bearingrl.evaluation.compare import evaluate_on_set
    from bearingrl.sweep.runner import trial_context, trial_overrides
    from bearingrl.training import policy_io

    too_many = load_sweep(tiny_sweep(tmp_path / "many.yaml", evaluation={**TINY_EVAL, "average": 3}))
    with pytest.raises(SweepError, match=r"evaluation\.average: trial s00-seed0: needs 3 checkpoints"):
        validate(too_many, tmp_path / "none")  # 128 frames, a checkpoint every 64: two
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml", evaluation={**TINY_EVAL, "average": 2}))
    trials_dir = tmp_path / "trials"
    validate(spec, trials_dir)
    trial = spec.trials()[0]
    overrides = [*trial_overrides(spec, trial, trials_dir), "logger.wandb_mode=disabled"]
    reports: list[dict] = []
    run_trial(trial_context(spec, trials_dir), {"name": trial.name, "overrides": overrides}, reports.append)
    folder = trials_dir / trial.name
    averaged = folder / "policy_avg2.pt"
    saved = json.loads((folder / "evaluation.json").read_text())
    assert saved["policy"] == "policy_avg2.pt"  # named from the trial's folder, which can move
    assert (folder / saved["policy"]).resolve() == averaged.resolve()
    assert torch_load(averaged)["averaged_frames"] == [64, 128]
    assert policy_io.load_policy(averaged).frames == 128
    eval_set = adapter.make_eval_set("v1", TINY_EVAL["env"], 4, None, 4, 5)
    direct = evaluate_on_set(str(averaged), eval_set, latency_batches=(), record_episode=False)
    assert saved["summary"]["return_eq10"]["value"] == pytest.approx(direct.summary["return_eq10"].value)
    mean_weights = policy_io.load_policy(averaged).policy.state_dict()
    last_weights = policy_io.load_policy(folder).policy.state_dict()
    assert any(not bool((mean_weights[k] == v).all()) for k, v in last_weights.items())  # not the last one alone
    assert reports[-1]["done"]


def torch_load(path):
    import torch

    return torch.load(path, weights_only=True)


# --------------------------------------------------------------------------- the tiny sweep on Ray


@pytest.fixture(scope="module")
def ray_local(tmp_path_factory):
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.tune")
    previous = os.environ.get(FAIL_ENV)
    os.environ[FAIL_ENV] = FAILING  # read by the workers, which inherit Ray's environment
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    # a Ray of its own, even while another test process runs a cluster (tests/test_sweep_cluster.py)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield tmp_path_factory.mktemp("sweeps")
    ray.shutdown()
    if previous is None:
        os.environ.pop(FAIL_ENV, None)
    else:
        os.environ[FAIL_ENV] = previous


@pytest.fixture(scope="module")
def first_run(ray_local):
    from bearingrl.sweep.runner import run_sweep

    spec = load_sweep(tiny_sweep(ray_local / "tiny.yaml"))
    outcome = run_sweep(spec, ray_local / "out", verbose=0, log=lambda _: None)
    return spec, outcome


def test_a_tiny_sweep_finishes_every_trial_but_the_failing_one_which_is_retried_then_named(first_run):
    spec, outcome = first_run
    assert sorted(outcome.finished) == ["s00-seed0", "s00-seed1", "s01-seed0"]
    assert list(outcome.failed) == [FAILING] and FAIL_ENV in outcome.failed[FAILING]
    attempts = (outcome.sweep_dir / "trials" / FAILING / "attempts.jsonl").read_text().splitlines()
    assert len(attempts) == spec.max_failures + 1


def test_every_trial_keeps_its_config_checkpoints_csv_and_offline_wandb_run_in_the_sweep_folder(first_run):
    _, outcome = first_run
    for name in outcome.finished:
        trial_dir = outcome.sweep_dir / "trials" / name
        cfg = yaml.safe_load((trial_dir / "config.yaml").read_text())
        setting, seed = name.split("-seed")
        assert cfg["seed"] == int(seed) and cfg["env"]["lambda_collision"] == {"s00": 1.0, "s01": 5.0}[setting]
        assert cfg["logger"]["group"] == "tiny"  # one wandb group per sweep
        assert list((trial_dir / "checkpoints").glob("ckpt_*.pt"))
        assert (trial_dir / "csv" / "scalars" / "eval" / "return_raw.csv").is_file()
        for metric, _ in CURVES:  # every curve the report draws is one the trainer logs
            assert adapter.read_curve(trial_dir, metric) is not None, metric
        assert list((trial_dir / "wandb").glob("offline-run-*"))
        assert json.loads((trial_dir / "evaluation.json").read_text())["episodes"] == TINY_EVAL["episodes"]


def test_the_report_holds_every_finished_trial_names_the_failed_one_and_equals_the_trial_files(first_run, capsys):
    _, outcome = first_run
    code = bearingrl_main(["sweep-report", str(outcome.sweep_dir)])
    assert code == 1  # a trial failed
    report = outcome.sweep_dir / "report"
    md = (report / "table.md").read_text()
    assert FAILING in md.split("## Failed trials")[1]
    rows = {r["setting"]: r for r in csv.DictReader((report / "table.csv").open())}
    assert {k: rows[k]["trials"] for k in rows} == {
        "env.lambda_collision=1": "s00-seed0 s00-seed1",
        "env.lambda_collision=5": "s01-seed0",
    }
    from bearingrl.evaluation.report import fmt
    from bearingrl.stats.metrics import mean_ci

    for setting, trials in (
        ("env.lambda_collision=1", ["s00-seed0", "s00-seed1"]),
        ("env.lambda_collision=5", ["s01-seed0"]),
    ):
        files = [json.loads((outcome.sweep_dir / "trials" / t / "evaluation.json").read_text()) for t in trials]
        for key, stem in (("tracking_error_burn_in_m", "tracking_error_burn_in_m"), ("return_eq10", "return_eq10")):
            values = [f["summary"][key]["value"] for f in files]
            assert rows[setting][stem] == fmt(sum(values) / len(values))
            if len(values) > 1:
                est = mean_ci(values)
                assert rows[setting][f"{stem}_ci_high"] == fmt(est.high)
    assert (report / "tradeoff.png").stat().st_size > 0 and (report / "curves.png").stat().st_size > 0
    trial_lines = [line for line in md.split("## Trials")[1].splitlines() if line.startswith("| s0")]
    assert sorted(line.split(" | ")[0].strip("| ") for line in trial_lines) == ["s00-seed0", "s00-seed1", "s01-seed0"]
    first = json.loads((outcome.sweep_dir / "trials" / "s00-seed0" / "evaluation.json").read_text())
    est = first["summary"]["tracking_error_burn_in_m"]
    (line,) = [line for line in trial_lines if line.startswith("| s00-seed0")]
    assert f"{est['value']:.2f} [{est['ci_low']:.2f}, {est['ci_high']:.2f}]" in line


def test_the_same_sweep_started_again_resumes_without_rerunning_finished_trials(first_run, ray_local):
    from bearingrl.sweep.runner import run_sweep

    spec, outcome = first_run
    trials = outcome.sweep_dir / "trials"
    before = {n: (trials / n / "attempts.jsonl").read_text() for n in outcome.finished}
    stamps = {n: (trials / n / "evaluation.json").stat().st_mtime_ns for n in outcome.finished}
    failed_attempts = len((trials / FAILING / "attempts.jsonl").read_text().splitlines())
    again = run_sweep(spec, ray_local / "out", verbose=0, log=lambda _: None)
    assert again.resumed
    assert sorted(again.finished) == sorted(outcome.finished) and list(again.failed) == [FAILING]
    assert {n: (trials / n / "attempts.jsonl").read_text() for n in outcome.finished} == before
    assert {n: (trials / n / "evaluation.json").stat().st_mtime_ns for n in outcome.finished} == stamps
    # the errored trial is given another go (it fails again: FAIL_ENV still names it)
    assert len((trials / FAILING / "attempts.jsonl").read_text().splitlines()) > failed_attempts


def test_a_changed_sweep_file_under_an_existing_name_is_refused(first_run, ray_local):
    from bearingrl.sweep.runner import run_sweep

    _, outcome = first_run
    changed = load_sweep(tiny_sweep(ray_local / "changed.yaml", max_failures=3))
    with pytest.raises(SweepError, match="max_failures"):
        run_sweep(changed, ray_local / "out", verbose=0, log=lambda _: None)


def test_an_asha_search_runs_end_to_end_and_every_trial_is_finished_or_stopped(ray_local):
    """ASHA on the in-training evaluation: 4 settings x 1 seed, a grace period of one evaluation.
    Every trial ends finished (with its final evaluation) or stopped (without one), none fails,
    and the report lists the stopped ones as unfinished, never in the table."""
    from bearingrl.sweep.runner import run_sweep

    lrs = [1e-4, 3e-4, 1e-3, 3e-3]
    path = tiny_sweep(
        ray_local / "asha.yaml",
        name="asha",
        seeds=[0],
        space={"algo.lr": lrs},
        asha={"metric": "eval/return_raw", "mode": "max", "grace_period_frames": 64, "reduction_factor": 2},
    )
    outcome = run_sweep(load_sweep(path), ray_local / "out", verbose=0, log=lambda _: None)
    names = [f"s{i:02d}-seed0" for i in range(len(lrs))]
    assert not outcome.failed
    assert sorted(outcome.finished + outcome.stopped) == names and outcome.finished
    for name in outcome.stopped:
        assert not (outcome.sweep_dir / "trials" / name / "evaluation.json").exists()
    assert bearingrl_main(["sweep-report", str(outcome.sweep_dir)]) == 0
    rows = list(csv.DictReader((outcome.sweep_dir / "report" / "table.csv").open()))
    assert sorted(t for r in rows for t in r["trials"].split()) == sorted(outcome.finished)
    md = (outcome.sweep_dir / "report" / "table.md").read_text()
    assert all(name in md.split("## Unfinished trials")[1] for name in outcome.stopped)


SHIPPED_SWEEPS = sorted(p.stem for p in SHIPPED_DIR.glob("*.yaml"))


@pytest.mark.parametrize("name", SHIPPED_SWEEPS)
def test_every_shipped_sweep_loads_by_name_and_every_trial_config_is_valid(name, tmp_path):
    """The sweeps behind docs/results.md (``bearingrl sweep --config <name>``) stay runnable:
    each loads by name and every trial's training config and the evaluation set check out."""
    spec = load_sweep(name)
    assert spec.name == name
    resolved = validate(spec, tmp_path / "trials")
    assert len(resolved) == len(spec.trials()) >= 3
    seeds = {cfg["seed"] for cfg in resolved.values()}
    assert len(seeds) >= 2  # every shipped sweep repeats its settings over seeds


def test_a_cluster_that_cannot_be_joined_is_one_error_naming_address_and_nothing_is_written(tmp_path, monkeypatch):
    """``--address`` with no cluster there: a ``SweepError`` naming ``--address``, raised before
    the sweep folder exists (the Ray call is replaced by one that fails as Ray does)."""
    from bearingrl.sweep import runner

    _, tune = runner.import_tune()

    class NoCluster:
        @staticmethod
        def is_initialized() -> bool:
            return False

        @staticmethod
        def init(address=None, **_):
            raise ConnectionError("Could not find any running Ray instance.\nmore detail")

    monkeypatch.setattr(runner, "import_tune", lambda: (NoCluster, tune))
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    with pytest.raises(SweepError, match=r"--address 'auto': no Ray cluster could be joined \(Could not find") as err:
        runner.run_sweep(spec, tmp_path / "out", address="auto", verbose=0, log=lambda _: None)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "out").exists()


def test_a_sweep_saved_before_an_evaluation_key_existed_still_resumes(tmp_path):
    from bearingrl.sweep.runner import _check_same_sweep

    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    saved = spec.to_dict()
    del saved["evaluation"]["average"]  # as sweep.yaml was written before evaluation.average
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(saved))
    assert _check_same_sweep(tmp_path, spec)
    saved["evaluation"]["average"] = 2  # a real change is still refused
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(saved))
    with pytest.raises(SweepError, match="evaluation"):
        _check_same_sweep(tmp_path, spec)


def test_a_sweep_saved_when_seeds_were_a_space_key_still_resumes(tmp_path):
    from bearingrl.sweep.runner import _check_same_sweep

    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    saved = spec.to_dict()
    saved["space"] = {**saved["space"], "seed": saved.pop("seeds")}  # sweep.yaml as it was written then
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(saved))
    assert _check_same_sweep(tmp_path, spec)
    saved["space"]["seed"] = [0, 1, 2]  # other seeds are another sweep
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(saved))
    with pytest.raises(SweepError, match="seeds"):
        _check_same_sweep(tmp_path, spec)


class _FakeRay:
    """Ray already initialised, with ``cpus`` CPUs in all (no Ray process is started)."""

    def __init__(self, cpus: float):
        self.cpus = cpus

    def is_initialized(self) -> bool:
        return True

    def cluster_resources(self) -> dict:
        return {"CPU": self.cpus}


def _with_fake_ray(monkeypatch, cpus: float):
    from bearingrl.sweep import runner

    _, tune = runner.import_tune()
    monkeypatch.setattr(runner, "import_tune", lambda: (_FakeRay(cpus), tune))
    return runner


def test_a_trial_asking_for_more_cpus_than_the_cluster_has_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    runner = _with_fake_ray(monkeypatch, 2.0)
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    with pytest.raises(SweepError, match=r"asks for 4 CPUs a trial, but the Ray cluster has 2 in all"):
        runner.run_sweep(spec, tmp_path / "out", cpus_per_trial=4, verbose=0, log=lambda _: None)
    assert not (tmp_path / "out").exists()


def test_a_storage_folder_under_a_file_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    runner = _with_fake_ray(monkeypatch, 2.0)
    (tmp_path / "afile").write_text("x")
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    with pytest.raises(SweepError, match="--storage .*is a file"):
        runner.run_sweep(spec, tmp_path / "out", storage=str(tmp_path / "afile" / "tune"), verbose=0, log=print)
    assert not (tmp_path / "out").exists()


def test_two_sweeps_into_one_folder_the_second_is_refused_naming_the_holder(tmp_path, monkeypatch):
    from bearingrl.files import FolderLock

    runner = _with_fake_ray(monkeypatch, 2.0)
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    folder = tmp_path / "out" / spec.name
    folder.mkdir(parents=True)
    with FolderLock(folder, "sweep"):  # the first sweep is running
        with pytest.raises(SweepError, match=str(os.getpid())):
            runner.run_sweep(spec, tmp_path / "out", verbose=0, log=lambda _: None)
    assert not (folder / "sweep.yaml").exists() and not (folder / "sweep.json").exists()


def test_the_printed_resume_command_keeps_every_option_that_names_the_sweep():
    import argparse

    from bearingrl.cli.sweep import add_arguments, same_command

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    argv = ["--config", "my sweep.yaml", "--out", "elsewhere", "--seeds", "0-4", "--name", "n5", "--storage", "/mnt/s"]
    line = same_command(parser.parse_args(argv))
    assert line == "bearingrl sweep --config 'my sweep.yaml' --out elsewhere --seeds 0-4 --name n5 --storage /mnt/s"
    assert same_command(parser.parse_args(["--config", "s.yaml"])) == "bearingrl sweep --config s.yaml"


def test_sweep_report_on_a_damaged_index_is_one_line_and_a_damaged_trial_is_named(tmp_path, capsys):
    folder = tmp_path / "sw"
    folder.mkdir()
    (folder / "sweep.json").write_text('{"sweep": {"name": "sw"}, "trials": [')
    assert bearingrl_main(["sweep-report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sweep.json is damaged" in err[0]
    from bearingrl.sweep.report import collect

    trial = {"name": "a-seed0", "setting": "a", "label": "a", "values": {}, "seed": 0}
    (folder / "sweep.json").write_text(json.dumps({"sweep": {"name": "sw"}, "trials": [trial], "states": {}}))
    (folder / "trials" / "a-seed0").mkdir(parents=True)
    (folder / "trials" / "a-seed0" / "evaluation.json").write_text('{"summary": {"x": {"value": ')
    results = collect(folder)
    assert "evaluation.json is damaged" in results.failed["a-seed0"]


@pytest.mark.parametrize("uri", ["nosuch://bucket/sweeps", "s3://bearingrl-no-such-bucket-for-tests/sweeps"])
def test_a_storage_uri_that_cannot_be_reached_is_one_line_before_anything_is_written(tmp_path, monkeypatch, uri):
    runner = _with_fake_ray(monkeypatch, 2.0)
    spec = load_sweep(tiny_sweep(tmp_path / "s.yaml"))
    with pytest.raises(SweepError, match=r"--storage .*(cannot be reached|no answer within)") as err:
        runner.run_sweep(spec, tmp_path / "out", storage=uri, verbose=0, log=lambda _: None)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "out").exists()
