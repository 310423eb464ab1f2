"""Checkpoints: exact round trip, exact resume, atomic files; policy files: the ``load_policy`` contract."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from train_utils import gym_config, radio_config, run_iterations

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.files import atomic_torch_save
from bearingrl.training import checkpoint as ckpt
from bearingrl.training import policy_io
from bearingrl.training.trainer import OffPolicyTrainer


def _tensors_equal(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.shape == b.shape and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_tensors_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_tensors_equal(x, y) for x, y in zip(a, b))
    return a == b


def test_round_trip_restores_parameters_optimisers_and_counters_exactly(tmp_path):
    trainer = OffPolicyTrainer(radio_config("td3", tmp_path, "algo.noise=ou"))
    run_iterations(trainer, 3)
    path = trainer.save_checkpoint()
    saved_algo = trainer.algo.state_dict()
    saved_counters = trainer.counters
    saved_buffer = trainer.buffer.storage.get(torch.arange(len(trainer.buffer))).exclude("index")
    trainer.close()

    resumed = OffPolicyTrainer(resume=path)
    try:
        state = resumed.algo.state_dict()
        assert _tensors_equal(state["loss"], saved_algo["loss"])  # parameters and target parameters
        assert _tensors_equal(state["optimizers"], saved_algo["optimizers"])
        assert _tensors_equal(state["exploration"], saved_algo["exploration"])  # annealed noise scale
        assert state["num_updates"] == saved_algo["num_updates"] > 0
        assert resumed.counters.frames == saved_counters.frames == 96
        assert resumed.counters.iterations == 3 and resumed.counters.evals == saved_counters.evals
        assert resumed.collector.state_dict()["frames"] == 96
        assert len(resumed.buffer) == 96
        restored = resumed.buffer.storage.get(torch.arange(96)).exclude("index")
        assert (restored == saved_buffer).all()
        assert resumed.resumed_exactly
        assert resumed.run_dir == trainer.run_dir
    finally:
        resumed.close()


@pytest.mark.parametrize(
    "algo, extra",
    [
        ("dqn", ()),
        ("ddpg", ("algo.noise=ou", "task.features.frame_stack=2")),
        ("td3", ("buffer.prioritized=true",)),
        ("sac", ("task.shield.enabled=true", "task.shield.mode=mask")),
        ("sac", ("task.features.greedy_scores=true", "env.n_emitters=2")),
    ],
    ids=["dqn", "ddpg-ou-framestack", "td3-prioritized", "sac-shield-mask", "sac-greedy-scores-two-emitters"],
)
def test_a_resumed_run_produces_the_same_next_losses_as_an_uninterrupted_one(algo, extra, tmp_path):
    straight = OffPolicyTrainer(radio_config(algo, tmp_path, *extra, name="straight"))
    expected = run_iterations(straight, 4)[2:]
    straight.close()

    killed = OffPolicyTrainer(radio_config(algo, tmp_path, *extra, name="killed"))
    run_iterations(killed, 2)
    path = killed.save_checkpoint()
    killed.close()
    del killed  # as if the process died here

    resumed = OffPolicyTrainer(resume=path)
    try:
        got = run_iterations(resumed, 2)
    finally:
        resumed.close()
    for want, have in zip(expected, got):
        keys = [k for k in want if k.startswith(("loss/", "train/", "eval/")) and k != "train/buffer_size"]
        assert any(k.startswith("loss/") for k in keys)
        assert {k: want[k] for k in keys} == {k: have.get(k) for k in keys}


def test_gym_runs_resume_with_fresh_episodes(tmp_path):
    trainer = OffPolicyTrainer(gym_config("td3", tmp_path))
    run_iterations(trainer, 2)
    path = trainer.save_checkpoint()
    trainer.close()
    resumed = OffPolicyTrainer(resume=path)
    try:
        assert not resumed.resumed_exactly
        assert run_iterations(resumed, 1)[0]["loss/loss_value"] > 0
        assert resumed.frames == 96
    finally:
        resumed.close()


def test_saves_are_atomic_and_old_checkpoints_pruned(tmp_path):
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, "checkpoint.keep=2"))
    try:
        for _ in range(3):
            run_iterations(trainer, 1)
            trainer.save_checkpoint()
    finally:
        trainer.close()
    folder = trainer.run_dir / ckpt.CHECKPOINT_DIR
    names = sorted(p.name for p in folder.iterdir())
    assert names == [
        "ckpt_0000000064.buffer.pt",
        "ckpt_0000000064.pt",
        "ckpt_0000000096.buffer.pt",
        "ckpt_0000000096.pt",
    ]  # nothing temporary left, the oldest pruned
    assert ckpt.resolve_checkpoint(trainer.run_dir).name == "ckpt_0000000096.pt"
    data = ckpt.load_checkpoint(trainer.run_dir)  # weights_only: tensors and containers only
    assert data["config"]["algorithm"] == "dqn" and data["counters"]["frames"] == 96
    assert (trainer.run_dir / "config.yaml").is_file()


def test_a_failed_save_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    target = tmp_path / "ckpt_0000000001.pt"
    atomic_torch_save({"format": 1, "v": torch.ones(2)}, target)

    def broken(obj, f, *a, **k):
        open(f, "wb").write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(OSError):
        atomic_torch_save({"format": 1, "v": torch.zeros(2)}, target)
    monkeypatch.undo()
    assert torch.equal(torch.load(target, weights_only=True)["v"], torch.ones(2))
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt_0000000001.pt"]


@pytest.mark.parametrize("algo", ["dqn", "td3"])
def test_load_policy_gives_a_deterministic_policy_for_the_evaluator(algo, tmp_path):
    cfg = radio_config(algo, tmp_path, "task.features.mean_cov=true", "task.features.egocentric=true")
    trainer = OffPolicyTrainer(cfg)
    run_iterations(trainer, 2)
    trainer.save_checkpoint()
    trained = trainer.algo.policy
    trainer.close()

    loaded = policy_io.load_policy(trainer.run_dir)
    assert isinstance(loaded.env_config, EnvConfig) and loaded.env_config == cfg.env
    assert isinstance(loaded.name, str) and algo in loaded.name
    assert loaded.frames == 64
    env = TransformedEnv(RadiolocationEnv(loaded.env_config, batch_size=[3], seed=5), loaded.make_transform())
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        a1 = loaded.policy(td.clone())["action"]
        a2 = loaded.policy(td.clone())["action"]
        rollout = env.rollout(4, loaded.policy)
    assert torch.equal(a1, a2)
    assert rollout["action"].shape[:2] == (3, 4)
    assert _tensors_equal(dict(loaded.policy.state_dict()), dict(trained.state_dict()))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(trained(td.clone())["action"], a1)


def test_an_exported_policy_is_small_and_acts_like_its_checkpoint(tmp_path, monkeypatch, capsys):
    from bearingrl.cli import main as bearingrl_main
    from bearingrl.evaluation.policy_spec import parse_policy_spec

    cfg = radio_config("dqn", tmp_path, "task.features.mean_cov=true")
    trainer = OffPolicyTrainer(cfg)
    run_iterations(trainer, 2)
    path = trainer.save_checkpoint()
    trainer.close()
    out = tmp_path / "policies" / "tiny.pt"
    assert bearingrl_main(["export", str(trainer.run_dir), str(out)]) == 0
    assert "tiny.pt" in capsys.readouterr().out
    assert out.stat().st_size < path.stat().st_size / 3
    assert torch.load(out, weights_only=True)["format"] == policy_io.POLICY_FORMAT
    from_ckpt, exported = policy_io.load_policy(path), policy_io.load_policy(out)
    assert exported.frames == from_ckpt.frames == 64 and exported.name == from_ckpt.name
    assert exported.env_config == from_ckpt.env_config
    assert _tensors_equal(dict(exported.policy.state_dict()), dict(from_ckpt.policy.state_dict()))
    env = TransformedEnv(RadiolocationEnv(exported.env_config, batch_size=[5], seed=2), exported.make_transform())
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        assert torch.equal(exported.policy(td.clone())["action"], from_ckpt.policy(td.clone())["action"])
    # "pretrained:<name>" resolves to a shipped policy; an unknown name lists what exists
    monkeypatch.setattr(policy_io, "PRETRAINED_DIR", out.parent)
    spec = parse_policy_spec("pretrained:tiny")
    assert spec.kind == "checkpoint" and spec.name == str(out) and spec.label == "pretrained:tiny"
    with pytest.raises(ValueError, match=r"no pretrained policy 'nope'; available: \['tiny'\]"):
        parse_policy_spec("pretrained:nope")
    assert bearingrl_main(["export", str(tmp_path / "missing"), str(tmp_path / "x.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_the_shipped_policies_load_and_track_better_than_random_on_the_same_episodes():
    """Every shipped policy (``pretrained:<name>``, what ``make demo`` shows) loads with the
    current code and, on the same 16 seeded episodes of the default world, has a lower mean
    tracking error after burn-in than the random policy (100-episode figures: 3.5-5 m against
    12.7 m; docs/results.md), so a change of features, specs or loading that breaks one fails here."""
    from bearingrl.cli.demo import shipped_policies
    from bearingrl.evaluation.evaluator import evaluate

    assert {"sac_entropy_shield_avg5", "dqn_entropy_shield_front_back_avg5"} <= set(shipped_policies())
    world = EnvConfig()  # the world they were trained on (eval set v1)
    errors = {}
    for spec in ["random", *(f"pretrained:{name}" for name in shipped_policies())]:
        result = evaluate(spec, world, episodes=16, seed=77, chunk_size=16, record_episode=False)
        errors[spec] = float(result.per_episode["tracking_error_burn_in_m"].mean())
    assert all(errors[s] < errors["random"] for s in errors if s != "random"), errors


def test_export_average_writes_the_mean_of_the_last_checkpoints_weights(tmp_path, capsys):
    from bearingrl.cli import main as bearingrl_main

    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, "task.features.mean_cov=true"))
    saved = []
    try:
        for _ in range(4):
            run_iterations(trainer, 1)
            saved.append(trainer.save_checkpoint())
    finally:
        trainer.close()
    out = tmp_path / "avg3.pt"
    assert bearingrl_main(["export", str(trainer.run_dir), str(out), "--average", "3"]) == 0
    averaged = policy_io.load_policy(out)
    states = [policy_io.load_policy(p).policy.state_dict() for p in saved[1:]]
    expected = {k: sum(s[k] for s in states) / 3 for k, v in states[-1].items() if v.is_floating_point()}
    got = averaged.policy.state_dict()
    assert not torch.allclose(states[0]["module.0.module.head.0.weight"], states[-1]["module.0.module.head.0.weight"])
    for k, v in expected.items():
        torch.testing.assert_close(got[k], v)
    data = torch.load(out, weights_only=True)
    frames = [policy_io.load_policy(p).frames for p in saved[1:]]  # (the run keeps its last 3)
    assert data["averaged_frames"] == frames and averaged.frames == frames[-1] > frames[0]
    assert averaged.name.endswith("_avg3")
    # the second-latest checkpoint averages with the ones before it
    older = policy_io.last_checkpoints(saved[2], 2)
    assert [p.name for p in older] == [saved[1].name, saved[2].name]
    # too few checkpoints, or K < 1: a one-line usage error and no file
    for k in ("5", "0"):
        target = tmp_path / f"bad{k}.pt"
        assert bearingrl_main(["export", str(trainer.run_dir), str(target), "--average", k]) == 2
        assert "--average" in capsys.readouterr().err and not target.exists()
    other = OffPolicyTrainer(
        radio_config("dqn", tmp_path, "task.features.mean_cov=true", "model.hidden=[16]", name="other")
    )
    try:
        run_iterations(other, 1)
        foreign = other.save_checkpoint()
    finally:
        other.close()
    with pytest.raises(ValueError, match="not a checkpoint of the same run"):
        policy_io.average_policy_data([foreign, saved[-1]])


def test_a_run_resumed_by_its_absolute_folder_averages_across_the_resume(tmp_path, monkeypatch):
    """A recipe names its seeds' folders relatively and resumes a stopped seed with ``--resume
    ABSOLUTE``: the checkpoints before and after the resume are one run's, and average."""
    monkeypatch.chdir(tmp_path)
    trainer = OffPolicyTrainer(radio_config("dqn", Path("runs"), "task.features.mean_cov=true"))
    try:
        run_iterations(trainer, 1)
        first = trainer.save_checkpoint()
    finally:
        trainer.close()
    resumed = OffPolicyTrainer(resume=str(tmp_path / "runs" / "run"))
    try:
        run_iterations(resumed, 1)
        second = resumed.save_checkpoint()
    finally:
        resumed.close()
    configs = [torch.load(p, weights_only=True)["config"]["run_dir"] for p in (first, second)]
    assert configs[0] != configs[1]  # "runs", then the absolute folder
    averaged = policy_io.average_policy_data([first, second])
    assert averaged["name"].endswith("_avg2") and averaged["frames"] > 0


