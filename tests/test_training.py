"""The shared training loop: logging (CSV, wandb offline), evaluation, episode sums, CLI, a short run."""

from __future__ import annotations

import glob
import json
import struct

import pytest
import torch
from torchrl.envs import Compose, InitTracker, TransformedEnv
from train_utils import radio_config, run_iterations

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.cli import main as bearingrl_main
from bearingrl.training.episodes import RADIOLOCATION_SUMS, EpisodeSums
from bearingrl.training.loggers import PANELS
from bearingrl.training.trainer import OffPolicyTrainer

LOGGED = [
    "train/episode_return_raw",  # the seed's objective (eq. 10), whatever the shaping
    "train/episode_return",
    "train/episode_return_entropy",
    "train/episode_return_tracking",
    "train/episode_return_collision",
    "train/episode_tracking_error_m",
    "train/episode_near_collision_rate",
    "train/term_entropy",
    "train/tracking_error_m",
    "train/near_collision_rate",
    "train/entropy_norm",
    "train/exploration",
    "loss/loss_value",
    "loss/loss_actor",
    "time/fps",
    "time/fps_overall",
    "eval/return_raw",
    "eval/tracking_error_all_m",
    "eval/tracking_error_burn_in_m",
    "eval/near_collision_step_fraction",
    "eval/any_near_collision",
    "eval/return_eq10",
    "eval/entropy_norm_final",
]


def _wandb_records(path: str) -> list[bytes]:
    """The records of a wandb ``run-*.wandb`` file (a LevelDB-style log of 32 kB blocks)."""
    data = open(path, "rb").read()
    assert data[:4] == b":W&B"
    pos, partial, out = 7, b"", []
    while pos + 7 <= len(data):
        space = 32768 - pos % 32768
        if space < 7:
            pos += space
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        chunk = data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind == 0:  # zero padding up to the end of the block
            pos += space - 7 - length
        elif kind == 1:
            out.append(chunk)
        elif kind == 2:
            partial = chunk
        elif kind == 3:
            partial += chunk
        elif kind == 4:
            out.append(partial + chunk)
    return out


def test_wandb_offline_and_csv_contain_the_logged_keys_and_the_full_config(tmp_path, monkeypatch):
    import wandb
    from wandb.proto import wandb_internal_pb2 as pb

    monkeypatch.setenv("WANDB_MODE", "offline")  # restored after the test (torchrl's logger sets it)
    monkeypatch.setenv("WANDB_SILENT", "true")
    cfg = radio_config(
        "td3",
        tmp_path,
        "logger.wandb_mode=offline",
        "collector.total_frames=96",
        "eval.burn_in_steps=5",  # the 10-step episodes are longer than that
        "task.reward=weighted",
        "task.reward_params={l1: 2.0}",
    )
    trainer = OffPolicyTrainer(cfg)
    trainer.run()
    trainer.close()
    run_dir = trainer.run_dir
    # run.finish() returns once the service has the run's last record; the service writes the
    # .wandb file out when it closes the run's stream, a moment later (at the latest when wandb's
    # exit hook tears it down). teardown() waits for that, so the whole file is there to read.
    wandb.teardown()

    for key in LOGGED:
        rows = (run_dir / "csv" / "scalars" / f"{key}.csv").read_text().splitlines()
        assert rows and all(len(r.split(",")) == 2 for r in rows), key
    assert "algo.policy_delay: 2" in (run_dir / "csv" / "texts" / "hparams0.txt").read_text()

    (wandb_file,) = glob.glob(str(run_dir / "wandb" / "offline-run-*" / "run-*.wandb"))
    history, config, summaries = set(), {}, {}
    for raw in _wandb_records(wandb_file):
        rec = pb.Record()
        rec.ParseFromString(raw)
        kind = rec.WhichOneof("record_type")
        if kind == "history":
            history |= {item.key or "/".join(item.nested_key) for item in rec.history.item}
        elif kind in ("run", "config"):
            updates = rec.run.config.update if kind == "run" else rec.config.update
            config.update({item.key: json.loads(item.value_json) for item in updates})
        elif kind == "metric" and rec.metric.name:
            summaries.setdefault(rec.metric.name, set()).update(
                s for s in ("max", "min", "last", "mean") if getattr(rec.metric.summary, s)
            )
    assert set(LOGGED) <= history
    assert config["algo"]["policy_delay"] == 2 and config["env"]["n_particles"] == 200  # the full config at init
    assert config["task"]["reward_params"] == {"l1": 2.0}
    for metric, summary in PANELS:
        assert summary in summaries.get(metric, set()), metric


