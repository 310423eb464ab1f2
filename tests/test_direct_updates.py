"""The update's losses: DQN's ``DQNLoss`` compiled (``algo.compile``) equals it run eagerly, and
TD3's direct update (``algo.update_impl: direct``) equals ``TD3Loss`` (loss, gradients, TD
errors on the same replay batch, with and without double DQN, the shield's action mask (and
TD3's critics reading the shield's projection),
prioritized weights, each loss function, several critics); the one-call soft target update
equals ``SoftUpdate`` for every algorithm; and a seeded run of each learner ends with the
recorded weights (DQN's from when its update was a hand-written copy of ``DQNLoss``; tests/data)."""

from __future__ import annotations

import pytest
import torch
from train_utils import radio_config

from bearingrl.envs.shield import MASK_KEY
from bearingrl.training.trainer import OffPolicyTrainer

MASK = ("task.shield.enabled=true", "task.shield.mode=mask", "task.shield.threshold=0.0")


def _trainer_with_data(tmp_path, *extra: str, algorithm: str = "dqn") -> OffPolicyTrainer:
    """A tiny run whose buffer holds two collected batches and whose networks took a few
    updates (so online and target parameters differ)."""
    cfg = radio_config(algorithm, tmp_path, "collector.init_random_frames=32", "algo.target_update=soft", *extra)
    trainer = OffPolicyTrainer(cfg)
    trainer.start()  # seeds the process's random streams as a run does
    collector = iter(trainer.collector)
    for _ in range(3):
        trainer.train_on_batch(next(collector))
    assert trainer.algo.num_updates > 0
    return trainer


def _loss_and_grads(algo, batch, compiled: bool):
    params = list(algo.loss.value_network_params.values(True, True))
    algo.cfg.compile = compiled
    loss = algo._loss_value(batch)
    grads = torch.autograd.grad(loss, params)
    return loss.detach(), grads, batch["td_error"].clone()


CASES = {  # each compiles a graph of its own (seconds): two cover the branches
    "double-l2-shield-mask": MASK,
    "plain-dqn-l1-prioritized": ("algo.double_dqn=false", "algo.loss_function=l1", "buffer.prioritized=true"),
}


@pytest.mark.parametrize("extra", list(CASES.values()), ids=list(CASES))
def test_the_compiled_dqn_loss_equals_the_eager_one_with_its_gradients_and_td_errors(extra, tmp_path):
    trainer = _trainer_with_data(tmp_path, *extra)
    try:
        algo = trainer.algo
        batch = trainer.buffer.sample()
        for _ in range(50):  # a batch in which the shield forbids some next action
            if MASK[0] not in extra or not bool(batch["next", MASK_KEY].all()):
                break
            batch = trainer.buffer.sample()
        if "buffer.prioritized=true" in extra:
            assert "priority_weight" in batch.keys()
            assert not torch.allclose(batch["priority_weight"], batch["priority_weight"][:1])  # weights matter
        if MASK[0] in extra:
            assert not bool(batch["next", MASK_KEY].all())  # some next actions are forbidden
        ref_loss, ref_grads, ref_td = _loss_and_grads(algo, batch.clone(), compiled=False)
        loss, grads, td = _loss_and_grads(algo, batch.clone(), compiled=True)
        assert algo._compiled is not None and not algo._eager  # it did compile
    finally:
        trainer.close()
    assert float(ref_loss) > 0
    torch.testing.assert_close(loss, ref_loss, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(td, ref_td, rtol=1e-5, atol=1e-7)
    for g, ref in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, ref, rtol=1e-4, atol=1e-7)


def test_a_mask_that_forbids_each_rows_best_next_action_changes_the_dqn_target(tmp_path):
    from bearingrl.algorithms.base import observation_net

    trainer = _trainer_with_data(tmp_path, *MASK)
    try:
        algo = trainer.algo
        batch = trainer.buffer.sample()
        net = observation_net(algo.policy)
        with torch.no_grad():
            best = net(*(batch["next", k] for k in algo.layout.in_keys)).argmax(-1, keepdim=True)
        batch["next", MASK_KEY] = torch.ones_like(batch["next", MASK_KEY]).scatter(-1, best, False)
        masked = algo._loss_value(batch.clone()).detach()
        batch["next", MASK_KEY] = torch.ones_like(batch["next", MASK_KEY])
        opened = algo._loss_value(batch.clone()).detach()
    finally:
        trainer.close()
    assert not torch.allclose(masked, opened)


