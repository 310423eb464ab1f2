"""DQN's direct update (``algo.update_impl: direct``) computes TorchRL's ``DQNLoss``: the same
loss, gradients, TD errors and target update on the same replay batch, with and without double
DQN, the shield's action mask, prioritized weights and each loss function."""

from __future__ import annotations

import pytest
import torch
from train_utils import radio_config

from bearingrl.training.shielding import MASK_KEY
from bearingrl.training.trainer import OffPolicyTrainer

MASK = ("task.shield.enabled=true", "task.shield.mode=mask", "task.shield.threshold=0.0")


def _trainer_with_data(tmp_path, *extra: str) -> OffPolicyTrainer:
    """A tiny DQN run whose buffer holds two collected batches and whose networks took a few
    updates (so online and target parameters differ)."""
    cfg = radio_config("dqn", tmp_path, "collector.init_random_frames=32", "algo.target_update=soft", *extra)
    trainer = OffPolicyTrainer(cfg)
    collector = iter(trainer.collector)
    for _ in range(3):
        trainer.train_on_batch(next(collector))
    assert trainer.algo.num_updates > 0
    return trainer


def _loss_and_grads(algo, batch, impl: str):
    params = list(algo.loss.value_network_params.values(True, True))
    if impl == "torchrl":
        loss = algo.loss(batch)["loss"]
    else:
        loss = algo._direct_loss(batch)
    grads = torch.autograd.grad(loss, params)
    return loss.detach(), grads, batch["td_error"].clone()


CASES = {
    "double-l2": (),
    "plain-dqn": ("algo.double_dqn=false",),
    "smooth-l1": ("algo.loss_function=smooth_l1",),
    "l1-prioritized": ("algo.loss_function=l1", "buffer.prioritized=true"),
    "shield-mask": MASK,
}


@pytest.mark.parametrize("extra", list(CASES.values()), ids=list(CASES))
def test_the_direct_loss_equals_torchrls_dqn_loss_with_its_gradients_and_td_errors(extra, tmp_path):
    trainer = _trainer_with_data(tmp_path, *extra)
    try:
        algo = trainer.algo
        batch = trainer.buffer.sample()
        if "buffer.prioritized=true" in extra:
            assert "priority_weight" in batch.keys()
            assert not torch.allclose(batch["priority_weight"], batch["priority_weight"][:1])  # weights matter
        if MASK[0] in extra:
            assert not bool(batch["next", MASK_KEY].all())  # some next actions are forbidden
        ref_loss, ref_grads, ref_td = _loss_and_grads(algo, batch.clone(), "torchrl")
        loss, grads, td = _loss_and_grads(algo, batch.clone(), "direct")
    finally:
        trainer.close()
    assert float(ref_loss) > 0
    torch.testing.assert_close(loss, ref_loss, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(td, ref_td, rtol=1e-5, atol=1e-7)
    for g, ref in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, ref, rtol=1e-4, atol=1e-7)


def test_a_mask_that_forbids_each_rows_best_next_action_changes_the_target_as_in_torchrl(tmp_path):
    trainer = _trainer_with_data(tmp_path, *MASK)
    try:
        algo = trainer.algo
        batch = trainer.buffer.sample()
        net = algo.policy.module[0].module
        with torch.no_grad():
            best = net(*(batch["next", k] for k in algo.layout.in_keys)).argmax(-1, keepdim=True)
        batch["next", MASK_KEY] = torch.ones_like(batch["next", MASK_KEY]).scatter(-1, best, False)
        masked = algo._direct_loss(batch.clone()).detach()
        ref_masked = algo.loss(batch.clone())["loss"].detach()
        batch["next", MASK_KEY] = torch.ones_like(batch["next", MASK_KEY])
        opened = algo._direct_loss(batch.clone()).detach()
    finally:
        trainer.close()
    assert not torch.allclose(masked, opened)
    torch.testing.assert_close(masked, ref_masked, rtol=1e-5, atol=1e-7)


def test_the_soft_update_equals_torchrls_soft_update(tmp_path):
    trainer = _trainer_with_data(tmp_path)
    try:
        algo = trainer.algo
        target = algo.loss.target_value_network_params
        before = target.clone()
        algo.target_updater.step()
        ref = target.clone()
        target.update_(before)
        algo._soft_update()
        key = ("module", "0", "module", "head", "0", "weight")
        assert not torch.allclose(ref[key], before[key])  # the step did move the target
        for a, b in zip(target.values(True, True), ref.values(True, True), strict=True):
            torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-8)
    finally:
        trainer.close()


def test_after_loading_a_state_the_direct_loss_uses_the_loaded_parameters(tmp_path):
    first = _trainer_with_data(tmp_path / "a")
    second = _trainer_with_data(tmp_path / "b", "seed=7")
    try:
        batch = first.buffer.sample()
        second.algo._direct_loss(batch.clone())  # caches its parameter lists before the load
        second.algo.load_state_dict(first.algo.state_dict())
        expected = first.algo._direct_loss(batch.clone()).detach()
        got = second.algo._direct_loss(batch.clone()).detach()
        second.algo._soft_update()  # and the soft update moves the loaded target tensors
        first.algo._soft_update()
        moved = [t.clone() for t in second.algo.loss.target_value_network_params.values(True, True)]
        ref = list(first.algo.loss.target_value_network_params.values(True, True))
    finally:
        first.close()
        second.close()
    torch.testing.assert_close(got, expected)
    for a, b in zip(moved, ref, strict=True):
        torch.testing.assert_close(a, b)


def test_both_implementations_train_to_finite_losses_and_an_unknown_one_is_refused(tmp_path):
    from bearingrl.algorithms import DQNConfig

    for impl in ("direct", "torchrl"):
        trainer = _trainer_with_data(tmp_path / impl, f"algo.update_impl={impl}")
        trainer.close()
        assert torch.isfinite(torch.tensor(trainer.last_metrics.get("loss/loss_value", 0.0)))
    with pytest.raises(ValueError, match="update_impl"):
        DQNConfig(update_impl="compiled")
