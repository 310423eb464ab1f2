"""Reward-shaping transforms: specs, formulas against hand-computed numbers, identities."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import SerialEnv, TransformedEnv
from torchrl.envs.transforms import Compose, RewardSum, StepCounter
from torchrl.envs.utils import check_env_specs

from bearingrl import EnvConfig
from bearingrl.envs import RadiolocationEnv
from bearingrl.envs.transforms import (
    AffineReward,
    BeliefOnlyReward,
    EntropyCollisionCost,
    KeepRawReward,
    LinearPotential,
    PotentialShaping,
    WeightedReward,
    make_reward_transform,
)

SMALL = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=6)
NAMED = [
    ("none", {}),
    ("weighted", {"l1": 2.0, "l2": 0.0, "l3": 0.5}),
    ("entropy_collision", {"lam": 2.0}),
    ("belief_only", {"l1": 1.0, "l3": 3.0}),
    ("potential", {"gamma": 0.9, "phi": {"entropy": 1.0, "collision": 0.5}}),
    ("potential", {"gamma": 0.99, "base": "belief_only"}),
]


def _env(batch=(3,), seed=0, config=SMALL):
    return RadiolocationEnv(config, batch_size=batch, seed=seed)


def _terms(h, e, c, shape=(2, 1)):
    return TensorDict(
        {
            "reward_terms": {
                "entropy": torch.full(shape, h),
                "tracking": torch.full(shape, e),
                "collision": torch.full(shape, c),
            }
        },
        batch_size=shape[:-1],
    )


# ----------------------------------------------------------------------------- specs


@pytest.mark.parametrize(("name", "params"), NAMED, ids=[f"{n}-{i}" for i, (n, _) in enumerate(NAMED)])
def test_every_named_transform_passes_check_env_specs_alone_and_composed(name, params):
    check_env_specs(TransformedEnv(_env(), make_reward_transform(name, **params)), seed=0)
    composed = Compose(StepCounter(4), KeepRawReward(), make_reward_transform(name, **params), RewardSum())
    check_env_specs(TransformedEnv(_env(batch=()), composed), seed=0)


def test_keep_raw_reward_passes_check_env_specs_and_declares_its_key():
    env = TransformedEnv(_env(), KeepRawReward())
    check_env_specs(env, seed=0)
    assert "reward_raw" in env.observation_spec.keys()


@pytest.mark.parametrize(("name", "params"), NAMED[1:4] + NAMED[4:5], ids=lambda x: str(x))
def test_transforms_pass_check_env_specs_under_serial_env(name, params):
    def make():
        return TransformedEnv(_env(batch=()), Compose(KeepRawReward(), make_reward_transform(name, **params)))

    env = SerialEnv(2, make)
    try:
        check_env_specs(env, seed=0)
    finally:
        env.close()


# ----------------------------------------------------------------------------- formulas


def test_weighted_reward_matches_hand_computed_numbers():
    td = WeightedReward(2.0, 0.5, 1.0)._call(_terms(0.5, 0.8, 0.9))
    assert torch.allclose(td["reward"], torch.full((2, 1), 2.0 * 0.5 + 0.5 * 0.8 + 0.9))  # 2.3


def test_entropy_collision_cost_matches_hand_computed_numbers():
    # H = 1 - H_n = 0.25, C_frac = 1 - C = 0.1: r = -(0.25 + 2 * 0.1) = -0.45
    td = EntropyCollisionCost(lam=2.0)._call(_terms(0.75, 0.3, 0.9))
    assert torch.allclose(td["reward"], torch.full((2, 1), -0.45))


def test_belief_only_reward_ignores_the_privileged_tracking_term():
    a = BeliefOnlyReward(1.0, 3.0)._call(_terms(0.5, 0.8, 0.9))["reward"]
    b = BeliefOnlyReward(1.0, 3.0)._call(_terms(0.5, float("nan"), 0.9))["reward"]
    assert torch.allclose(a, torch.full((2, 1), 0.5 + 2.7))
    assert torch.equal(a, b)


def test_potential_shaping_matches_hand_computed_numbers_and_zeroes_terminal_potential():
    shaping = PotentialShaping(LinearPotential(entropy=1.0, collision=0.5), gamma=0.9)
    root = _terms(0.2, 0.0, 0.6)  # phi(s) = 0.2 + 0.3 = 0.5
    nxt = _terms(0.6, 0.0, 1.0)  # phi(s') = 0.6 + 0.5 = 1.1
    nxt["reward"] = torch.full((2, 1), 3.0)
    nxt["terminated"] = torch.tensor([[False], [True]])
    out = shaping._step(root, nxt)
    expected = torch.tensor([[3.0 + 0.9 * 1.1 - 0.5], [3.0 - 0.5]])
    assert torch.allclose(out["reward"], expected)


def test_potential_shaping_reads_phi_of_the_current_state_after_a_partial_reset():
    gamma = 0.9
    env = TransformedEnv(
        _env(batch=(2,)), Compose(KeepRawReward(), PotentialShaping(LinearPotential(1.0, 0.0, 1.0), gamma))
    )
    phi = LinearPotential(1.0, 0.0, 1.0)
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set("action", torch.tensor([3, 17])))["next"]
    td.set("_reset", torch.tensor([[True], [False]]))
    root = env.reset(td)
    root_phi = phi(root)
    step = env.step(root.set("action", torch.tensor([5, 5])))
    nxt = step["next"]
    expected = nxt["reward_raw"] + gamma * phi(nxt) - root_phi
    assert torch.allclose(nxt["reward"], expected, atol=1e-6)
    # Row 0 restarted: its phi(s) is that of a fresh prior (low confidence), not of step 3.
    assert root_phi[0] < root_phi[1]


def test_potential_shaping_outside_an_env_says_it_needs_both_states():
    with pytest.raises(RuntimeError, match="states before and after"):
        PotentialShaping()._call(_terms(0.5, 0.5, 0.5))


def test_missing_reward_terms_give_a_clear_error():
    with pytest.raises(KeyError, match="reward_terms"):
        WeightedReward()._call(TensorDict({}, batch_size=[]))


# ----------------------------------------------------------------------------- identities on the env


def _rollout(env, steps=5):
    actions = [torch.tensor([k % 25, (3 * k) % 25, (7 * k) % 25]) for k in range(steps)]
    td = env.reset()
    rewards, raw = [], []
    for a in actions:
        td = env.step(td.set("action", a))
        rewards.append(td["next", "reward"].clone())
        raw.append(td["next"].get("reward_raw", td["next", "reward"]).clone())
        td = td["next"]
    return torch.stack(rewards), torch.stack(raw)


def test_weighted_reward_with_the_env_lambdas_is_the_identity():
    cfg = EnvConfig(
        n_particles=200, bins=20, obs_bins=10, lambda_entropy=0.5, lambda_tracking=2.0, lambda_collision=1.5
    )
    base, _ = _rollout(_env(config=cfg))
    shaped, _ = _rollout(TransformedEnv(_env(config=cfg), WeightedReward(0.5, 2.0, 1.5)))
    assert torch.allclose(base, shaped, atol=1e-6)


@pytest.mark.parametrize(
    "transform",
    [
        make_reward_transform("none"),
        PotentialShaping(LinearPotential(0.0, 0.0, 0.0), gamma=0.9),
        make_reward_transform("potential", phi=[0, 0, 0]),
    ],
    ids=["none", "potential-zero-phi", "potential-factory-zero-phi"],
)
def test_zero_weight_shaping_is_the_identity(transform):
    base, _ = _rollout(_env())
    shaped, _ = _rollout(TransformedEnv(_env(), transform))
    assert torch.equal(base, shaped)


def test_zero_weights_give_zero_reward():
    shaped, _ = _rollout(TransformedEnv(_env(), WeightedReward(0.0, 0.0, 0.0)))
    assert torch.equal(shaped, torch.zeros_like(shaped))


def test_keep_raw_reward_keeps_eq10_whatever_shaping_follows():
    base, _ = _rollout(_env())
    shaped, raw = _rollout(TransformedEnv(_env(), Compose(KeepRawReward(), EntropyCollisionCost(3.0))))
    assert torch.allclose(raw, base, atol=1e-6)
    assert not torch.allclose(shaped, base)
    shaped_first, raw_last = _rollout(TransformedEnv(_env(), Compose(EntropyCollisionCost(3.0), KeepRawReward())))
    assert torch.allclose(raw_last, base, atol=1e-6)


def test_entropy_collision_cost_on_the_env_matches_the_terms():
    env = TransformedEnv(_env(), EntropyCollisionCost(2.0))
    td = env.step(env.reset().set("action", torch.tensor([0, 6, 24])))["next"]
    h, c = td["reward_terms", "entropy"], td["reward_terms", "collision"]
    assert torch.allclose(td["reward"], -((1 - h) + 2.0 * (1 - c)))


# ----------------------------------------------------------------------------- factory


def test_factory_rejects_unknown_names_and_parameters_listing_valid_ones():
    with pytest.raises(ValueError, match="valid names: .*'entropy_collision'"):
        make_reward_transform("shaped")
    with pytest.raises(ValueError, match=r"valid parameters: \['lam'\]"):
        make_reward_transform("entropy_collision", lamda=1.0)
    with pytest.raises(ValueError, match="unknown phi term"):
        make_reward_transform("potential", phi={"entropi": 1.0})
    with pytest.raises(ValueError, match="gamma"):
        make_reward_transform("potential", gamma=1.5)


def test_factory_builds_the_documented_classes():
    assert isinstance(make_reward_transform("weighted", l1=1, l2=0, l3=2), WeightedReward)
    assert isinstance(make_reward_transform("belief_only"), BeliefOnlyReward)
    assert isinstance(make_reward_transform("entropy_collision", lam=0.5), EntropyCollisionCost)
    assert isinstance(make_reward_transform("potential"), PotentialShaping)
    composed = make_reward_transform("potential", base="weighted", base_params={"l2": 0.0})
    assert isinstance(composed, Compose) and isinstance(composed[0], WeightedReward) and composed[0].l2 == 0.0
    assert math.isclose(make_reward_transform("potential", gamma=0.5).gamma, 0.5)


# ----------------------------------------------------------------------------- affine reward


def test_affine_reward_centres_and_scales_the_shaped_reward_and_keeps_reward_raw():
    env = TransformedEnv(_env(), Compose(KeepRawReward(), AffineReward(loc=2.5, scale=4.0)))
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    raw = td["next", "reward_raw"]
    assert torch.allclose(td["next", "reward"], (raw - 2.5) * 4.0, atol=1e-5)


def test_affine_reward_rejects_a_non_positive_or_infinite_scale():
    with pytest.raises(ValueError, match="AffineReward.scale"):
        AffineReward(scale=0.0)
    with pytest.raises(ValueError, match="AffineReward.loc"):
        AffineReward(loc=math.inf)


def test_the_belief_features_over_a_serial_env_say_where_the_transform_must_go_or_read_the_emitted_particles():
    """Over ``SerialEnv`` the transform has no RadiolocationEnv right below it: one error saying
    where to put it (before, an AttributeError on a list); with ``emit_state=True`` it reads the
    particles from the TensorDict, and inside each env it reads that env's."""
    from torchrl.envs import SerialEnv, TransformedEnv

    from bearingrl import EnvConfig, RadiolocationEnv
    from bearingrl.envs.features import BeliefMeanCovariance

    cfg = EnvConfig(n_particles=100, bins=20, obs_bins=10, horizon=5)
    over = TransformedEnv(SerialEnv(2, lambda: RadiolocationEnv(cfg)), BeliefMeanCovariance(cfg))
    with pytest.raises(RuntimeError, match=r"found SerialEnv.*inside each env.*emit_state=True"):
        over.rollout(2)
    emitted = TransformedEnv(SerialEnv(2, lambda: RadiolocationEnv(cfg, emit_state=True)), BeliefMeanCovariance(cfg))
    inside = SerialEnv(2, lambda: TransformedEnv(RadiolocationEnv(cfg), BeliefMeanCovariance(cfg)))
    for env in (emitted, inside):
        features = env.rollout(3)["belief_features"]
        assert features.shape == (2, 3, 11) and bool(features.isfinite().all())
        env.close()
    over.close()
