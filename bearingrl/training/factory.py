"""Factories, one per component of a training run (env, algorithm, buffer, collector)."""

from __future__ import annotations

from bearingrl.algorithms.base import Algorithm
from bearingrl.algorithms.networks import ObservationLayout
from bearingrl.algorithms.registry import get_algorithm
from bearingrl.config import EnvConfig
from bearingrl.envs.features import FeaturesConfig, make_observation_transform, observation_keys
from bearingrl.envs.make import radiolocation_transforms
from bearingrl.training.config import TrainConfig
from bearingrl.training.episodes import GYM_SUMS, RADIOLOCATION_SUMS, EpisodeSums
from bearingrl.training.shielding import ShieldedEnv, make_shield, mask_key, shielded_collection_policy


def observation_transform(env_config: EnvConfig, features: FeaturesConfig):
    """What a policy trained with ``features`` needs over a base ``RadiolocationEnv``."""
    return make_observation_transform(features, env_config)


def make_env(cfg: TrainConfig, seed: int, num_envs: int | None = None):
    """The training (or, with another seed, evaluation) env with its full transform stack.

    Radiolocation: ``RadiolocationEnv(batch_size=[B])`` + ``InitTracker``, ``KeepRawReward``,
    the reward shaping, the observation features and ``EpisodeSums``; with ``task.shield`` on, the
    env emits the state keys, ``SafetyShield`` follows the features (and ``ActionMask`` in mask
    mode) and the env is a ``ShieldedEnv`` (``bearingrl.training.shielding``). Gymnasium:
    ``GymEnv(name)`` (a ``SerialEnv`` of them when ``B > 1``) + ``InitTracker``, ``EpisodeSums``.
    """
    from torchrl.envs import Compose, InitTracker, SerialEnv, TransformedEnv

    b = cfg.task.num_envs if num_envs is None else num_envs
    if cfg.task.is_radiolocation:
        from bearingrl.envs.radiolocation import RadiolocationEnv

        t = cfg.task
        shield = make_shield(cfg.env, t.shield)
        base = RadiolocationEnv(cfg.env, batch_size=[b], device=cfg.device, seed=seed, emit_state=shield is not None)
        reward = (t.reward, t.reward_params, t.reward_loc, t.reward_scale)
        parts = [InitTracker(), *radiolocation_transforms(cfg.env, t.features, *reward)]
        if shield is None:
            return TransformedEnv(base, Compose(*parts, EpisodeSums(RADIOLOCATION_SUMS)))
        parts.append(shield)
        if shield.mask_key is not None:
            from torchrl.envs import ActionMask

            parts.append(ActionMask(mask_key=shield.mask_key))
        return ShieldedEnv(base, Compose(*parts, EpisodeSums(RADIOLOCATION_SUMS)))
    if b == 1:
        base = make_gym_env(cfg.task.name, cfg.device)
    else:
        base = SerialEnv(b, GymFactory(cfg.task.name, cfg.device))
    base.set_seed(seed)
    return TransformedEnv(base, Compose(InitTracker(), EpisodeSums(GYM_SUMS)))


def make_gym_env(name: str, device: str = "cpu"):
    """``GymEnv`` with categorical (integer) discrete actions, like the radiolocation env."""
    from torchrl.envs.libs.gym import GymEnv

    return GymEnv(name, device=device, categorical_action_encoding=True)


class GymFactory:
    """Picklable env constructor (torchrl uses ``spawn``)."""

    def __init__(self, name: str, device: str):
        self.name, self.device = name, device

    def __call__(self):
        return make_gym_env(self.name, self.device)


def observation_layout(cfg: TrainConfig, env) -> ObservationLayout:
    """The keys the networks read, with shapes from the env's unbatched spec."""
    if cfg.task.is_radiolocation:
        grid, vectors = observation_keys(cfg.task.features)
        if cfg.model.grid_encoder == "none":
            grid = None
    else:
        grid, vectors = None, ["observation"]
    return ObservationLayout.from_spec(env.observation_spec_unbatched, grid, [*vectors, *cfg.model.extra_keys])


def make_algorithm(cfg: TrainConfig, env) -> Algorithm:
    """The learner for ``cfg`` (in ``task.shield`` mask mode it keeps to the env's safe-action mask)."""
    cls = get_algorithm(cfg.algorithm)
    layout = observation_layout(cfg, env)
    key = mask_key(cfg.task.shield)
    return cls(cfg.algo, cfg.model, layout, env.action_spec_unbatched, device=cfg.device, action_mask_key=key)


def make_replay_buffer(cfg: TrainConfig):
    """Uniform ``TensorDictReplayBuffer``, or prioritized (``buffer.prioritized``)."""
    from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer, TensorDictReplayBuffer

    b = cfg.buffer
    storage = LazyTensorStorage(b.size, device=cfg.device)
    if b.prioritized:
        from bearingrl._compat import has_prioritized_replay

        if not has_prioritized_replay():
            raise RuntimeError(
                "buffer.prioritized=true needs torchrl's compiled extension, which does not load here "
                "(torch and torchrl versions do not match; `python -c 'import torchrl._torchrl'` shows why). "
                "Set buffer.prioritized=false or install matching versions."
            )
        return TensorDictPrioritizedReplayBuffer(
            alpha=b.alpha, beta=b.beta, storage=storage, batch_size=b.batch_size, priority_key="td_error"
        )
    return TensorDictReplayBuffer(storage=storage, batch_size=b.batch_size)


def make_collector(cfg: TrainConfig, env, policy):
    """The single-process collector; in ``task.shield`` replace mode the policy is followed by
    ``ShieldActions`` so the collected action is the executed one."""
    from torchrl.collectors import Collector

    c = cfg.collector
    if cfg.task.is_radiolocation:
        policy = shielded_collection_policy(policy, cfg.env, cfg.task.shield)
    return Collector(
        env,
        policy,
        frames_per_batch=c.frames_per_batch,
        total_frames=c.total_frames,
        init_random_frames=c.init_random_frames,
        device=cfg.device,
    )