def test_a_compiled_dqn_loss_uses_the_parameters_of_a_state_loaded_after_it_compiled(tmp_path):
    first = _trainer_with_data(tmp_path / "a", "algo.compile=true")
    second = _trainer_with_data(tmp_path / "b", "algo.compile=true", "seed=7")
    try:
        batch = first.buffer.sample()
        second.algo._loss_value(batch.clone())  # compiled, with its own parameters
        second.algo.load_state_dict(first.algo.state_dict())
        first.algo.cfg.compile = False
        expected = first.algo._loss_value(batch.clone()).detach()
        got = second.algo._loss_value(batch.clone()).detach()
    finally:
        first.close()
        second.close()
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-7)


def test_a_machine_that_cannot_compile_runs_the_dqn_loss_eagerly_with_one_warning(tmp_path, monkeypatch):
    trainer = _trainer_with_data(tmp_path, "algo.compile=false")
    try:
        algo = trainer.algo
        algo.cfg.compile, algo.num_updates = True, 0

        def no_compiler(fn):
            def fails(*args, **kwargs):
                raise RuntimeError("InvalidCxxCompiler: No working C++ compiler found")

            return fails

        monkeypatch.setattr(torch, "compile", no_compiler)
        with pytest.warns(UserWarning, match="torch.compile of DQNLoss failed .*C\\+\\+ compiler"):
            loss = algo._loss_value(trainer.buffer.sample())
        assert algo._eager and torch.isfinite(loss)
    finally:
        trainer.close()


def test_compile_must_be_a_bool():
    from bearingrl.algorithms import DQNConfig

    with pytest.raises(ValueError, match="compile"):
        DQNConfig(compile="yes")


@pytest.mark.parametrize("algorithm", ["dqn", "ddpg", "td3"])
def test_the_one_call_soft_update_equals_torchrls_soft_update(algorithm, tmp_path):
    from torchrl.objectives import SoftUpdate

    trainer = _trainer_with_data(tmp_path, algorithm=algorithm)
    try:
        algo = trainer.algo
        targets = {name: m for name, m in algo.loss.named_children() if name.startswith("target_")}
        before = {name: m.clone() for name, m in targets.items()}

        def restore():
            for name, m in targets.items():
                m.update_(before[name])

        reference = SoftUpdate(algo.loss, tau=algo.cfg.tau)  # its init copies online into target
        restore()
        reference.step()
        ref = {name: m.clone() for name, m in targets.items()}
        restore()
        algo.target_updater.step()
        trained = [v for name in targets for v in getattr(algo.loss, name[len("target_") :]).values(True, True)]
        assert len(algo.target_updater.pairs()[0]) == sum(v.requires_grad for v in trained) > 0  # every parameter
        for name, m in targets.items():
            pairs = zip(ref[name].values(True, True), before[name].values(True, True), strict=True)
            assert any(not torch.allclose(a, b) for a, b in pairs), name  # the step did move this network's target
            for a, b in zip(m.values(True, True), ref[name].values(True, True), strict=True):
                torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-8)
    finally:
        trainer.close()


# ---------------------------------------------------------------------------------------- TD3


def _td3_losses(algo, batch, impl: str, seed: int = 3):
    """Value loss, its TD errors and gradients, then the actor loss and its gradients, with the
    target-smoothing noise drawn from the same seed."""
    critic = [p for p in algo.loss.qvalue_network_params.values(True, True) if p.requires_grad]
    actor = [p for p in algo.loss.actor_network_params.values(True, True) if p.requires_grad]
    torch.manual_seed(seed)
    if impl == "torchrl":
        value, meta = algo.loss.value_loss(batch.clone())
        td = meta["td_error"]
        actor_loss = algo.loss.actor_loss(batch.clone())[0]
    else:
        value, td = algo._direct_value_loss(batch.clone())
        actor_loss = algo._direct_actor_loss(batch.clone())
    value_grads = torch.autograd.grad(value, critic)
    actor_grads = torch.autograd.grad(actor_loss, actor)
    return value.detach(), td.detach(), value_grads, actor_loss.detach(), actor_grads


TD3_CASES = {
    "l2": (),
    "smooth-l1-prioritized": ("algo.loss_function=smooth_l1", "buffer.prioritized=true"),
    "three-critics": ("algo.num_qvalue_nets=3", "algo.policy_noise=0.5", "algo.noise_clip=0.3"),
    "cnn-encoder": ("model.grid_encoder=cnn",),
    "shield-project": (  # the critics read the action's projection onto the recorded safe headings
        "task.shield.enabled=true",
        "task.shield.mode=project",
        "task.shield.threshold=0.0",
        "model.extra_keys=[action_mask]",
    ),  # fmt: skip
}


