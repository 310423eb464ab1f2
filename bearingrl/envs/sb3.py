"""stable-baselines3 over the batched simulator: an SB3 ``VecEnv`` adapter.

``make_sb3_vec_env(16, backend="fused", mean_cov=True, belief_grid=False, flatten=True)`` gives
SB3 sixteen envs stepped by one batched simulator (``gymnasium.make_vec(...,
vectorization_mode="vector_entry_point", autoreset_mode="SameStep")``) instead of sixteen
separate envs: about 7x the frames/s of SB3's ``make_vec_env``. Episode ends follow SB3's
convention (``terminal_observation`` and ``TimeLimit.truncated`` in the infos), and SB3's
``seed()`` replays the same starts. Needs ``stable-baselines3`` (``pip install
stable-baselines3``); this module is imported only when used.
"""

from __future__ import annotations

import gymnasium
import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as err:  # an optional dependency
    raise ImportError(
        f"bearingrl.envs.sb3 needs stable-baselines3 ({err}); install it with `pip install stable-baselines3`"
    ) from err


class SB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` API over a gymnasium ``VectorEnv`` in ``SameStep`` autoreset mode (SB3's
    own convention: an ended sub-env already holds its next episode's first observation, and its
    last one is ``info["terminal_observation"]``). Truncation at the horizon is flagged
    ``"TimeLimit.truncated"`` so the replay buffer bootstraps through it."""

    def __init__(self, venv: gymnasium.vector.VectorEnv):
        if venv.metadata["autoreset_mode"] != gymnasium.vector.AutoresetMode.SAME_STEP:
            raise ValueError(f"venv must use autoreset_mode='SameStep', got {venv.metadata['autoreset_mode']}")
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self):
        seed = self._seeds[0] if self._seeds else None  # one generator drives the whole batch
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()
        return obs

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        done = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i] = {
                "terminal_observation": info["final_obs"][i],
                "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
            }
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        raise NotImplementedError("the batched env has no per-sub-env attributes")

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        raise NotImplementedError("the batched env has no per-sub-env methods")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))


def make_sb3_vec_env(num_envs: int, **options) -> SB3VecEnv:
    """``num_envs`` episodes stepped by one batched simulator, as an SB3 ``VecEnv``.

    ``options`` are the gymnasium door's keyword arguments (``EnvConfig`` fields and the
    observation and reward options: ``mean_cov``, ``belief_grid``, ``flatten``, ``reward_loc``,
    ``reward_scale``, ...; docs/sb3.md). About 7x the frames/s of ``make_vec_env`` over as many
    single envs."""
    import bearingrl

    mode = dict(vectorization_mode="vector_entry_point", autoreset_mode="SameStep")
    return SB3VecEnv(gymnasium.make_vec(bearingrl.GYM_ID, num_envs=num_envs, **mode, **options))


# The observation and reward options the recipes below learn with: the pose and the 11 belief
# features, flattened (no belief grid), the reward centred and scaled so values stay of order 1.
OPTIONS = dict(mean_cov=True, belief_grid=False, flatten=True, reward_loc=2.5, reward_scale=5.0)
# SB3 hyper-parameters that learn on ``make_sb3_vec_env(16, backend="fused", **OPTIONS)``
# (docs/sb3.md has their scores against random): DQN in 40k frames (a short horizon, fast soft
# targets per vector step of 16 frames, exploration over the first 30 %), PPO in 1M.
RECIPES = {
    "dqn": dict(
        gamma=0.9,
        learning_rate=1e-3,
        batch_size=128,
        tau=0.15,  # per vector step of 16 frames: 0.01 per frame
        target_update_interval=16,  # in frames: every vector step
        train_freq=1,
        gradient_steps=2,
        learning_starts=1000,
        exploration_fraction=0.3,
        policy_kwargs=dict(net_arch=[128, 128]),
    ),
    "ppo": dict(
        gamma=0.95,
        gae_lambda=0.9,
        n_steps=256,  # per env: 4,096 frames per rollout
        batch_size=512,
        n_epochs=4,
        learning_rate=3e-4,
        ent_coef=0.01,
        clip_range=0.2,
        policy_kwargs=dict(net_arch=[128, 128]),
    ),
}
RECIPE_FRAMES = {"dqn": 40_000, "ppo": 1_000_000}


__all__ = ["OPTIONS", "RECIPES", "RECIPE_FRAMES", "SB3VecEnv", "make_sb3_vec_env"]
