"""A sweep over several machines, on this one: Ray's ``cluster_utils.Cluster`` starts a head and
two worker nodes, each a raylet of its own with its own CPUs. The tiny sweep's four trials spread
over the two workers; once every trial has its first checkpoint in Tune's storage, one worker
node is killed. The sweep must still finish every trial exactly once, the killed node's trials
continuing from their checkpoints on the other node, with the same report as a one-node run of
the same seeds. The trials' folders reach the driver only through the storage folder
(``--storage``): they work in scratch folders of their own.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest
from sweep_utils import tiny_sweep

from bearingrl.cli import main as bearingrl_main
from bearingrl.sweep.runner import FAIL_ENV, HOLD_ENV, run_sweep, run_trial, trial_context, trial_overrides
from bearingrl.sweep.spec import load_sweep

pytestmark = pytest.mark.slow

TRIALS = ["s00-seed0", "s00-seed1", "s01-seed0", "s01-seed1"]


def quiet(_: str) -> None:
    pass


def report_rows(sweep_dir: Path) -> list[dict[str, str]]:
    assert bearingrl_main(["sweep-report", str(sweep_dir)]) == 0
    return list(csv.DictReader((sweep_dir / "report" / "table.csv").open()))


def summaries(sweep_dir: Path) -> dict[str, dict]:
    return {t: json.loads((sweep_dir / "trials" / t / "evaluation.json").read_text())["summary"] for t in TRIALS}


def attempts(sweep_dir: Path, trial: str) -> list[dict]:
    return [json.loads(line) for line in (sweep_dir / "trials" / trial / "attempts.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def ray_modules(monkeypatch_module):
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.tune")
    monkeypatch_module.setenv("RAY_USAGE_STATS_ENABLED", "0")
    monkeypatch_module.delenv(FAIL_ENV, raising=False)  # no trial fails on purpose here
    assert not ray.is_initialized()
    return ray


@pytest.fixture(scope="module")
def one_node(three_nodes, tmp_path_factory):
    """The reference: the same trials on one machine, one after another in this process (the
    trial function Ray runs, without Ray), reported as the cluster's sweep is. The sweep's folder."""
    outcome = three_nodes[0]
    root = tmp_path_factory.mktemp("one-node")
    spec = load_sweep(tiny_sweep(root / "tiny.yaml"))
    sweep_dir = root / spec.name
    trials_dir = sweep_dir / "trials"
    context = trial_context(spec, trials_dir)
    for trial in spec.trials():
        run_trial(context, {"name": trial.name, "overrides": trial_overrides(spec, trial, trials_dir)}, quiet)
    for name in ("sweep.yaml", "sweep.json"):  # what the sweep ran and which trials finished
        shutil.copyfile(outcome.sweep_dir / name, sweep_dir / name)
    return sweep_dir


@pytest.fixture(scope="module")
def three_nodes(ray_modules, tmp_path_factory, monkeypatch_module):
    """The sweep on a head (no CPUs for trials) and two 2-CPU workers, one killed mid-sweep."""
    from ray.cluster_utils import Cluster

    ray = ray_modules
    root = tmp_path_factory.mktemp("cluster")
    hold = root / "hold"
    hold.mkdir()
    monkeypatch_module.setenv(HOLD_ENV, str(hold))  # the raylets' workers inherit it
    cluster = Cluster(
        initialize_head=True,
        head_node_args={
            "num_cpus": 0,
            "include_dashboard": False,
            "_system_config": {"health_check_period_ms": 500, "health_check_failure_threshold": 4},
        },
    )
    workers = [cluster.add_node(num_cpus=2) for _ in range(2)]
    ray.init(address=cluster.address, log_to_driver=False)
    ids = {w.node_id for w in workers}
    spec = load_sweep(tiny_sweep(root / "tiny.yaml"))
    storage = root / "storage"  # what a shared file system or an s3:// URI would be on a real cluster
    box: dict = {}

    def sweep() -> None:
        try:
            box["outcome"] = run_sweep(spec, root / "out", storage=str(storage), verbose=0, log=quiet)
        except BaseException as err:  # noqa: BLE001 - handed to the test below
            box["error"] = err

    driver = threading.Thread(target=sweep, daemon=True)
    driver.start()
    deadline = time.monotonic() + 600  # a loaded machine starts four torch workers slowly
    while len(list(hold.glob("*@*"))) < len(TRIALS) and driver.is_alive() and time.monotonic() < deadline:
        time.sleep(0.2)
    # and the driver has taken each trial's checkpoint in (a node lost before that would lose
    # it: the trial's result.json in the storage gets the row once the driver has it)
    while not all(_driver_has_checkpoint(storage / spec.name / t) for t in TRIALS) and time.monotonic() < deadline:
        time.sleep(0.2)
    ready = len(list(hold.glob("*@*"))) == len(TRIALS) and all(
        _driver_has_checkpoint(storage / spec.name / t) for t in TRIALS
    )
    if not ready:  # never kill a node before every trial's checkpoint is known to the driver
        (hold / "release").touch()
        driver.join(timeout=420)
        ray.shutdown()
        cluster.shutdown()
        pytest.fail(f"the trials did not all reach a checkpoint the driver holds within 10 minutes: {box}")
    placed = {p.name.split("@")[0]: p.name.split("@")[1] for p in hold.glob("*@*")}
    killed = next(w for w in workers if w.node_id == placed.get(TRIALS[0]))
    cluster.remove_node(killed, allow_graceful=False)  # a machine lost, not a clean shutdown
    # A lost machine takes its processes with it; a worker can outlive its killed raylet for a
    # moment (its connection to the driver is direct), so the trials' workers there go too.
    for marker in hold.glob(f"*@{killed.node_id}"):
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(marker.read_text()), signal.SIGKILL)
    (hold / "release").touch()
    driver.join(timeout=420)
    try:
        assert not driver.is_alive(), "the sweep did not finish within 7 minutes of the node's loss"
        if "error" in box:
            raise box["error"]
        yield box["outcome"], placed, killed.node_id, ids, storage
    finally:
        ray.shutdown()
        cluster.shutdown()


def _driver_has_checkpoint(trial_dir: Path) -> bool:
    """Whether the driver has logged a result of this trial that came with a checkpoint."""
    results = trial_dir / "result.json"
    if not results.is_file():
        return False
    for line in results.read_text().splitlines():
        try:
            if json.loads(line).get("checkpoint_dir_name"):
                return True
        except json.JSONDecodeError:  # a line being written
            continue
    return False


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def test_the_trials_spread_over_both_worker_nodes(three_nodes):
    _, placed, _, ids, _ = three_nodes
    assert sorted(placed) == TRIALS
    assert set(placed.values()) == ids  # both workers ran trials, the head (no CPUs) none


def test_after_a_node_is_lost_every_trial_finishes_exactly_once(three_nodes):
    outcome, *_ = three_nodes
    assert sorted(outcome.finished) == TRIALS and not outcome.failed and not outcome.stopped
    for trial in TRIALS:
        log = outcome.sweep_dir / "trials" / trial / "csv/scalars/eval/return_raw.csv"
        steps = [r[0] for r in csv.reader(log.open())]
        assert steps == sorted(set(steps), key=float) and float(steps[-1]) == 128  # each step logged once


def test_the_lost_nodes_trials_continue_from_their_checkpoints_on_the_other_node(three_nodes):
    outcome, placed, killed, ids, _ = three_nodes
    (survivor,) = ids - {killed}
    lost = [t for t, node in placed.items() if node == killed]
    assert lost
    for trial in TRIALS:
        (last,) = [a for a in attempts(outcome.sweep_dir, trial) if "frames" in a]  # one finished attempt each
        # the checkpoint at 64 frames was in the storage when the node went
        assert (trial, last["started_from_frames"], last["frames"]) == (trial, 64 if trial in lost else 0, 128)
        assert last["node"] == (survivor if trial in lost else placed[trial])


def test_the_report_equals_a_one_node_run_of_the_same_seeds(three_nodes, one_node):
    outcome, *_ = three_nodes
    assert summaries(outcome.sweep_dir) == summaries(one_node)
    assert report_rows(outcome.sweep_dir) == report_rows(one_node)


def test_the_trials_reach_the_driver_through_the_storage_folder(three_nodes):
    outcome, _, _, _, storage = three_nodes
    assert not (outcome.sweep_dir / "tune").exists()  # Tune's experiment lives in the storage folder
    state = json.loads((outcome.sweep_dir / "sweep.json").read_text())["states"]
    for trial in TRIALS:
        source = Path(state[trial]["from"])
        assert storage in source.parents  # fetched from the trial's last Tune checkpoint there
        assert (source / "evaluation.json").read_bytes() == (
            outcome.sweep_dir / "trials" / trial / "evaluation.json"
        ).read_bytes()


def test_compare_spreads_its_chunks_over_the_cluster_and_writes_the_tables_of_one_process(
    three_nodes, tmp_path, monkeypatch
):
    """``compare --address``: the chunks run as tasks on the cluster's surviving worker node (none in
    this process), come back as records, and the tables equal a one-process run's byte for byte."""
    from bearingrl.evaluation import evaluator as evaluate_module

    argv = ["compare", "--eval-set", "v2val_front_back", "--episodes", "6", "--chunk-size", "2", "--set", "horizon=20",
            "--set", "n_particles=300", "--policies", "greedy:K=1,random", "--latency-batches", "", "--no-figures",
            "--no-progress"]  # fmt: skip
    assert bearingrl_main([*argv, "--out", str(tmp_path / "one")]) == 0

    def broken(*args, **kwargs):
        raise AssertionError("a chunk ran in the calling process")

    monkeypatch.setattr(evaluate_module, "_run_chunk", broken)
    assert bearingrl_main([*argv, "--address", "auto", "--out", str(tmp_path / "cluster")]) == 0
    for name in ("table.csv", "episodes.csv", "paired.csv"):
        assert (tmp_path / "cluster" / name).read_text() == (tmp_path / "one" / name).read_text(), name
    assert len(list((tmp_path / "cluster" / "chunks" / "random").glob("chunk*.npz"))) == 3