def test_the_raw_objective_is_logged_beside_a_shaped_reward(tmp_path):
    cfg = radio_config("dqn", tmp_path, "task.reward=weighted", "task.reward_params={l1: 3.0, l2: 0.0, l3: 0.0}")
    trainer = OffPolicyTrainer(cfg)
    try:
        metrics = run_iterations(trainer, 3)[-1]  # 10-step episodes end inside the third batch
        ev = trainer.evaluate()
    finally:
        trainer.close()
    assert metrics["train/episode_return"] == pytest.approx(3.0 * metrics["train/episode_return_entropy"], rel=1e-5)
    raw = sum(metrics[f"train/episode_return_{t}"] for t in ("entropy", "tracking", "collision"))
    assert metrics["train/episode_return_raw"] == pytest.approx(raw, rel=1e-5)
    assert ev["eval/return"] == pytest.approx(3.0 * ev["eval/return_entropy"], rel=1e-5)


def test_evaluation_is_deterministic_and_leaves_training_randomness_alone(tmp_path):
    trainer = OffPolicyTrainer(radio_config("td3", tmp_path))
    try:
        run_iterations(trainer, 2)
        rng = torch.get_rng_state()
        first, second = trainer.evaluate(), trainer.evaluate()
        assert torch.equal(rng, torch.get_rng_state())
    finally:
        trainer.close()
    first.pop("time/eval_s"), second.pop("time/eval_s")
    assert first == second
    assert first["eval/episode_length"] == 10


def test_building_a_trainer_touches_neither_the_disk_nor_the_process_random_streams(tmp_path):
    """``OffPolicyTrainer(cfg)`` only builds; ``start()`` (or ``run``) creates the run directory,
    sets the thread count and seeds the process."""
    threads = torch.get_num_threads()
    torch.manual_seed(123)
    before = torch.get_rng_state()
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, "threads=2"))
    try:
        assert torch.equal(torch.get_rng_state(), before) and torch.get_num_threads() == threads
        assert not trainer.run_dir.exists()
        trainer.start()
        assert (trainer.run_dir / "config.yaml").is_file() and torch.get_num_threads() == 2
        assert not torch.equal(torch.get_rng_state(), before)  # seeded for training
    finally:
        trainer.close()
        torch.set_num_threads(threads)


def test_two_trainers_stepped_batch_by_batch_in_one_process_learn_the_same(tmp_path):
    """``train_on_batch`` without ``start()`` starts the run, so the updates draw from the run's
    seeded streams: two trainers of one config give the same losses whatever ran before."""
    cfg = radio_config("dqn", tmp_path, "collector.init_random_frames=32", name="first")
    first = OffPolicyTrainer(cfg)
    try:
        batches = [next(iter(first.collector)) for _ in range(3)]
        got_first = [first.train_on_batch(b.clone()) for b in batches]
    finally:
        first.close()
    torch.manual_seed(999)  # the caller's stream, somewhere else
    torch.rand(17)
    second = OffPolicyTrainer(radio_config("dqn", tmp_path, "collector.init_random_frames=32", name="second"))
    try:
        got_second = [second.train_on_batch(b.clone()) for b in batches]
    finally:
        second.close()
    keys = [k for k in got_first[-1] if k.startswith("loss/")]
    assert keys, "no update ran"
    assert [{k: m.get(k) for k in keys} for m in got_first] == [{k: m.get(k) for k in keys} for m in got_second]


