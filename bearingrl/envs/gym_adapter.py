"""A gymnasium view of one radiolocation environment (B = 1, numpy observations).

``gymnasium.make("bearingrl/Radiolocation-v0", **EnvConfig fields)`` once ``bearingrl``
is imported. Observations are a ``Dict`` with ``"belief"`` ``Box(0, 1, (m_obs, m_obs))``
and ``"seeker"`` ``Box(-1, 1, (4,))``; actions are ``Discrete(n_headings + 1)`` or
``Box(-1, 1, (2,))``. Rewards are floats; episodes end by truncation at the horizon
(``terminated`` is always False). ``info`` holds the reward terms and metrics as floats.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from bearingrl.config import EnvConfig


class RadiolocationGymEnv(gymnasium.Env):
    """Gymnasium adapter over an unbatched ``RadiolocationEnv``."""

    metadata = {"render_modes": []}

    def __init__(self, device: str = "cpu", **config_fields: Any):
        from bearingrl.envs.radiolocation import RadiolocationEnv

        self.config = EnvConfig(**config_fields)
        self._env = RadiolocationEnv(self.config, batch_size=(), device=device, seed=0)
        m = self.config.obs_bins
        self.observation_space = spaces.Dict(
            {
                "belief": spaces.Box(0.0, 1.0, shape=(m, m), dtype=np.float32),
                "seeker": spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32),
            }
        )
        if self.config.action_space == "discrete":
            self.action_space = spaces.Discrete(self.config.n_actions)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    @staticmethod
    def _obs(td) -> dict[str, np.ndarray]:
        return {
            "belief": td["belief"].detach().cpu().numpy().astype(np.float32),
            "seeker": td["seeker"].detach().cpu().numpy().astype(np.float32).clip(-1.0, 1.0),
        }

    @staticmethod
    def _info(td) -> dict[str, Any]:
        info = {f"reward_{k}": float(td["reward_terms", k]) for k in ("entropy", "tracking", "collision")}
        info["tracking_error"] = float(td["info", "tracking_error"])
        info["near_collision"] = bool(td["info", "near_collision"])
        info["entropy_norm"] = float(td["info", "entropy_norm"])
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(seed)
        elif self._np_random is not None and not hasattr(self, "_seeded_once"):
            self._env.set_seed(int(self.np_random.integers(2**31)))
        self._seeded_once = True
        td = self._env.reset()
        return self._obs(td), self._info(td)

    def step(self, action):
        if self.config.action_space == "discrete":
            a = torch.as_tensor(int(np.asarray(action).reshape(())), dtype=torch.int64)
        else:
            a = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(2))
        td = self._env.step(self._pack(a))["next"]
        self._last = td
        return self._obs(td), float(td["reward"]), False, bool(td["truncated"]), self._info(td)

    def _pack(self, action: torch.Tensor):
        from tensordict import TensorDict

        return TensorDict({"action": action.to(self._env.device)}, batch_size=())
