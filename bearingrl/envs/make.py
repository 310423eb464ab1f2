"""One function that builds the radiolocation env with its reward and observation transforms.

``make_radiolocation_env(env_config, batch_size, features=..., reward=..., ...)`` returns a
TorchRL ``TransformedEnv``: ``RadiolocationEnv`` + ``radiolocation_transforms(...)``, i.e.
``KeepRawReward`` (the un-shaped eq. 10 objective under ``"reward_raw"``), the named reward
shaping (``bearingrl.envs.transforms.REWARD_TRANSFORMS``), ``AffineReward(reward_loc,
reward_scale)`` unless it is the identity, then the observation features
(``bearingrl.envs.features``). The gymnasium adapter is built on it; the training factory
composes the same transforms (plus its own bookkeeping).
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
    from torchrl.envs import Compose, TransformedEnv

    from bearingrl.envs.radiolocation import RadiolocationEnv

    env_config = env_config if env_config is not None else EnvConfig()
    env_config.validate()
    options = RewardOptions(reward, reward_params or {}, reward_loc, reward_scale)
    parts = radiolocation_transforms(env_config, features, options)
    base = RadiolocationEnv(env_config, batch_size=batch_size, device=device, seed=seed)
    return TransformedEnv(base, Compose(*parts))


__all__ = [
    "RewardOptions",
    "check_reward_options",
    "make_radiolocation_env",
    "radiolocation_transforms",
    "reward_transforms",
]
