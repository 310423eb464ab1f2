"""``compare --workers N``: the chunks of a set with independent chunks run on worker processes,
and the tables written from them equal a one-process run's."""

from __future__ import annotations

import dataclasses

import pytest

from bearingrl import cli
from bearingrl.evaluation import evaluator as evaluate_module
from bearingrl.evaluation.eval_set import load_eval_set
from bearingrl.evaluation.parallel import fill_chunk_caches, missing_chunks
from bearingrl.evaluation.policy_spec import prepare_policy

SPECS = ["greedy:K=1", "random", "mcts:iterations=2:depth=2:particles=40"]
SMALL = ["--set", "horizon=30", "--set", "n_particles=300"]
REPORT = ("table.csv", "episodes.csv", "paired.csv")


def _small_set():
    base = load_eval_set("v2val_front_back")
    env = dataclasses.replace(base.env, horizon=30, n_particles=300)
    return dataclasses.replace(base, episodes=6, chunk_size=2, env=env)


def _compare(out, workers: int, *extra: str) -> int:
    argv = ["compare", "--eval-set", "v2val_front_back", "--episodes", "6", "--chunk-size", "2", *SMALL]
    argv += ["--policies", ",".join(SPECS), "--latency-batches", "", "--no-figures", "--no-progress"]
    return cli.main([*argv, "--workers", str(workers), "--out", str(out), *extra])


def _no_chunk_here(monkeypatch):
    """Break the calling process's chunk runner: every chunk must come from a worker."""

    def broken(*args, **kwargs):
        raise AssertionError("a chunk ran in the calling process")

    monkeypatch.setattr(evaluate_module, "_run_chunk", broken)


def test_two_workers_write_the_tables_of_one_process(tmp_path, monkeypatch):
    assert _compare(tmp_path / "one", 1) == 0
    _no_chunk_here(monkeypatch)
    assert _compare(tmp_path / "two", 2) == 0
    for name in REPORT:
        assert (tmp_path / "two" / name).read_text() == (tmp_path / "one" / name).read_text(), name
    for slug in ("greedy_K_1", "random"):
        assert len(list((tmp_path / "two" / "chunks" / slug).glob("chunk*.npz"))) == 3
    # the workers left no chunk for the comparison after them (which ran none itself: it would have failed)
    assert missing_chunks(SPECS, _small_set(), tmp_path / "two" / "chunks") == []


def test_missing_chunks_are_those_not_stored_of_policies_named_by_a_spec(tmp_path):
    eval_set = _small_set()
    folder = tmp_path / "chunks"
    tasks = missing_chunks(["greedy:K=1", "random"], eval_set, folder)
    assert [(t.spec, t.index) for t in tasks] == [(s, i) for s in ("greedy:K=1", "random") for i in range(3)]
    assert [t.frames for t in tasks] == [True, False, False] * 2  # the figure episode, as a serial run
    assert fill_chunk_caches(tasks[:2], workers=2, progress=False) == []
    assert [(t.spec, t.index) for t in missing_chunks(["greedy:K=1", "random"], eval_set, folder)] == [
        ("greedy:K=1", 2),
        *[("random", i) for i in range(3)],
    ]
    # A module handed over in Python has no fingerprint: it stays with the calling process.
    module = dataclasses.replace(prepare_policy("random", eval_set.env), fingerprint="")
    assert missing_chunks([module], eval_set, folder) == []
    # v1's sets run one policy through every chunk: nothing for the workers.
    assert missing_chunks(["random"], load_eval_set("v1"), folder) == []


def test_a_policy_failing_in_a_worker_is_reported_and_its_chunk_left_to_the_comparison(tmp_path):
    eval_set = _small_set()
    (task,) = missing_chunks(["random"], eval_set, tmp_path)[:1]
    broken = dataclasses.replace(task, size=0)  # no env of zero episodes
    lines = []
    failures = fill_chunk_caches([broken], workers=2, progress=False, log=lines.append)
    assert len(failures) == 1 and failures[0].startswith("random: chunk 0: ")
    assert lines[-1] == f"error: {failures[0]}"
    assert missing_chunks(["random"], eval_set, tmp_path)[0].index == 0


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_the_worker_count_is_checked(workers):
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        fill_chunk_caches([], workers)


def test_compare_refuses_workers_for_sets_whose_chunks_depend_on_each_other(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["compare", "--eval-set", "v1", "--policies", "random", "--workers", "2", "--out", str(out)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "argument --workers:" in err and "v1" in err and not out.exists()
    with pytest.raises(SystemExit) as parse_error:  # argparse's own check of the type
        cli.main(["compare", "--policies", "random", "--workers", "0", "--out", str(out)])
    assert parse_error.value.code == 2 and "argument --workers: the value must be an integer >= 1" in (
        capsys.readouterr().err
    )


def test_a_suite_with_two_workers_writes_the_summary_of_one_process(tmp_path, monkeypatch):
    def suite(out, workers):
        argv = ["compare", "--eval-set", "suite-v2-val", "--worlds", "default,front_back", "--episodes", "4"]
        argv += ["--chunk-size", "2", *SMALL, "--policies", "greedy:K=1,random", "--latency-batches", ""]
        argv += ["--no-figures", "--no-progress", "--workers", str(workers), "--out", str(out)]
        return cli.main(argv)

    assert suite(tmp_path / "one", 1) == 0
    _no_chunk_here(monkeypatch)
    assert suite(tmp_path / "two", 2) == 0
    for name in ("summary.csv", "paired_summary.csv", "v2val_default/episodes.csv", "v2val_front_back/episodes.csv"):
        assert (tmp_path / "two" / name).read_text() == (tmp_path / "one" / name).read_text(), name
