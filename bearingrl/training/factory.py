"""Factories, one per component of a training run (env, algorithm, buffer, collector)."""

from __future__ import annotations

from typing import Any

from bearingrl.algorithms.base import Algorithm
from bearingrl.algorithms.networks import ObservationLayout
from bearingrl.algorithms.registry import get_algorithm
from bearingrl.config import EnvConfig
from bearingrl.envs.features import FeaturesConfig, make_observation_transform, observation_keys, observation_transforms
from bearingrl.training.config import TrainConfig
from bearingrl.training.episodes import GYM_SUMS, RADIOLOCATION_SUMS, EpisodeSums


def reward_transforms(name: str, params: dict[str, Any], loc: float = 0.0, scale: float = 1.0) -> list:
    """``KeepRawReward`` (eq. 10 kept under ``"reward_raw"``), the named shaping, then
    ``AffineReward(loc, scale)`` unless it is the identity."""
    try:
        from bearingrl.envs.transforms import AffineReward, KeepRawReward, make_reward_transform
    except ImportError as err:  # pragma: no cover - the module ships with the package
        raise ImportError(f"reward shaping needs bearingrl.envs.transforms ({err})") from err
    parts = [KeepRawReward(), make_reward_transform(name, **params)]
    if loc != 0.0 or scale != 1.0:
        parts.append(AffineReward(loc, scale))
    return parts


def observation_transform(env_config: EnvConfig, features: FeaturesConfig):
    """What a policy trained with ``features`` needs over a base ``RadiolocationEnv``."""
    return make_observation_transform(features, env_config)


def make_env(cfg: TrainConfig, seed: int, num_envs: int | None = None):
    """The training (or, with another seed, evaluation) env with its full transform stack.

    Radiolocation: ``RadiolocationEnv(batch_size=[B])`` + ``InitTracker``, ``KeepRawReward``,
    the reward shaping, the observation features and ``EpisodeSums``. Gymnasium:
    ``GymEnv(name)`` (a ``SerialEnv`` of them when ``B > 1``) + ``InitTracker``, ``EpisodeSums``.
    """
    from torchrl.envs import Compose, InitTracker, SerialEnv, TransformedEnv

    b = cfg.task.num_envs if num_envs is None else num_envs
    if cfg.task.is_radiolocation:
        from bearingrl.envs.radiolocation import RadiolocationEnv

        base = RadiolocationEnv(cfg.env, batch_size=[b], device=cfg.device, seed=seed)
        t = cfg.task
        parts = [InitTracker(), *reward_transforms(t.reward, t.reward_params, t.reward_loc, t.reward_scale)]
        parts += observation_transforms(cfg.task.features, cfg.env)
        parts.append(EpisodeSums(RADIOLOCATION_SUMS))
        return TransformedEnv(base, Compose(*parts))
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
    cls = get_algorithm(cfg.algorithm)
    return cls(cfg.algo, cfg.model, observation_layout(cfg, env), env.action_spec_unbatched, device=cfg.device)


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
    from torchrl.collectors import Collector

    c = cfg.collector
    return Collector(
        env,
        policy,
        frames_per_batch=c.frames_per_batch,
        total_frames=c.total_frames,
        init_random_frames=c.init_random_frames,
        device=cfg.device,
    )

