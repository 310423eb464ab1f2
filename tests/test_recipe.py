"""``bearingrl recipe``: every seed trained, the choice made on validation, every seed tested."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from bearingrl import cli, recipe
from bearingrl.evaluation.ledger import LEDGER_ENV, read_ledger
from bearingrl.recipe import Recipe, RecipeRun, load_recipe, run_recipe

SMALL_WORLD = {"n_particles": 200, "horizon": 22}  # the shipped policies read 25 x 25 grids
POLICIES = Path(__file__).resolve().parents[1] / "bearingrl" / "data" / "policies"


def test_every_shipped_recipe_loads_and_names_a_shipped_config():
    from bearingrl.training.config import load_train_config_sources

    names = sorted(p.stem for p in recipe.RECIPES.glob("*.yaml"))
    assert "sac_entropy_shield" in names
    for name in names:
        r = load_recipe(name)
        assert len(r.seeds) >= 3
        load_train_config_sources(r.algorithm, r.config, [])  # the config exists and builds


@pytest.mark.parametrize(
    "change, words",
    [
        ({"seeds": [1]}, "two or more"),
        ({"seeds": [1, 1]}, "distinct"),
        ({"algorithm": "ppo"}, "algorithm must be"),
        ({"test": "suite-v9"}, "test must be"),
        ({"average": 0}, "average"),
    ],
)
def test_a_bad_recipe_is_refused_naming_the_field(change, words):
    fields = {"name": "x", "algorithm": "sac", "config": "sac", "seeds": (0, 1), "worlds": ("default",)}
    fields.update({k: tuple(v) if isinstance(v, list) else v for k, v in change.items()})
    with pytest.raises(ValueError, match=words):
        Recipe(**fields)


def test_a_recipe_file_with_an_unknown_key_is_refused(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text("algorithm: sac\nconfig: sac\nseeds: [0, 1]\nworlds: [default]\nlearning_rate: 3\n")
    with pytest.raises(ValueError, match="unknown keys"):
        load_recipe(str(path))
    with pytest.raises(ValueError, match="shipped recipes"):
        load_recipe("no_such_recipe")


def _run(tmp_path, seeds=(0, 1), workers=2):
    r = Recipe(name="t", algorithm="sac", config="sac", seeds=tuple(seeds), worlds=("default",), average=1)
    return RecipeRun(r, tmp_path / "out", workers, (), {"episodes": 2, "chunk_size": 2}, dict(SMALL_WORLD),
                     log=lambda line: None, figures=False, latency_batches=())  # fmt: skip


def test_the_train_stage_runs_the_seeds_side_by_side_and_exports_each(tmp_path, monkeypatch):
    run = _run(tmp_path, seeds=(0, 1, 2))
    stamps = tmp_path / "stamps"
    stamps.mkdir()
    # each "training" writes its start and end times; two may overlap, never three (workers = 2)
    script = "import sys, time; open(sys.argv[1], 'w').write(f'{time.time()} '); time.sleep(1.0); " \
             "open(sys.argv[1], 'a').write(f'{time.time()}')"  # fmt: skip
    monkeypatch.setattr(
        recipe, "_train_command", lambda r, seed: [sys.executable, "-c", script, str(stamps / f"{seed}")]
    )
    exported = []
    monkeypatch.setattr(recipe, "_export", lambda r, seed: (exported.append(seed), r.policy_file(seed).touch()))
    for seed in run.recipe.seeds:
        run.seed_dir(seed).mkdir(parents=True)
    recipe.train_seeds(run)
    assert sorted(exported) == [0, 1, 2]
    spans = [tuple(map(float, (stamps / f"{s}").read_text().split())) for s in (0, 1, 2)]
    overlaps = sum(1 for a in spans for b in spans if a < b and a[0] < b[1] and b[0] < a[1])
    assert overlaps >= 1  # two ran at once
    most = max(sum(1 for s in spans if s[0] <= t < s[1]) for t in (x for span in spans for x in span))
    assert most <= 2
    exported.clear()
    recipe.train_seeds(run)  # every seed has its policy: nothing runs again
    assert exported == []


def test_a_failing_seed_is_named_with_its_log_and_the_others_are_stopped(tmp_path, monkeypatch):
    run = _run(tmp_path, seeds=(0, 1))
    commands = {
        0: [sys.executable, "-c", "import sys; sys.exit(3)"],
        1: [sys.executable, "-c", "import time; time.sleep(60)"],
    }
    monkeypatch.setattr(recipe, "_train_command", lambda r, seed: commands[seed])
    monkeypatch.setattr(recipe, "_export", lambda r, seed: None)
    with pytest.raises(RuntimeError, match=r"seed 0 stopped with status 3; see .*s0\.log"):
        recipe.train_seeds(run)


def test_validation_chooses_a_seed_and_the_test_scores_every_seed(tmp_path, monkeypatch):
    monkeypatch.setenv(LEDGER_ENV, str(tmp_path / "ledger"))
    run = _run(tmp_path, workers=1)  # the suites in this process (tests/test_parallel_compare.py has workers)
    for seed, name in zip(run.recipe.seeds, ("sac_entropy_shield_avg5", "sac_entropy_shield_front_back_avg5")):
        run.seed_dir(seed).mkdir(parents=True)
        shutil.copyfile(POLICIES / f"{name}.pt", run.policy_file(seed))
    with pytest.raises(ValueError, match="no choice yet"):
        run_recipe(run, ["test"])
    choice = run_recipe(run, ["validate", "test"])
    saved = json.loads((run.out / "choice.json").read_text())
    assert saved["chosen_seed"] == choice["chosen_seed"] in (0, 1)
    sums = {int(s): v["sum_d_mean_error"] for s, v in saved["seeds"].items()}
    pool = [int(s) for s, v in saved["seeds"].items() if v["near_collisions_no_worse"]] or list(sums)
    assert choice["chosen_seed"] == min(pool, key=sums.get)
    report = (run.out / "recipe.md").read_text()
    assert "## validation (suite-v2-val)" in report and "## test (suite-v2)" in report
    assert "mean over 2 seeds" in report and "the chosen network" in report
    looks = read_ledger(tmp_path / "ledger" / "v2_default.csv")  # the test set's looks, not validation's
    assert sorted(k.policy for k in looks) == sorted(["greedy", *run.members()])
    assert not (tmp_path / "ledger" / "v2val_default.csv").exists()


def test_the_command_refuses_a_bad_stage_before_any_work(tmp_path, capsys):
    assert cli.main(["recipe", "sac_entropy_shield", "--stages", "train,fly", "--out", str(tmp_path / "o")]) == 2
    assert "--stages" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert cli.main(["recipe", "--list"]) == 0
    assert "sac_entropy_shield:" in capsys.readouterr().out


def test_a_stage_whose_folder_another_process_writes_is_one_line_and_no_work(tmp_path, capsys):
    from bearingrl.files import FolderLock

    out = tmp_path / "o"
    for seed in load_recipe("sac_entropy_shield").seeds:
        (out / "seeds" / f"s{seed}").mkdir(parents=True)
        shutil.copyfile(POLICIES / "sac_entropy_shield_avg5.pt", out / "seeds" / f"s{seed}" / "policy_avg5.pt")
    (out / "validation").mkdir()
    lock = FolderLock(out / "validation", "output folder").acquire()  # another compare writing there
    try:
        argv = ["recipe", "sac_entropy_shield", "--stages", "validate", "--out", str(out)]
        assert cli.main(argv) == 1
    finally:
        lock.release()
    printed = capsys.readouterr()
    assert "in use by another process" in printed.out and "Traceback" not in printed.out + printed.err
    assert sorted(p.name for p in (out / "validation").iterdir()) == [".lock"]


def test_the_plan_names_every_step_as_a_command_and_marks_the_seeds_already_trained(tmp_path):
    from bearingrl.cli import build_parser

    run = _run(tmp_path, seeds=(0, 1, 2))
    run.policy_file(1).parent.mkdir(parents=True)
    run.policy_file(1).touch()
    lines = recipe.plan(run)
    assert [line.split(":")[0] for line in lines if line.startswith("train")] == [f"train seed {s}" for s in (0, 1, 2)]
    assert f"train seed 1: done ({run.policy_file(1)})" in lines
    steps = [line for line in lines if line.startswith(("train seed 0", "validate", "test"))]
    commands = [line[line.index(": bearingrl ") + 2 :] for line in steps]
    import shlex

    for command in commands:  # each one parses as the bearingrl command it names
        argv = shlex.split(command)[1:]
        assert build_parser().parse_args(argv).command == argv[0]
    assert recipe.plan(run, ("test",)) == [lines[-1]]