class _Payload:
    """Unpickling this runs code: it writes a marker file (what a crafted buffer file could do)."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_a_crafted_prioritized_buffer_file_cannot_run_code(tmp_path):
    # The checkpoint records its buffer file's size, but whoever crafts a run folder can write
    # that too: the loader itself must refuse anything but tensors and containers.
    from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

    marker = tmp_path / "pwned"
    crafted = tmp_path / "ckpt.buffer.pt"
    torch.save({"kind": "state_dict", "state": _Payload(marker)}, crafted)  # a pickle, not tensors
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10), sampler=PrioritizedSampler(10, alpha=0.6, beta=0.4))
    with pytest.raises(pickle.UnpicklingError, match="Weights only load failed"):
        ckpt.load_buffer(buffer, crafted)
    assert not marker.exists()  # the payload never ran


def test_a_prioritized_buffer_comes_back_with_its_priorities(tmp_path):
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

    def buffer():
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(50), sampler=PrioritizedSampler(50, alpha=0.6, beta=0.4)
        )

    original = buffer()
    original.extend(TensorDict({"x": torch.arange(20.0)}, batch_size=[20]))
    original.update_priority(torch.arange(5), torch.tensor([3.0, 0.5, 2.0, 9.0, 0.1]))
    ckpt.save_buffer(original, tmp_path / "b.pt")
    restored = buffer()
    ckpt.load_buffer(restored, tmp_path / "b.pt")
    index = torch.arange(20)
    assert torch.equal(restored.sampler._sum_tree[index], original.sampler._sum_tree[index])
    assert torch.equal(restored.sampler._min_tree[index], original.sampler._min_tree[index])
    assert [float(x) for x in restored.sampler._max_priority] == [float(x) for x in original.sampler._max_priority]
    import numpy as np

    torch.manual_seed(0), np.random.seed(0)  # the sampler draws with numpy's global generator
    a = original.sample(8)["x"]
    torch.manual_seed(0), np.random.seed(0)
    assert torch.equal(restored.sample(8)["x"], a)


def test_a_buffer_file_changed_in_place_is_caught_by_its_hash(tmp_path):
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path))
    run_iterations(trainer, 2)
    path = trainer.save_checkpoint()
    trainer.close()
    buffer = ckpt.buffer_path(path)
    data = bytearray(buffer.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte: the size is right, the content is not
    buffer.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="does not match its recorded SHA-256"):
        ckpt.read_checkpoint_file(path)


def test_a_policy_file_cannot_choose_a_module_to_import(tmp_path, monkeypatch):
    # gymnasium.make("mod:Env-v0") imports ``mod``: with a mod.py next to a downloaded policy
    # file that would be arbitrary code. A task name read from a file must be a registered id.
    marker = tmp_path / "pwned"
    (tmp_path / "bearingrl_evil_mod.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    source = policy_io.pretrained_path("sac_entropy_shield_avg5")
    data = torch.load(source, map_location="cpu", weights_only=True)
    data["config"]["task"]["name"] = "bearingrl_evil_mod:Evil-v0"
    crafted = tmp_path / "policy.pt"
    torch.save(data, crafted)
    with pytest.raises(ValueError, match="TaskConfig.name.*module:id"):
        policy_io.load_policy(crafted)
    assert not marker.exists()  # the module was never imported
