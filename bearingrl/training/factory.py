"""Factories, one per component of a training run (env, algorithm, buffer, collector)."""

from __future__ import annotations

from bearingrl.algorithms.base import Algorithm
from bearingrl.algorithms.networks import ObservationLayout
from bearingrl.algorithms.registry import get_algorithm
from bearingrl.training.config import TrainConfig
from bearingrl.training.tasks import task_of


def make_env(cfg: TrainConfig, seed: int, num_envs: int | None = None):
    """The training (or, with another seed, evaluation) env of ``cfg``'s task, with its full
    transform stack (``Task.make_env``, ``bearingrl.training.tasks``)."""
    return task_of(cfg).make_env(cfg, seed, cfg.task.num_envs if num_envs is None else num_envs)


def observation_layout(cfg: TrainConfig, env) -> ObservationLayout:
    """The keys the networks read, with shapes from the env's unbatched spec."""
    grid, vectors = task_of(cfg).observation_keys(cfg)
    return ObservationLayout.from_spec(env.observation_spec_unbatched, grid, [*vectors, *cfg.model.extra_keys])


def make_algorithm(cfg: TrainConfig, env) -> Algorithm:
    """The learner for ``cfg`` (in ``task.shield`` mask mode it keeps to the env's safe-action mask)."""
    cls = get_algorithm(cfg.algorithm)
    layout = observation_layout(cfg, env)
    key = cfg.task.shield.mask_key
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
    policy = task_of(cfg).collection_policy(cfg, policy)
    return Collector(
        env,
        policy,
        frames_per_batch=c.frames_per_batch,
        total_frames=c.total_frames,
        init_random_frames=c.init_random_frames,
        device=cfg.device,
    )
