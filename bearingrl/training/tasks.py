"""What the generic trainer trains on: a ``Task`` builds the env and says how to read it.

``OffPolicyTrainer`` and the factories know no task: they ask ``task_of(cfg)`` for

- the env (``make_env``: training or evaluation, with its transforms, the shield included) and
  the one-env env a policy's specs come from (``spec_env``);
- the keys the networks read (``observation_keys``), the evaluation's episodes and length;
- the collection policy (``collection_policy``: the shield's replace mode wraps it);
- the batch metrics beyond the reward (``batch_metrics``);
- an optional constraint on the updates (``make_constraint``: the near-collision Lagrangian);
- a short name for run folders.

(Which config sections a task takes is checked with the config, before a task is asked:
``bearingrl.training.config.check_compatible``.)

Two tasks implement it: ``RadiolocationTask`` (``task.name: radiolocation``, the belief MDP)
and ``GymnasiumTask`` (any other ``task.name``: a gymnasium id, the sanity checks). A new task
is a subclass and an entry in ``TASKS``.
"""

from __future__ import annotations

from typing import Any

from tensordict import TensorDictBase

from bearingrl.training.config import RADIOLOCATION, TrainConfig


class Task:
    """The interface, with the defaults of a task that adds nothing to a plain env."""

    name = "task"
    sums: dict[str, Any] = {"return": "reward"}  # EpisodeSums of the env: name -> per-step key

    def make_env(self, cfg: TrainConfig, seed: int, num_envs: int):
        raise NotImplementedError

    def spec_env(self, cfg: TrainConfig):
        """A one-env env with the observations and actions a policy for ``cfg`` reads and writes."""
        return self.make_env(cfg, seed=0, num_envs=1)

    def observation_keys(self, cfg: TrainConfig) -> tuple[str | None, list[str]]:
        """``(grid key or None, vector keys)`` the networks read."""
        return None, ["observation"]

    def eval_num_envs(self, cfg: TrainConfig) -> int:
        """Envs of the evaluation env (1: its episodes run one after the other)."""
        return 1

    def eval_max_steps(self, cfg: TrainConfig) -> int:
        return cfg.eval.max_steps

    def collection_policy(self, cfg: TrainConfig, policy):
        """The policy the collector runs (the learner's, unless the task wraps it)."""
        return policy

    def batch_metrics(self, next_data: TensorDictBase) -> dict[str, float]:
        """``train/...`` means over a collected batch's ``"next"`` beyond the reward."""
        return {}

    def make_constraint(self, cfg: TrainConfig):
        """A constraint on the updates (``observe``, ``penalize``, ``cost_key``, ``multiplier``,
        ``state_dict``), or None."""
        return None

    def short_name(self, cfg: TrainConfig) -> str:
        return cfg.task.name.split("-")[0].lower()


