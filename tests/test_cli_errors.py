"""Bad command lines: one line naming the flag, exit status 2, before any work is done.

Every case runs ``bearingrl.cli.main`` with the evaluation and the episode recording replaced
by a function that fails the test, so a case passes only if the error is found first."""

from __future__ import annotations

import pytest
import torch

from bearingrl import cli

TINY = ["--episodes", "1", "--chunk-size", "1", "--set", "n_particles=50", "--set", "horizon=3", "--no-progress"]


def _exit_code(argv: list[str]) -> int:
    """``main``'s return value, or the status of the ``SystemExit`` argparse raises."""
    try:
        return cli.main(argv)
    except SystemExit as done:
        return int(done.code)


@pytest.fixture
def no_work(monkeypatch):
    """Any evaluation, episode recording or latency measurement fails the test."""
    import bearingrl.evaluation.compare as compare
    import bearingrl.evaluation.evaluator as evaluate

    def work(*args, **kwargs):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr(compare, "evaluate_on_set", work)
    monkeypatch.setattr(evaluate, "record_episode", work)
    monkeypatch.setattr(evaluate, "measure_latency", work)


def _assert_usage_error(argv: list[str], flag: str, capsys, *words: str) -> str:
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # one line, no traceback, no usage block
    assert f"argument {flag}" in err, err
    for word in words:
        assert word in err, err
    return err


EVAL_ARG_CASES = [
    (["--set", "n_particles=-5"], "--set", "n_particles"),
    (["--set", "n_particle=100"], "--set", "n_particle"),
    (["--set", "sigma_deg=abc"], "--set", "sigma_deg"),
    (["--set", "sigma_deg"], "--set", "sigma_deg"),
    (["--episodes", "0"], "--episodes", ">= 1"),
    (["--episodes", "-3"], "--episodes", ">= 1"),
    (["--chunk-size", "0"], "--chunk-size", ">= 1"),
    (["--seed", "-1"], "--seed", "[0,"),
    (["--seed", "18446744073709551616"], "--seed", "[0,"),
    (["--eval-set", "nosuchset"], "--eval-set", "nosuchset"),
    (["--latency-batches", "1,0"], "--latency-batches", ">= 1"),
    (["--latency-batches", "a"], "--latency-batches", "integers"),
    (["--latency-batches", "100000000"], "--latency-batches", "[1, 4096]"),  # 250 GB, once the episodes ran
    (["--threads", "0"], "--threads", ">= 1"),
]


@pytest.mark.parametrize(("extra", "flag", "word"), EVAL_ARG_CASES, ids=[" ".join(c[0]) for c in EVAL_ARG_CASES])
@pytest.mark.parametrize("command", ["compare", "evaluate"])
def test_bad_evaluation_arguments_are_one_line_naming_the_flag(command, extra, flag, word, tmp_path, capsys, no_work):
    policy = ["--policies", "random"] if command == "compare" else ["--policy", "random"]
    _assert_usage_error([command, *policy, "--out", str(tmp_path / "out"), *TINY, *extra], flag, capsys, word)
    assert not (tmp_path / "out").exists()  # nothing written either


@pytest.mark.parametrize(
    ("policies", "words"),
    [
        ("random,random", ["unique"]),
        ("", ["no policy"]),
        (",", ["no policy"]),
        ("foo", ["'foo'", "random", "greedy", "pretrained:sac_entropy_shield_avg5", "checkpoint path"]),
        (
            "pretrained:nonexistent",
            ["'nonexistent'", "pretrained:sac_entropy_shield_avg5", "planner", "checkpoint path"],
        ),
        ("runs/none/ckpt_1.pt", ["no such file", "pretrained:sac_entropy_shield_avg5", "random"]),
        ("greedy:K=-1", ["K"]),
        ("greedy:K=100000000", ["K", "[1, 10000]"]),  # once an allocation of terabytes
        ("greedy:bogus=1", ["bogus"]),
        ("random,foo", ["'foo'"]),  # found before 'random' runs
        ("random:seed=2.7", ["seed must be an integer", "2.7"]),  # not quietly 2
        ("greedy:seed=-1", ["seed must be an integer"]),
        ("greedy:K=.inf", ["K", "inf"]),
        ("greedy:K=null", ["K", "None"]),
        ("greedy:K=[1", ["K='[1'", "not a value"]),  # yaml's parser error was a traceback
        ("greedy:K=[1]", ["K", "[1]"]),
        ("greedy:lambdas=[[1]]", ["lambdas", "numbers or words"]),
    ],
)
def test_bad_policy_specs_are_one_line_listing_every_kind_of_spec(policies, words, tmp_path, capsys, no_work):
    argv = ["compare", "--policies", policies, "--out", str(tmp_path / "out"), *TINY]
    _assert_usage_error(argv, "--policies", capsys, *words)