@pytest.mark.parametrize("extra", list(TD3_CASES.values()), ids=list(TD3_CASES))
def test_the_direct_td3_losses_equal_torchrls_td3_loss_with_their_gradients(extra, tmp_path):
    trainer = _trainer_with_data(tmp_path, *extra, algorithm="td3")
    try:
        algo = trainer.algo
        batch = trainer.buffer.sample()
        ref = _td3_losses(algo, batch, "torchrl")
        got = _td3_losses(algo, batch, "direct")
        other_noise = _td3_losses(algo, batch, "direct", seed=4)
    finally:
        trainer.close()
    assert float(ref[0]) > 0 and ref[1].shape[0] == algo.cfg.num_qvalue_nets
    assert not torch.allclose(other_noise[0], got[0])  # the target noise is drawn and matters
    for a, b in zip(got[:2] + got[3:4], ref[:2] + ref[3:4], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
    for grads, ref_grads in ((got[2], ref[2]), (got[4], ref[4])):
        assert any(bool(g.abs().sum() > 0) for g in grads)
        for g, r in zip(grads, ref_grads, strict=True):
            torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-7)


def test_td3_trains_the_same_with_either_implementation_from_the_same_seed(tmp_path):
    runs = {}
    for impl in ("direct", "torchrl"):
        trainer = _trainer_with_data(tmp_path / impl, f"algo.update_impl={impl}", algorithm="td3")
        try:
            runs[impl] = (
                trainer.algo.num_updates,
                [t.clone() for t in trainer.algo.loss.target_actor_network_params.values(True, True)],
                [t.clone() for t in trainer.algo.loss.qvalue_network_params.values(True, True)],
            )
        finally:
            trainer.close()
    assert runs["direct"][0] == runs["torchrl"][0] > 1
    for a, b in zip(runs["direct"][1] + runs["direct"][2], runs["torchrl"][1] + runs["torchrl"][2], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    from bearingrl.algorithms import TD3Config

    with pytest.raises(ValueError, match="update_impl"):
        TD3Config(update_impl="compiled")


# ------------------------------------------------------------------------- the same weights


# A record of seeded runs' policy weights, ``tests/data/seeded_run_weights.pt``. How long a run
# can be and still compare closely on another CPU: the same TD3 run with oneDNN's convolution
# turned off (another summation order, as another CPU's kernels give) differs by 3e-8 after 128
# updates, 5.7e-5 after 256 and 5.2e-3 after 1,024. So TD3, whose continuous actions carry
# every rounding into the data it collects next, is recorded after 128 updates and compared at
# 1e-6 (a 2 % change of ``tau``, ``policy_delay=3`` or ``noise_clip=0.3`` fails it); DQN's
# argmax actions do not carry rounding that way, and its record after 1,024 updates holds
# within 1e-4.
SEEDED_RUNS = {
    # algorithm: (frames, updates, tolerance, extra overrides)
    "dqn": (2048, 1024, 1e-4, ("algo.compile=true",)),
    "td3": (256, 128, 1e-6, ()),
}


@pytest.mark.parametrize("algorithm", list(SEEDED_RUNS))
def test_a_seeded_run_ends_with_the_recorded_weights(algorithm, tmp_path):
    """DQN's weights were recorded when its update was a direct copy of ``DQNLoss``; it now runs
    ``DQNLoss`` under ``torch.compile``: equal within float rounding carried over 1,024 updates.
    TD3's were recorded from its direct update (equal to ``TD3Loss``, tested above) at 128
    updates, with the same seed and settings as a 2,048-frame record of before that they
    reproduced within 2.2e-6 with oneDNN's convolution off."""
    from pathlib import Path

    frames, updates, tol, extra = SEEDED_RUNS[algorithm]
    records = torch.load(Path(__file__).parent / "data" / "seeded_run_weights.pt", weights_only=True)
    expected = records[f"{algorithm}_{frames}_frames"]
    trainer = OffPolicyTrainer(radio_config(algorithm, tmp_path, f"collector.total_frames={frames}", *extra))
    try:
        trainer.run()
        got = trainer.algo.policy.state_dict()
        assert trainer.algo.num_updates == updates
    finally:
        trainer.close()
    assert set(got) == set(expected)
    for key, value in expected.items():
        torch.testing.assert_close(got[key], value, rtol=tol, atol=tol, msg=key)
