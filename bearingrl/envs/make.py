"""The one place a radiolocation env is assembled: the base env and its transforms, in one order.

``assemble_transforms(env_config, features=..., reward=..., shield=...)`` is that order:
``KeepRawReward`` (the un-shaped eq. 10 objective under ``"reward_raw"``), the named reward
shaping (``bearingrl.envs.transforms.REWARD_TRANSFORMS``) and ``AffineReward(reward_loc,
reward_scale)`` unless it is the identity (when a ``RewardOptions`` is given), then the
observation features (``bearingrl.envs.features``), then the safety shield (and TorchRL's
``ActionMask`` on its mask, in a discrete env's mask mode; ``envs.shield.shield_stack``).
``assemble_env`` puts them over a ``RadiolocationEnv`` that emits the particle state when a
shield reads it. Every env of the package is built here: ``make_radiolocation_env`` (the
gymnasium adapter's), the training env and the spec env of a run (``training.tasks``) and an
exported policy's transforms (``training.policy_io``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

from bearingrl.config import EnvConfig
from bearingrl.envs.features import FeaturesConfig, observation_transforms
from bearingrl.validation import check, check_choice, is_number


def check_reward_options(reward: str, reward_params: Mapping[str, Any] | None, reward_loc: float, reward_scale: float):
    """Raise ``ValueError`` naming the field for a bad reward option (before anything is built)."""
    from bearingrl.envs.transforms import REWARD_TRANSFORMS

    check_choice("reward", reward, REWARD_TRANSFORMS)
    ok = reward_params is None or isinstance(reward_params, Mapping)
    check(ok, "reward_params", "a mapping of parameter names to values", reward_params)
    check(is_number(reward_loc), "reward_loc", "a finite number", reward_loc)
    check(is_number(reward_scale) and reward_scale > 0, "reward_scale", "a finite number > 0", reward_scale)


@dataclass(frozen=True)
class RewardOptions:
    """What the agent learns from, as one object: the named shaping ``name``
    (``bearingrl.envs.transforms.REWARD_TRANSFORMS``) with its ``params``, then the affine map
    ``r' = (shaped r - loc) * scale``. Checked when made (``ValueError`` naming the field)."""

    name: str = "none"
    params: Mapping[str, Any] = field(default_factory=dict)
    loc: float = 0.0
    scale: float = 1.0

    def __post_init__(self) -> None:
        check_reward_options(self.name, self.params, self.loc, self.scale)


def reward_transforms(options: RewardOptions | None = None) -> list:
    """``KeepRawReward``, the named shaping, then ``AffineReward(loc, scale)`` unless it is the
    identity. The agent learns from ``r' = (shaped r - loc) * scale``."""
    from bearingrl.envs.transforms import AffineReward, KeepRawReward, make_reward_transform

    o = options if options is not None else RewardOptions()
    parts = [KeepRawReward(), make_reward_transform(o.name, **dict(o.params or {}))]
    if o.loc != 0.0 or o.scale != 1.0:
        parts.append(AffineReward(o.loc, o.scale))
    return parts


def radiolocation_transforms(
    env_config: EnvConfig, features: FeaturesConfig | None = None, reward: RewardOptions | None = None
) -> list:
    """The reward transforms, then the observation-feature transforms, in order."""
    features = features if features is not None else FeaturesConfig()
    if not isinstance(features, FeaturesConfig):
        raise ValueError(f"features must be a FeaturesConfig, got {type(features).__name__}")
    return [*reward_transforms(reward), *observation_transforms(features, env_config)]


def assemble_transforms(
    env_config: EnvConfig,
    *,
    features: FeaturesConfig | None = None,
    reward: RewardOptions | None = None,
    shield: Any = None,
    action_mask: bool = False,
    before: Sequence[Any] = (),
    after: Sequence[Any] = (),
) -> list:
    """The transforms of a radiolocation env, flat, in the module docstring's order: ``before``
    (e.g. ``InitTracker``), the reward transforms (only when ``reward`` is given), the
    observation features, ``shield`` (a ``SafetyShield`` or ``None``; with ``action_mask``, the
    ``ActionMask`` of its mask mode), then ``after`` (e.g. the trainer's episode sums)."""
    from bearingrl.envs.shield import shield_stack

    features = features if features is not None else FeaturesConfig()
    if not isinstance(features, FeaturesConfig):
        raise ValueError(f"features must be a FeaturesConfig, got {type(features).__name__}")
    parts = [*before, *(reward_transforms(reward) if reward is not None else [])]
    parts.extend(observation_transforms(features, env_config))
    if shield is not None:
        parts = shield_stack(parts, shield, action_mask=action_mask)
    return [*parts, *after]


def assemble_env(
    env_config: EnvConfig,
    batch_size: Sequence[int] | torch.Size = (),
    *,
    seed: int | None = 0,
    device: torch.device | str = "cpu",
    env_class: Any = None,
    **transforms: Any,
):
    """``env_class`` (default TorchRL's ``TransformedEnv``) over ``RadiolocationEnv(env_config,
    batch_size, device, seed)``, which emits the particle state when a shield is among the
    transforms, with ``assemble_transforms(env_config, **transforms)``."""
    from torchrl.envs import Compose, TransformedEnv

    from bearingrl.envs.radiolocation import RadiolocationEnv

    parts = assemble_transforms(env_config, **transforms)
    emit_state = transforms.get("shield") is not None
    base = RadiolocationEnv(env_config, batch_size=batch_size, device=device, seed=seed, emit_state=emit_state)
    return (env_class or TransformedEnv)(base, Compose(*parts))


def make_radiolocation_env(
    env_config: EnvConfig | None = None,
    batch_size: Sequence[int] | torch.Size = (),
    *,
    features: FeaturesConfig | None = None,
    reward: str = "none",
    reward_params: Mapping[str, Any] | None = None,
    reward_loc: float = 0.0,
    reward_scale: float = 1.0,
    device: torch.device | str = "cpu",
    seed: int | None = 0,
):
    """``TransformedEnv(RadiolocationEnv(env_config, batch_size, device, seed), transforms)``.

    Every option is checked (``ValueError`` naming it) before the env is built.
    """
    env_config = env_config if env_config is not None else EnvConfig()
    env_config.validate()
    options = RewardOptions(reward, reward_params or {}, reward_loc, reward_scale)
    if features is not None and not isinstance(features, FeaturesConfig):
        raise ValueError(f"features must be a FeaturesConfig, got {type(features).__name__}")
    return assemble_env(env_config, batch_size, seed=seed, device=device, features=features, reward=options)


__all__ = [
    "RewardOptions",
    "assemble_env",
    "assemble_transforms",
    "check_reward_options",
    "make_radiolocation_env",
    "radiolocation_transforms",
    "reward_transforms",
]