def test_evaluate_takes_exactly_one_policy(tmp_path, capsys, no_work):
    argv = ["evaluate", "--policy", "random,greedy", "--out", str(tmp_path / "o"), *TINY]
    _assert_usage_error(argv, "--policy", capsys, "one policy")


@pytest.mark.parametrize("command", ["compare", "evaluate"])
@pytest.mark.parametrize("where", ["a file", "under a file", "under /dev/null", "read-only"])
def test_an_unwritable_out_is_found_before_the_first_policy_runs(command, where, tmp_path, capsys, no_work):
    (tmp_path / "afile").write_text("not a folder")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    out = {
        "a file": tmp_path / "afile",
        "under a file": tmp_path / "afile" / "out",
        "under /dev/null": "/dev/null/out",
        "read-only": locked / "out",
    }[where]
    if where == "read-only" and _can_write_anyway(locked):
        pytest.skip("running as a user who can write into a read-only folder (root)")
    policy = ["--policies", "random"] if command == "compare" else ["--policy", "random"]
    _assert_usage_error([command, *policy, "--out", str(out), *TINY], "--out", capsys)


def _can_write_anyway(folder) -> bool:
    try:
        (folder / ".probe").write_text("")
    except OSError:
        return False
    (folder / ".probe").unlink()
    return True


RENDER_CASES = [
    (["--seed", "-1"], "--seed"),
    (["--seed", "18446744073709551616"], "--seed"),
    (["--steps", "0"], "--steps"),
    (["--fps", "0"], "--fps"),
    (["--fps", "-4"], "--fps"),
    (["--every", "0"], "--every"),
    (["--out", "ep"], "--out"),
    (["--out", "/dev/null/ep.gif"], "--out"),
    (["--png", "panel.jpg"], "--png"),
    (["--policy", "nosuch"], "--policy"),
    (["--set", "horizon=0"], "--set"),
]