class RadiolocationTask(Task):
    """The belief MDP: ``RadiolocationEnv`` + the reward shaping, features, shield and sums."""

    name = RADIOLOCATION

    @property
    def sums(self) -> dict[str, Any]:
        from bearingrl.training.episodes import RADIOLOCATION_SUMS

        return RADIOLOCATION_SUMS

    def make_env(self, cfg: TrainConfig, seed: int, num_envs: int):
        """``RadiolocationEnv(batch_size=[B])`` + ``InitTracker``, ``KeepRawReward``, the reward
        shaping, the observation features and ``EpisodeSums``; with ``task.shield`` on, the env
        emits the state keys, ``SafetyShield`` follows the features (and ``ActionMask`` in mask
        mode) and the env is a ``ShieldedEnv``."""
        from torchrl.envs import InitTracker

        from bearingrl.envs.make import assemble_env
        from bearingrl.envs.shield import ShieldedEnv, make_shield
        from bearingrl.training.episodes import EpisodeSums

        t = cfg.task
        shield = make_shield(cfg.env, t.shield)
        return assemble_env(
            cfg.env,
            [num_envs],
            seed=seed,
            device=cfg.device,
            env_class=ShieldedEnv if shield is not None else None,
            features=t.features,
            reward=t.reward_options,
            shield=shield,
            action_mask=True,
            before=[InitTracker()],
            after=[EpisodeSums(self.sums)],
        )

    def spec_env(self, cfg: TrainConfig):
        """One env with the observation features (what an exported policy reads) and, when the
        shield writes a mask, the shield (a network may read the mask: shield mode ``project``)."""
        from bearingrl.envs.make import assemble_env
        from bearingrl.envs.shield import make_shield

        shield = make_shield(cfg.env, cfg.task.shield) if cfg.task.shield.mask_key is not None else None
        return assemble_env(cfg.env, [1], seed=0, features=cfg.task.features, shield=shield)

    def observation_keys(self, cfg: TrainConfig) -> tuple[str | None, list[str]]:
        from bearingrl.envs.features import observation_keys

        grid, vectors = observation_keys(cfg.task.features)
        return (None if cfg.model.grid_encoder == "none" else grid), vectors

    def eval_num_envs(self, cfg: TrainConfig) -> int:
        return cfg.eval.episodes  # one batched rollout: every episode at once

    def eval_max_steps(self, cfg: TrainConfig) -> int:
        return cfg.env.horizon

    def collection_policy(self, cfg: TrainConfig, policy):
        from bearingrl.envs.shield import shielded_collection_policy

        return shielded_collection_policy(policy, cfg.env, cfg.task.shield)

    def batch_metrics(self, next_data: TensorDictBase) -> dict[str, float]:
        out: dict[str, float] = {}
        keys = next_data.keys(True)
        if "reward_raw" in keys:
            out["train/reward_raw"] = float(next_data.get("reward_raw").mean())
        for term in ("entropy", "tracking", "collision"):
            if ("reward_terms", term) in keys:
                out[f"train/term_{term}"] = float(next_data.get(("reward_terms", term)).mean())
        if ("info", "tracking_error") in keys:
            out["train/tracking_error_m"] = float(next_data.get(("info", "tracking_error")).mean())
            out["train/near_collision_rate"] = float(next_data.get(("info", "near_collision")).float().mean())
            out["train/entropy_norm"] = float(next_data.get(("info", "entropy_norm")).mean())
        return out

    def make_constraint(self, cfg: TrainConfig):
        from bearingrl.training.constraint import make_constraint

        return make_constraint(cfg.task.constraint, cfg.task.reward_scale)

    def short_name(self, cfg: TrainConfig) -> str:
        return "radio"


class GymnasiumTask(Task):
    """A gymnasium id through TorchRL's ``GymEnv`` (a ``SerialEnv`` of them when ``B > 1``) +
    ``InitTracker`` and ``EpisodeSums``; categorical (integer) discrete actions, like the
    radiolocation env."""

    name = "gymnasium"

    def make_env(self, cfg: TrainConfig, seed: int, num_envs: int):
        from torchrl.envs import Compose, InitTracker, SerialEnv, TransformedEnv

        from bearingrl.training.episodes import EpisodeSums

        if num_envs == 1:
            base = make_gym_env(cfg.task.name, cfg.device)
        else:
            base = SerialEnv(num_envs, GymFactory(cfg.task.name, cfg.device))
        base.set_seed(seed)
        return TransformedEnv(base, Compose(InitTracker(), EpisodeSums(self.sums)))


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


TASKS: dict[str, Task] = {RADIOLOCATION: RadiolocationTask()}
GYMNASIUM = GymnasiumTask()


def task_of(cfg: TrainConfig) -> Task:
    """The task ``cfg.task.name`` names (a gymnasium id for any name ``TASKS`` lacks)."""
    return TASKS.get(cfg.task.name, GYMNASIUM)


__all__ = ["GYMNASIUM", "TASKS", "GymFactory", "GymnasiumTask", "RadiolocationTask", "Task", "make_gym_env", "task_of"]
