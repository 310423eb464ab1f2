"""A Lagrangian constraint on the near-collision rate during training (``task.constraint``).

The learner maximises its reward subject to "the share of steps with the true target within
``env.safe_distance_m`` stays at or below ``target_rate``". The Lagrangian relaxation turns that
into a reward ``r - lambda c`` with the cost ``c`` = ``("info", "near_collision")`` of each step,
and a multiplier ``lambda >= 0`` moved by dual gradient ascent after every collected batch:

    lambda <- clip(lambda + lr * (rate - target_rate), 0, multiplier_max)

where ``rate`` is the batch's near-collision share. The replay buffer keeps each transition's
cost, not its penalised reward: every gradient update subtracts the *current* multiplier's
penalty from the sampled rewards, so old transitions are priced as the constraint stands now.
The penalty is in eq. 10's units and goes through the same affine map as the reward the agent
learns from (``task.reward_scale``); ``"reward_raw"`` and every table stay eq. 10.

The cost reads the true target, as eq. 10's tracking term does: a training signal, never an
input of the policy (docs/model.md, "Which quantities are privileged").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from tensordict import TensorDictBase

from bearingrl.validation import check, check_bool, is_number

COST_KEY = ("info", "near_collision")
MULTIPLIER_MAX = 1e4


@dataclass
class ConstraintConfig:
    """``task.constraint``: the near-collision rate the learner must keep to, and the dual step.

    ``target_rate``: the allowed share of steps with a near collision (0.01 = 1 %);
    ``lr``: the multiplier's change per collected batch per unit of ``rate - target_rate``;
    ``multiplier_init``: the multiplier at the first batch; ``multiplier_max``: its ceiling.
    """

    enabled: bool = False
    target_rate: float = 0.01
    lr: float = 50.0
    multiplier_init: float = 0.0
    multiplier_max: float = 100.0

    def __post_init__(self) -> None:
        check_bool("ConstraintConfig.enabled", self.enabled)
        v = self.target_rate
        check(is_number(v) and 0 <= v < 1, "ConstraintConfig.target_rate", "in [0, 1)", v)
        v = self.lr
        check(is_number(v) and 0 < v <= 1e6, "ConstraintConfig.lr", "in (0, 1e+06]", v)
        v = self.multiplier_max
        allowed = f"in (0, {MULTIPLIER_MAX:g}]"
        check(is_number(v) and 0 < v <= MULTIPLIER_MAX, "ConstraintConfig.multiplier_max", allowed, v)
        v = self.multiplier_init
        allowed = f"in [0, multiplier_max={self.multiplier_max:g}]"
        check(is_number(v) and 0 <= v <= self.multiplier_max, "ConstraintConfig.multiplier_init", allowed, v)


class NearCollisionConstraint:
    """The multiplier and its two uses: ``observe`` (dual ascent on a collected batch) and
    ``penalize`` (the current penalty on a sampled batch's rewards).

    Args:
        cfg: the enabled ``ConstraintConfig``.
        reward_scale: ``task.reward_scale``: the agent's rewards are eq. 10's units times it.
    """

    cost_key = COST_KEY

    def __init__(self, cfg: ConstraintConfig, reward_scale: float = 1.0):
        self.cfg = cfg
        self.reward_scale = float(reward_scale)
        self.multiplier = float(cfg.multiplier_init)

    def observe(self, data: TensorDictBase) -> float:
        """One dual step on a collected batch; returns the batch's near-collision rate."""
        rate = float(data.get(("next", *self.cost_key)).float().mean())
        c = self.cfg
        self.multiplier = min(max(self.multiplier + c.lr * (rate - c.target_rate), 0.0), c.multiplier_max)
        return rate

    def penalize(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch`` with ``("next", "reward")`` lowered by the current penalty where the step had
        a near collision (in place; the buffer's copy is untouched)."""
        key = ("next", "reward")
        reward = batch.get(key)
        cost = batch.get(("next", *self.cost_key)).to(reward.dtype).reshape(reward.shape)
        batch.set(key, reward - (self.multiplier * self.reward_scale) * cost)
        return batch

    def state_dict(self) -> dict[str, Any]:
        return {"multiplier": self.multiplier}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.multiplier = float(state["multiplier"])


def make_constraint(cfg: ConstraintConfig, reward_scale: float) -> NearCollisionConstraint | None:
    """The constraint of ``task.constraint``, or ``None`` when it is off."""
    return NearCollisionConstraint(cfg, reward_scale) if cfg.enabled else None
