"""The Lagrangian on the near-collision rate (``task.constraint``): validation, the dual step,
the penalty on sampled rewards, the cost in the buffer, and the multiplier across a resume."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from train_utils import gym_config, radio_config, run_iterations

from bearingrl.training.constraint import ConstraintConfig, NearCollisionConstraint
from bearingrl.training.trainer import OffPolicyTrainer

# target 0: any near collision raises the multiplier; a wide safe distance makes them common
RISING = [
    "task.constraint.enabled=true",
    "task.constraint.target_rate=0.0",
    "task.constraint.lr=10.0",
    "env.safe_distance_m=60.0",
]


def _batch(near: list[bool], reward: float = 1.0) -> TensorDict:
    n = len(near)
    nxt = {"reward": torch.full((n, 1), reward), "info": {"near_collision": torch.tensor(near).reshape(n, 1)}}
    return TensorDict({"next": nxt}, batch_size=[n])


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("target_rate", 1.0, "in [0, 1)"),
        ("target_rate", -0.1, "in [0, 1)"),
        ("lr", 0.0, "in (0, 1e+06]"),
        ("multiplier_max", 0.0, "in (0, 10000]"),
        ("multiplier_init", 200.0, "in [0, multiplier_max=100]"),
        ("enabled", "yes", "true or false"),
    ],
)
def test_a_bad_constraint_setting_names_its_field_and_range(field, value, allowed):
    with pytest.raises(ValueError) as error:
        ConstraintConfig(**{field: value})
    assert f"ConstraintConfig.{field}" in str(error.value) and allowed in str(error.value)


def test_the_constraint_is_refused_on_gymnasium_tasks_before_anything_is_built(tmp_path):
    with pytest.raises(ValueError, match="task.constraint.enabled=true applies to the radiolocation task only"):
        gym_config("dqn", tmp_path, "task.constraint.enabled=true")
    assert not (tmp_path / "run").exists()


def test_the_multiplier_rises_above_the_target_rate_falls_below_it_and_keeps_to_its_bounds():
    c = NearCollisionConstraint(ConstraintConfig(enabled=True, target_rate=0.25, lr=2.0, multiplier_max=1.5))
    assert c.multiplier == 0.0
    assert c.observe(_batch([True, True, False, False])) == pytest.approx(0.5)
    assert c.multiplier == pytest.approx(0.5)  # 0 + 2 * (0.5 - 0.25)
    c.observe(_batch([True] * 4))
    assert c.multiplier == pytest.approx(1.5)  # 0.5 + 2 * 0.75 = 2.0, held at the ceiling
    c.observe(_batch([False] * 4))
    assert c.multiplier == pytest.approx(1.0)  # 1.5 - 2 * 0.25
    for _ in range(5):
        c.observe(_batch([False] * 4))
    assert c.multiplier == 0.0  # never negative: a slack constraint costs nothing


def test_the_penalty_is_the_multiplier_in_the_agents_reward_units_where_a_step_had_a_near_collision():
    c = NearCollisionConstraint(ConstraintConfig(enabled=True, multiplier_init=3.0), reward_scale=2.0)
    batch = c.penalize(_batch([True, False, True], reward=1.0))
    assert batch["next", "reward"].flatten().tolist() == [1.0 - 6.0, 1.0, 1.0 - 6.0]


def test_training_keeps_the_cost_in_the_buffer_and_prices_it_at_the_current_multiplier(tmp_path):
    extra = RISING
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, *extra))
    metrics = run_iterations(trainer, 4)
    sampled = trainer.buffer.sample()
    near = sampled["next", "info", "near_collision"]
    assert near.any(), "the buffer keeps each transition's near-collision cost"
    rates = [m["train/near_collision_rate"] for m in metrics]
    multipliers = [m["train/constraint_multiplier"] for m in metrics]
    assert multipliers[0] == pytest.approx(10.0 * rates[0])
    assert multipliers[-1] == pytest.approx(10.0 * sum(rates))
    raw = sampled["next", "reward"].clone()
    priced = trainer.constraint.penalize(sampled.clone())["next", "reward"]
    expected = raw - trainer.constraint.multiplier * trainer.cfg.task.reward_scale * near.float()
    torch.testing.assert_close(priced, expected)
    trainer.close()


def test_the_multiplier_resumes_from_the_checkpoint(tmp_path):
    extra = RISING
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, *extra))
    run_iterations(trainer, 3)
    path = trainer.save_checkpoint()
    saved, expected = trainer.constraint.multiplier, run_iterations(trainer, 2)
    trainer.close()
    assert saved > 0
    resumed = OffPolicyTrainer(resume=path)
    assert resumed.constraint.multiplier == saved
    again = run_iterations(resumed, 2)
    resumed.close()
    assert [m["train/constraint_multiplier"] for m in again] == [m["train/constraint_multiplier"] for m in expected]


def test_without_the_constraint_training_is_unchanged_and_keeps_no_cost(tmp_path):
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path))
    assert trainer.constraint is None
    assert ("next", "info", "near_collision") not in trainer._buffer_keys
    trainer.close()


@pytest.mark.parametrize("algo", ["dqn", "ddpg", "td3"])
def test_every_gradient_update_learns_from_the_penalised_rewards(tmp_path, algo):
    # a large multiplier that barely moves: eq. 10's rewards lie in [0, 3], so a near-collision
    # step's reward the learner sees is below 3 - 49 exactly when the penalty reached it
    extra = [
        "task.constraint.enabled=true",
        "task.constraint.multiplier_init=50.0",
        "task.constraint.lr=0.01",
        "task.constraint.target_rate=0.99",
        "env.safe_distance_m=60.0",
    ]
    trainer = OffPolicyTrainer(radio_config(algo, tmp_path, *extra))
    seen = []
    update = trainer.algo.update

    def spy(batch):
        seen.append((batch["next", "reward"].clone(), batch["next", "info", "near_collision"].clone()))
        return update(batch)

    trainer.algo.update = spy
    run_iterations(trainer, 4)
    trainer.close()
    reward = torch.cat([r for r, _ in seen]).flatten()
    near = torch.cat([n for _, n in seen]).flatten()
    assert near.any() and (~near).any()
    assert (reward[near] < 3.0 - 49.0).all()
    assert (reward[~near] >= 0.0).all()


def test_the_constraint_trains_beside_the_shield_as_a_mask(tmp_path):
    shield = ["task.shield.enabled=true", "task.shield.mode=mask", "task.shield.threshold=0.02"]
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, *RISING, *shield))
    assert trainer.algo.action_mask_key in trainer._buffer_keys
    assert ("next", "info", "near_collision") in trainer._buffer_keys
    metrics = run_iterations(trainer, 3)
    trainer.close()
    rates = [m["train/near_collision_rate"] for m in metrics]
    assert metrics[-1]["train/constraint_multiplier"] == pytest.approx(10.0 * sum(rates))
