"""The safety shield in a training run (``task.shield``, docs/training.md "Training with the shield").

With the shield on, the training env and the evaluation env are ``RadiolocationEnv(emit_state=True)``
with ``bearingrl.envs.SafetyShield`` over the observation transforms, so an unsafe action is never
executed. What the learner sees depends on ``task.shield.mode``:

- ``"mask"`` (DQN): the shield writes the safe-action mask ``MASK_KEY`` into every observation,
  torchrl's ``ActionMask`` puts it on the action spec (the warm-up random actions are drawn from
  the safe ones), and the ``QValueModule`` and ``EGreedyModule`` read it (``action_mask_key``), so
  every collected action is one the mask allows and the target's next action too.
- ``"replace"`` (any learner): ``ShieldActions`` runs the shield's rule after the policy and its
  exploration, and ``ShieldedEnv.rand_action`` after the warm-up random actions, so the replay
  buffer holds the action the env executed (the env's own shield then finds nothing to replace).

A policy exported from such a run is evaluated with the same shield (``policy_io``).
"""

from __future__ import annotations

from typing import Any

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.envs import TransformedEnv

from bearingrl.config import EnvConfig
from bearingrl.envs.shield import STATE_KEYS, SafetyShield

MASK_KEY = "action_mask"  # where the mask mode's safe-action mask is, bool [*B, A]


def mask_key(shield_cfg) -> str | None:
    """``MASK_KEY`` when ``shield_cfg`` (a ``ShieldConfig``) is on in mask mode, else ``None``."""
    return MASK_KEY if shield_cfg.enabled and shield_cfg.mode == "mask" else None


def make_shield(env_config: EnvConfig, shield_cfg) -> SafetyShield | None:
    """The ``SafetyShield`` a ``ShieldConfig`` describes (``None`` when it is off); in mask mode
    it also writes ``MASK_KEY``."""
    if not shield_cfg.enabled:
        return None
    return SafetyShield(
        env_config,
        threshold=shield_cfg.threshold,
        safe_distance_m=shield_cfg.safe_distance_m,
        mask_key=mask_key(shield_cfg),
    )


class ShieldActions(TensorDictModuleBase):
    """The shield's rule as a module after a policy: replaces ``"action"`` in place where it is
    unsafe (``SafetyShield.apply``), so a collector records the action the env executes. Reads
    the state keys of an env built with ``emit_state=True``."""

    def __init__(self, shield: SafetyShield):
        super().__init__()
        self.shield = shield
        self.in_keys = [*STATE_KEYS, "action"]
        self.out_keys = ["action"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.shield.apply(tensordict)


def shielded_collection_policy(policy: TensorDictModuleBase, env_config: EnvConfig, shield_cfg) -> Any:
    """``policy`` followed by ``ShieldActions`` in replace mode; ``policy`` unchanged otherwise
    (off, or mask mode, where the policy keeps to the mask itself)."""
    if not shield_cfg.enabled or shield_cfg.mode != "replace":
        return policy
    return TensorDictSequential(policy, ShieldActions(make_shield(env_config, shield_cfg)))


class ShieldedEnv(TransformedEnv):
    """A ``TransformedEnv`` whose ``rand_action`` (the collector's warm-up frames) passes the
    random action through the ``SafetyShield`` in its transforms, so the recorded random action
    is the executed one. With ``ActionMask`` in the stack the random action is already drawn
    from the safe ones and the shield leaves it as it is."""

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        out = super().rand_action(tensordict)
        parts = getattr(self.transform, "transforms", [self.transform])
        shields = [t for t in parts if isinstance(t, SafetyShield)]
        return shields[0].apply(out) if shields else out


__all__ = ["MASK_KEY", "ShieldActions", "ShieldedEnv", "make_shield", "mask_key", "shielded_collection_policy"]