def test_training_evaluation_reports_the_evaluation_packages_metrics_of_its_episodes(tmp_path):
    """The eval/ tracking metrics are ``bearingrl.stats.metrics`` on the evaluation episodes
    (one definition: the burn-in excludes exactly the first ``eval.burn_in_steps`` steps)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from bearingrl.evaluation.evaluator import step_records
    from bearingrl.stats.metrics import aggregate, episode_metrics

    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, "eval.burn_in_steps=4"))
    try:
        run_iterations(trainer, 1)
        ev = trainer.evaluate()
        trainer.eval_env.set_seed(trainer.eval_seed)  # the same episodes again, recorded here
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = trainer.eval_env.rollout(10, trainer.algo.policy, break_when_any_done=False)
    finally:
        trainer.close()
    summary = aggregate(episode_metrics(step_records(td), burn_in_steps=4))
    for name in ("return_eq10", "tracking_error_burn_in_m", "tracking_error_all_m", "near_collision_step_fraction"):
        assert ev[f"eval/{name}"] == summary[name].value, name
    err = td["next", "info", "tracking_error"].squeeze(-1).double()
    assert ev["eval/tracking_error_burn_in_m"] == pytest.approx(float(err[:, 4:].mean()), rel=1e-12)
    assert ev["eval/tracking_error_all_m"] == pytest.approx(float(err.mean()), rel=1e-12)


def test_an_undefined_evaluation_metric_is_left_out_and_unequal_episodes_are_refused():
    from tensordict import TensorDict

    from bearingrl.stats.metrics import StepRecords
    from bearingrl.training.evaluate import first_episodes, tracking_metrics

    rand = torch.rand(6, 2, 5).numpy()
    records = StepRecords(
        entropy=rand[0],
        tracking=rand[1],
        collision=rand[2],
        tracking_error_m=rand[3],
        near_collision=rand[4] > 0.5,
        entropy_norm=rand[5] * 0.1,  # never confident: the median time to confidence is undefined
    )
    metrics = tracking_metrics(records, burn_in_steps=5)  # the burn-in covers the whole episode
    assert "eval/tracking_error_burn_in_m" not in metrics and "eval/time_to_confidence_steps" not in metrics
    assert "eval/tracking_error_all_m" in metrics and metrics["eval/reached_confidence"] == 0.0
    assert all(v == v and abs(v) != float("inf") for v in metrics.values())  # no NaN, no inf
    done = torch.zeros(2, 5, 1, dtype=torch.bool)
    done[0, 2], done[1, 4] = True, True
    with pytest.raises(ValueError, match=r"same length, got \[3, 5\]"):
        first_episodes(TensorDict({"next": {"done": done}}, batch_size=[2, 5]))


def test_episode_sums_survive_partial_resets():
    """Episodes of different lengths in one batched env: each total is the sum of its own steps."""
    env = TransformedEnv(
        RadiolocationEnv(EnvConfig(n_particles=100, bins=20, obs_bins=10, horizon=5), batch_size=[2], seed=0),
        Compose(InitTracker(), EpisodeSums({"return": "reward", "tracking_error_m": ("info", "tracking_error")})),
    )
    td = env.reset()
    td["_reset"] = torch.tensor([[False], [True]])
    env.reset(td)  # restart env 1 only: no effect on env 0's sums
    rollout = env.rollout(12, break_when_any_done=False)
    reward = rollout["next", "reward"].squeeze(-1)
    done = rollout["next", "done"].squeeze(-1)
    total = rollout["next", "episode", "return"].squeeze(-1)
    length = rollout["next", "episode", "length"].squeeze(-1)
    for b in range(2):
        start = 0
        for t in torch.nonzero(done[b]).flatten().tolist():
            assert total[b, t] == pytest.approx(float(reward[b, start : t + 1].sum()), rel=1e-5)
            assert length[b, t] == t + 1 - start
            start = t + 1
    assert set(RADIOLOCATION_SUMS) >= {"return", "return_raw", "tracking_error_m", "near_collision"}


def test_bearingrl_train_cli_trains_and_resumes(tmp_path, capsys):
    common = [
        "env.n_particles=100",
        "env.bins=20",
        "env.obs_bins=10",
        "env.horizon=10",
        "task.num_envs=4",
        "collector.frames_per_batch=32",
        "collector.init_random_frames=32",
        "buffer.size=500",
        "buffer.batch_size=16",
        "update.utd_ratio=0.25",
        "eval.episodes=2",
        "eval.interval_frames=64",
        "model.hidden=[16]",
        "model.embedding_dim=8",
        "model.cnn_channels=[4]",
        "logger.progress_bar=false",
        f"run_dir={tmp_path}",
        "name=cli",
    ]
    assert (
        bearingrl_main(
            [
                "train",
                "dqn",
                "--config",
                "dqn",
                *common,
                "collector.total_frames=64",
                "checkpoint.interval_frames=32",
                "--wandb",
                "disabled",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["frames"] == 64 and "eval/tracking_error_all_m" in out
    assert (
        bearingrl_main(
            ["train", "dqn", "--resume", str(tmp_path / "cli"), "collector.total_frames=128", "--wandb", "disabled"]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["frames"] == 128
    evals = (tmp_path / "cli" / "csv" / "scalars" / "eval" / "return.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in evals] == [64, 128]


def test_a_short_radiolocation_training_run_on_the_default_world_completes(tmp_path):
    """3072 frames of TD3 on the default world (2000 particles, 25 x 25 belief) with the shipped
    config td3 (bearingrl/configs/td3.yaml: no grid encoder, fused simulator): the frame count, the evaluation schedule
    and the number of updates come out as configured.
    (Its wall time is a benchmark figure, not asserted here: docs/performance.md.)"""
    overrides = [
        "task.num_envs=16",
        "collector.frames_per_batch=256",
        "collector.total_frames=3072",
        "collector.init_random_frames=512",
        "buffer.size=4096",
        "buffer.batch_size=32",
        "update.utd_ratio=0.03125",
        "eval.episodes=4",
        "eval.interval_frames=1536",
        "checkpoint.interval_frames=1536",
        "logger.wandb_mode=disabled",
        "logger.progress_bar=false",
        f"run_dir={tmp_path}",
        "name=short",
    ]
    from bearingrl.training.config import load_train_config

    cfg = load_train_config("td3", "td3", overrides)
    trainer = OffPolicyTrainer(cfg)
    try:
        summary = trainer.run()
    finally:
        trainer.close()
    assert summary["frames"] == 3072
    last = summary["last_eval"]
    assert 0 <= last["eval/near_collision_step_fraction"] <= 1 and last["eval/tracking_error_all_m"] > 0
    assert last["eval/tracking_error_burn_in_m"] > 0  # 100-step episodes, 20-step burn-in
    assert [e[0] for e in summary["evals"]] == [1536, 3072]
    assert trainer.algo.num_updates == 11 * 8  # from the batch that reaches 512 frames on, 256 / 32 each


def test_resuming_after_a_kill_leaves_each_csv_step_once(tmp_path, capsys):
    """A run killed after its checkpoint at 32 frames had logged up to 64 (simulated: the
    checkpoint is kept, the later files stay); resuming from 32 frames must not log 64 twice."""
    import shutil

    from bearingrl.training.loggers import trim_csv_scalars

    frames = ("collector.total_frames=64", "checkpoint.interval_frames=32", "checkpoint.keep=4")
    cfg = radio_config("dqn", tmp_path, *frames)
    trainer = OffPolicyTrainer(cfg)
    try:
        trainer.run()
    finally:
        trainer.close()
    run = tmp_path / "run"
    ckpts = sorted(p for p in (run / "checkpoints").glob("ckpt_*.pt") if ".buffer" not in p.name)
    assert [p.name for p in ckpts[:2]] == ["ckpt_0000000032.pt", "ckpt_0000000064.pt"]
    for later in ckpts[1:]:  # as if killed right after the first checkpoint
        for f in later.parent.glob(later.stem + "*"):
            f.unlink()
    shutil.copytree(run / "csv", tmp_path / "csv_before")
    assert bearingrl_main(["train", "dqn", "--resume", str(ckpts[0]), "collector.total_frames=96"]) == 0
    capsys.readouterr()
    for path in (run / "csv" / "scalars").rglob("*.csv"):
        steps = [int(line.split(",")[0]) for line in path.read_text().splitlines()]
        assert steps == sorted(set(steps)), (path, steps)
    returns = [int(r.split(",")[0]) for r in (run / "csv" / "scalars" / "eval" / "return.csv").read_text().splitlines()]
    assert returns == [64, 96]  # 64 once: the stopped run's row was dropped, the resumed run's kept
    # the helper itself: rows after the step go, the others stay in order
    assert trim_csv_scalars(tmp_path / "csv_before", 32) > 0
    for path in (tmp_path / "csv_before" / "scalars").rglob("*.csv"):
        assert all(int(line.split(",")[0]) <= 32 for line in path.read_text().splitlines())


def test_a_damaged_csv_row_is_dropped_with_a_warning_naming_its_file_not_a_reason_to_refuse(tmp_path):
    from bearingrl.training.loggers import trim_csv_scalars

    folder = tmp_path / "csv" / "scalars" / "train"
    folder.mkdir(parents=True)
    (folder / "loss.csv").write_text("16,0.5\n32,0.25\nnot a row\n48,0.1\n64,0.")  # 64: half-written, still a row
    (folder / "reward.csv").write_text("16,1.0\n3")  # a kill mid-line: "3" is not step,value
    with pytest.warns(UserWarning, match=r"reward\.csv: dropped 1 unreadable row") as caught:
        dropped = trim_csv_scalars(tmp_path / "csv", 32)
    assert any("loss.csv: dropped 1 unreadable" in str(w.message) for w in caught)
    assert (folder / "loss.csv").read_text() == "16,0.5\n32,0.25\n"
    assert (folder / "reward.csv").read_text() == "16,1.0\n"
    assert dropped == 4  # 48, 64, "not a row" and "3"


def test_an_offline_wandb_run_prints_one_line_of_its_own_not_wandbs_thirty(tmp_path, monkeypatch, capfd):
    import wandb

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("WANDB_SILENT", raising=False)  # the default, as on a user's machine
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, "logger.wandb_mode=offline", "collector.total_frames=32"))
    trainer.run()
    trainer.close()
    wandb.teardown()
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("wandb:")]
    assert len(lines) == 1 and "offline run in" in lines[0] and "wandb sync" in lines[0], lines