def test_expert_iteration_searches_on_the_cluster_with_the_numbers_of_one_process(three_nodes, tmp_path, monkeypatch):
    """``bearingrl expert-iteration --address``: each round's search chunks run as cluster tasks
    (none in this process) and the run's rounds and network equal a one-process run's."""
    import torch
    import yaml

    from bearingrl import expert_iteration
    from bearingrl.evaluation.eval_set import eval_set_path

    data = yaml.safe_load(eval_set_path("v2val_front_back").read_text())
    data.update(name="tiny_front_back", episodes=4, chunk_size=2, burn_in_steps=3)
    data["env"].update({"n_particles": 200, "horizon": 10, "backend": "eager"})
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(data))
    argv = ["expert-iteration", "--eval-set", str(tmp_path / "tiny.yaml"), "--rounds", "2", "--num-envs", "4",
            "--chunk-envs", "2", "--iterations", "3", "--depth", "3", "--particles", "30", "--epochs", "2",
            "--val-episodes", "2", "--run-dir", str(tmp_path)]  # fmt: skip
    assert bearingrl_main([*argv, "--name", "here"]) == 0

    def broken(*args, **kwargs):
        raise AssertionError("a search ran in the calling process")

    monkeypatch.setattr(expert_iteration, "search_episodes", broken)
    assert bearingrl_main([*argv, "--name", "cluster", "--address", "auto"]) == 0
    here, there = (list(csv.DictReader((tmp_path / n / "rounds.csv").open())) for n in ("here", "cluster"))
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in there] == [
        {k: v for k, v in r.items() if k != "seconds"} for r in here
    ]
    a, b = (torch.load(tmp_path / n / "net.pt", weights_only=True)["weights"] for n in ("here", "cluster"))
    assert all(torch.equal(a[k], b[k]) for k in a)