@pytest.mark.parametrize(("extra", "flag"), RENDER_CASES, ids=[" ".join(c[0]) for c in RENDER_CASES])
def test_bad_render_arguments_are_one_line_naming_the_flag(extra, flag, tmp_path, capsys, no_work, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _assert_usage_error(["render", "--policy", "random", "--set", "n_particles=50", *extra], flag, capsys)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- compare --out reuse


def test_a_reused_compare_out_holds_only_the_new_runs_report(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    first = ["compare", "--policies", "random,random:seed=1", "--out", str(out), *TINY, "--latency-batches", "1"]
    assert cli.main(first) == 0
    assert {p.name for p in (out / "policies").iterdir()} == {"random.json", "random_seed_1.json"}
    assert (out / "latency.csv").is_file() and (out / "tradeoff.png").is_file()
    second = ["compare", "--policies", "random", "--out", str(out), *TINY, "--latency-batches", "", "--no-figures"]
    assert cli.main(second) == 0
    expected = [
        ".lock",
        ".report-files",
        "chunks",  # the finished chunks of a set with independent chunks (the default, a v2 set): a resume's cache
        "episodes.csv",
        "notes.txt",
        "paired.csv",
        "policies",
        "table.csv",
        "table.md",
    ]
    assert sorted(p.name for p in out.iterdir()) == expected  # .lock: the one-writer lock; .report-files: its list
    assert [p.name for p in (out / "policies").iterdir()] == ["random.json"]
    assert (out / "notes.txt").read_text() == "mine"  # files the report did not write stay
    rows = (out / "table.csv").read_text().splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == ["random"]


def test_compare_never_replaces_files_it_did_not_write(tmp_path, capsys):
    """A folder with a user's latency.csv and policies/access.json (no report of ours there) is
    refused before any work, and so is one whose policies is a symlink; nothing changes."""
    import os

    out = tmp_path / "out"
    (out / "policies").mkdir(parents=True)
    (out / "latency.csv").write_text("the user's timings")
    (out / "policies" / "access.json").write_text("{}")
    argv = ["compare", "--policies", "random", "--out", str(out), *TINY]
    assert cli.main(argv) == 2
    assert "did not write" in capsys.readouterr().err
    assert (out / "latency.csv").read_text() == "the user's timings" and (out / "policies" / "access.json").exists()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep.json").write_text("{}")
    other = tmp_path / "other"
    other.mkdir()
    os.symlink(elsewhere, other / "policies")
    assert cli.main(["compare", "--policies", "random", "--out", str(other), *TINY]) == 2
    assert "symlink" in capsys.readouterr().err
    assert (elsewhere / "keep.json").exists()


# --------------------------------------------------------------------------- export


@pytest.fixture
def policy_file(tmp_path):
    """A small exported policy (a shipped learner) to export from."""
    from bearingrl.training.policy_io import pretrained_path

    path = tmp_path / "policy.pt"
    path.write_bytes(pretrained_path("sac_entropy_shield_avg5").read_bytes())
    return path


def test_export_never_overwrites_the_training_checkpoint_it_reads(tmp_path, policy_file, capsys):
    checkpoint = tmp_path / "run" / "checkpoints" / "ckpt_0000000512.pt"
    checkpoint.parent.mkdir(parents=True)
    checkpoint.write_bytes(policy_file.read_bytes())
    before = checkpoint.read_bytes()
    for extra in ([], ["--force"]):
        argv = ["export", str(tmp_path / "run"), str(checkpoint), *extra]
        _assert_usage_error(argv, "out", capsys, "refusing to overwrite the training checkpoint")
    assert checkpoint.read_bytes() == before


def test_export_replaces_an_existing_file_only_with_force(tmp_path, policy_file, capsys):
    out = tmp_path / "exists.pt"
    out.write_text("keep me")
    _assert_usage_error(["export", str(policy_file), str(out)], "out", capsys, "--force")
    assert out.read_text() == "keep me"
    assert cli.main(["export", str(policy_file), str(out), "--force"]) == 0
    assert torch.load(out, weights_only=True)["format"] == "bearingrl-policy-1"


@pytest.mark.parametrize("content", ["readme", "wrong format", "missing keys", "empty"])
def test_export_of_a_file_that_is_not_a_policy_is_one_line(content, tmp_path, capsys):
    source = tmp_path / "source.pt"
    if content == "readme":
        source.write_text("# README\nnot a checkpoint\n")
    elif content == "wrong format":
        torch.save({"format": "something else", "weights": torch.zeros(2)}, source)
    elif content == "missing keys":
        torch.save({"format": "bearingrl-policy-1", "policy": {}}, source)
    else:
        source.write_bytes(b"")
    _assert_usage_error(["export", str(source), str(tmp_path / "out.pt")], "checkpoint", capsys, str(source))
    assert not (tmp_path / "out.pt").exists()


def test_export_to_an_unwritable_place_is_one_line(policy_file, capsys):
    _assert_usage_error(["export", str(policy_file), "/dev/null/out.pt"], "out", capsys)


def test_export_writes_a_loadable_policy(tmp_path, policy_file):
    out = tmp_path / "sub" / "dqn.pt"
    assert cli.main(["export", str(policy_file), str(out)]) == 0
    written, source = torch.load(out, weights_only=True), torch.load(policy_file, weights_only=True)
    assert written["frames"] == source["frames"] and written["name"] == source["name"]


def test_export_with_a_shield_changes_only_the_shield_the_policy_runs_with(tmp_path, policy_file):
    from bearingrl.training.policy_io import load_policy

    out = tmp_path / "strict.pt"
    assert cli.main(["export", str(policy_file), str(out), "--shield", "threshold=0.005,d=20"]) == 0
    written, source = torch.load(out, weights_only=True), torch.load(policy_file, weights_only=True)
    source_shield = source["config"]["task"]["shield"]  # a shipped file: the distance's older name
    assert written["config"]["task"]["shield"] == {
        **{("distance_m" if k == "safe_distance_m" else k): v for k, v in source_shield.items()},
        "threshold": 0.005,
        "distance_m": 20,
    }
    assert {k: v for k, v in written["config"].items() if k != "task"} == {
        k: v for k, v in source["config"].items() if k != "task"
    }
    assert all(torch.equal(written["policy"][k], v) for k, v in source["policy"].items())
    shield = load_policy(out).config.task.shield
    assert (shield.enabled, shield.mode, shield.threshold, shield.distance_m) == (True, "mask", 0.005, 20)


@pytest.mark.parametrize(
    ("value", "named"),
    [("threshold=1.5", "ShieldConfig.threshold"), ("radius=3", "with key in"), ("d=-1", "ShieldConfig.distance_m")],
)
def test_export_refuses_a_bad_shield_before_writing(tmp_path, policy_file, capsys, value, named):
    out = tmp_path / "bad.pt"
    assert cli.main(["export", str(policy_file), str(out), "--shield", value]) == 2
    err = capsys.readouterr().err
    assert "--shield" in err and named in err and not out.exists()


def test_a_reused_evaluate_out_holds_only_the_new_runs_result(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.json").write_text('{"mine": true}')
    assert cli.main(["evaluate", "--policy", "random:seed=1", "--out", str(out), *TINY, "--latency-batches", ""]) == 0
    assert (out / "random_seed_1.json").is_file()
    assert cli.main(["evaluate", "--policy", "random", "--out", str(out), *TINY, "--latency-batches", ""]) == 0
    expected = [".report-files", "episodes.csv", "notes.json", "random.json", "table.csv", "table.md"]
    assert sorted(p.name for p in out.iterdir()) == expected
    assert (out / "notes.json").read_text() == '{"mine": true}'  # not a result file: it stays
    rows = (out / "table.csv").read_text().splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == ["random"]


BENCH_CASES = [
    (["env", "--min-time", "nan"], "--min-time"),
    (["env", "--min-time", "-0.5"], "--min-time"),
    (["env", "--reps", "0"], "--reps"),
    (["env", "--warmup", "-1"], "--warmup"),
    (["greedy", "--samples", "0"], "--samples"),
    (["greedy", "--min-time", "-1"], "--min-time"),
    (["update", "--inner", "0"], "--inner"),
    (["planners", "--reps", "0"], "--reps"),
    (["train", "--frames", "0"], "--frames"),
    (["sanity", "--seeds", "-1"], "--seeds"),
    (["backends", "--threads", "0"], "--threads"),
]


@pytest.mark.parametrize(("extra", "flag"), BENCH_CASES, ids=[" ".join(c[0]) for c in BENCH_CASES])
def test_bad_bench_options_are_one_line_naming_the_flag(extra, flag, capsys):
    _assert_usage_error(["bench", *extra], flag, capsys)


@pytest.mark.parametrize("command", ["compare", "evaluate"])
def test_beliefs_too_large_for_this_machine_are_refused_before_any_work(command, tmp_path, capsys, no_work):
    policy = ["--policies", "random"] if command == "compare" else ["--policy", "random"]
    argv = [command, *policy, "--out", str(tmp_path / "out"), "--set", "n_particles=10000000", "--chunk-size", "250"]
    _assert_usage_error(argv, "--set", capsys, "n_particles=10,000,000", "GiB of beliefs")
    assert not (tmp_path / "out").exists()


def test_a_file_size_limit_is_one_line_and_the_same_command_then_finishes(tmp_path):
    import os
    import resource
    import subprocess
    import sys

    out = tmp_path / "out"
    argv = [sys.executable, "-m", "bearingrl.cli", "compare", "--eval-set", "v2val_default", "--policies", "random",
            "--episodes", "4", "--chunk-size", "2", "--set", "n_particles=50", "--set", "horizon=12",
            "--latency-batches", "", "--no-figures", "--no-progress", "--out", str(out)]  # fmt: skip

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    limited = subprocess.run(argv, preexec_fn=limit, capture_output=True, text=True, env=env, timeout=300)
    assert limited.returncode == 1, limited.stderr[-2000:]
    lines = [line for line in limited.stderr.splitlines() if line.strip() and "Warning" not in line]
    assert len(lines) == 1 and "file-size limit" in lines[0] and "finished chunks are kept" in lines[0], lines
    from bearingrl import cli

    assert cli.main(argv[3:]) == 0  # the same command, without the limit (in this process)
    assert (out / "table.csv").is_file()
