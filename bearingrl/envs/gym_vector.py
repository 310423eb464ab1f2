"""A batched gymnasium ``VectorEnv`` over one batched ``RadiolocationEnv`` (``batch_size=[B]``).

``gymnasium.make_vec("bearingrl/Radiolocation-v0", num_envs=B,
vectorization_mode="vector_entry_point", **options)`` builds it: the B episodes are simulated
in one batched call per step instead of B Python-level env steps. ``options`` are those of
``gymnasium.make`` (``bearingrl.envs.gym_adapter``) plus ``autoreset_mode``
(``"NextStep"``, the gymnasium default, ``"SameStep"`` or ``"Disabled"``; see gymnasium's
``AutoresetMode``). Observations, actions, rewards and ``info`` are batched as
``SyncVectorEnv`` batches them (``info[key]`` with its ``info["_" + key]`` mask).

Seeding: one generator drives all B envs, so ``reset(seed=s)`` takes one int (or ``None``);
every full ``reset()`` seeds that generator from ``np_random``. Sub-envs that end are reset
with fresh draws from the same stream.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from bearingrl.envs.gym_adapter import (
    RENDER_FPS,
    HorizonSpec,
    ObservationView,
    action_tensor,
    gym_action_space,
    make_torchrl_env,
    split_options,
    step_info,
)


def _with_masks(info: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for key, value in info.items():
        out[key] = value
        out["_" + key] = mask.copy()
    return out


class RadiolocationVectorEnv(HorizonSpec, VectorEnv):
    """``num_envs`` radiolocation episodes as one gymnasium ``VectorEnv`` (see the module docstring).

    Args:
        num_envs: the batch size B (>= 1).
        autoreset_mode: how ended sub-envs are reset (gymnasium's ``AutoresetMode`` or its value).
        device: where the TorchRL env runs.
        max_episode_steps: passed by ``gymnasium.make_vec``; if given it must equal the horizon.
        **options: ``EnvConfig`` fields and ``bearingrl.envs.gym_adapter.GYM_OPTIONS``.
    """

    metadata = {"render_modes": [], "render_fps": RENDER_FPS, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        device: str = "cpu",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **options: Any,
    ):
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        except ValueError:
            valid = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode must be one of {valid}, got {autoreset_mode!r}") from None
        if render_mode is not None:
            raise ValueError(f"render_mode must be None for the vector env (no batched drawing), got {render_mode!r}")
        self.config, self.options = split_options(options, device)
        if max_episode_steps is not None and max_episode_steps != self.config.horizon:
            raise ValueError(
                f"max_episode_steps must equal the horizon ({self.config.horizon}), got {max_episode_steps!r}; "
                "change the episode length with horizon=..."
            )
        self.num_envs = num_envs
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.render_mode = None
        self._env = make_torchrl_env(self.config, self.options, (num_envs,), device)
        self._view = ObservationView(self._env.observation_spec_unbatched, self.options)
        self.single_observation_space = self._view.space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._discrete = self.config.action_space == "discrete"
        self.single_action_space = gym_action_space(self.config)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._td = None
        self._ended = np.zeros(num_envs, dtype=bool)

    @property
    def torchrl_env(self):
        """The batched TorchRL ``TransformedEnv`` this vector env steps."""
        return self._env

    # ------------------------------------------------------------------ reset

    def reset(self, *, seed: int | list | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env, or those in ``options["reset_mask"]`` (a bool array ``[B]``)."""
        if isinstance(seed, list | tuple):
            if any(s is not None for s in seed):
                raise ValueError(
                    "seed must be an int or None: one generator drives all num_envs envs of the batched simulator"
                )
            seed = None
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = self._check_mask(mask)
            if self._td is None:
                raise gymnasium.error.ResetNeeded("call reset() without a reset_mask first")
            if seed is not None:
                raise ValueError("seed must be None when resetting with a reset_mask (the stream continues)")
            td = self._partial_reset(mask)
            self._ended[mask] = False
            return self._view(td), _with_masks(step_info(td), mask)
        super().reset(seed=seed)
        self._env.set_seed(int(self.np_random.integers(2**63 - 1)))
        self._td = self._env.reset()
        self._ended[:] = False
        return self._view(self._td), _with_masks(step_info(self._td), np.ones(self.num_envs, dtype=bool))

    def _check_mask(self, mask) -> np.ndarray:
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            got = f"{type(mask).__name__} {getattr(mask, 'dtype', '')} {list(getattr(mask, 'shape', []))}"
            raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape [{self.num_envs}], got {got}")
        if not mask.any():
            raise ValueError("options['reset_mask'] must have at least one True value")
        return mask

    def _partial_reset(self, mask: np.ndarray):
        """Reset the rows in ``mask`` and carry on the others; the new root TensorDict."""
        if mask.all():
            self._td = self._env.reset()
        else:
            td = self._td.clone(False)
            td.set("_reset", torch.from_numpy(mask).to(self._env.device).view(self.num_envs, 1))
            self._td = self._env.reset(td)
        return self._td

    # ------------------------------------------------------------------ step

    def step(self, actions):
        if self._td is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        action = action_tensor(actions, self._discrete, [self.num_envs])
        if action.dim() == 0 or action.shape[0] != self.num_envs:  # the TensorDict would refuse it unnamed
            expected = f"{[self.num_envs]} (or {[self.num_envs, 1]})" if self._discrete else f"{[self.num_envs, 2]}"
            raise ValueError(f"action must have shape {expected}, got {list(action.shape)}")
        ended = self._ended.copy()
        if self.autoreset_mode == AutoresetMode.DISABLED and ended.any():
            raise gymnasium.error.ResetNeeded(
                f"sub-env(s) {np.flatnonzero(ended).tolist()} ended (truncated at the horizon, "
                f"{self.config.horizon} steps); reset them with reset(options={{'reset_mask': mask}}) before step()"
            )
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and ended.all():
            # every sub-env ended on the last step: this step only resets them
            td = self._partial_reset(ended)
            zeros = np.zeros(self.num_envs, dtype=bool)
            self._ended[:] = False
            return self._view(td), np.zeros(self.num_envs), zeros, zeros.copy(), _with_masks(step_info(td), ~zeros)

        self._td.set("action", action)
        nxt = self._env.step(self._td).get("next")
        obs, info = self._view(nxt), step_info(nxt)
        reward = nxt.get("reward").detach().cpu().numpy().reshape(self.num_envs).astype(np.float64)
        terminated = nxt.get("terminated").detach().cpu().numpy().reshape(self.num_envs).astype(bool)
        truncated = nxt.get("truncated").detach().cpu().numpy().reshape(self.num_envs).astype(bool)
        self._td = nxt
        done = terminated | truncated
        extra: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and ended.any():
            # the ended sub-envs were stepped past their end; they restart now instead
            reset_td = self._partial_reset(ended)
            self._overwrite(obs, info, reset_td, ended)
            reward[ended], terminated[ended], truncated[ended] = 0.0, False, False
            done = terminated | truncated
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            extra = self._final(obs, info, done)
            reset_td = self._partial_reset(done)
            self._overwrite(obs, info, reset_td, done)
        self._ended = done if self.autoreset_mode != AutoresetMode.SAME_STEP else np.zeros(self.num_envs, dtype=bool)
        infos = _with_masks(info, np.ones(self.num_envs, dtype=bool))
        infos.update(extra)
        return obs, reward, terminated, truncated, infos

    def _overwrite(self, obs, info: dict[str, np.ndarray], reset_td, rows: np.ndarray) -> None:
        """Put the fresh episodes' first observation and info in ``rows``."""
        fresh, fresh_info = self._view(reset_td), step_info(reset_td)
        if isinstance(obs, dict):
            for key in obs:
                obs[key][rows] = fresh[key][rows]
        else:
            obs[rows] = fresh[rows]
        for key in info:
            if key in fresh_info:
                info[key][rows] = fresh_info[key][rows]
            else:  # not written at reset (e.g. nothing): an absent value reads 0
                info[key][rows] = 0

    def _final(self, obs, info: dict[str, np.ndarray], done: np.ndarray) -> dict[str, Any]:
        """``final_obs`` / ``final_info`` of the ended rows, as ``SyncVectorEnv`` writes them."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(done):
            final_obs[i] = {k: v[i].copy() for k, v in obs.items()} if isinstance(obs, dict) else obs[i].copy()
        final_info = _with_masks({k: v.copy() for k, v in info.items()}, done)
        return {"final_obs": final_obs, "_final_obs": done.copy(), "final_info": final_info, "_final_info": done.copy()}

    def close_extras(self, **kwargs: Any) -> None:
        self._td = None


__all__ = ["RadiolocationVectorEnv"]
