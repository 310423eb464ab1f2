"""Training configuration: one dataclass per concern, one ``TrainConfig`` per algorithm.

``load_train_config("td3", "bearingrl/configs/td3.yaml", ["collector.total_frames=5000"])`` returns a
validated ``TD3TrainConfig``; an unknown key anywhere raises ``ValueError`` listing the valid
keys of its section, and an invalid value names the field and its allowed range. Everything
is checked before any env, network or logger is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from bearingrl.algorithms.ddpg import DDPGConfig
from bearingrl.algorithms.dqn import DQNConfig
from bearingrl.algorithms.networks import ModelConfig
from bearingrl.algorithms.td3 import TD3Config
from bearingrl.config import EnvConfig, deep_merge, from_dict, parse_overrides, to_dict
from bearingrl.envs.features import FeaturesConfig

RADIOLOCATION = "radiolocation"
WANDB_MODES = ("offline", "online", "disabled")


def _int(v: Any, low: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= low


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _fail(where: str, allowed: str, value: Any) -> None:
    raise ValueError(f"{where} must be {allowed}, got {value!r}")


@dataclass
class TaskConfig:
    """What the agent is trained on: ``"radiolocation"`` (the belief MDP, configured by the
    top-level ``env`` section) or a gymnasium id such as ``"Pendulum-v1"`` (sanity checks)."""

    name: str = RADIOLOCATION
    num_envs: int = 16  # B: environments stepped together by the collector
    reward: str = "none"  # a reward-shaping name for bearingrl.envs.transforms.make_reward_transform
    reward_params: dict[str, Any] = field(default_factory=dict)
    # After the shaping, the agent learns from r' = (r - reward_loc) * reward_scale
    # (``AffineReward``); "reward_raw" (eq. 10) is kept unscaled for evaluation.
    reward_loc: float = 0.0
    reward_scale: float = 1.0
    features: FeaturesConfig = field(default_factory=FeaturesConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            _fail("TaskConfig.name", "'radiolocation' or a gymnasium id", self.name)
        if not _int(self.num_envs, 1):
            _fail("TaskConfig.num_envs", "an integer >= 1", self.num_envs)
        if not isinstance(self.reward, str):
            _fail("TaskConfig.reward", "a reward-shaping name", self.reward)
        if not isinstance(self.reward_params, dict):
            _fail("TaskConfig.reward_params", "a mapping", self.reward_params)
        if self.name != RADIOLOCATION and (self.reward != "none" or self.reward_params):
            _fail("TaskConfig.reward", "'none' for gymnasium tasks", self.reward)
        if not _finite(self.reward_loc):
            _fail("TaskConfig.reward_loc", "a finite number", self.reward_loc)
        if not _finite(self.reward_scale) or self.reward_scale <= 0:
            _fail("TaskConfig.reward_scale", "a finite number > 0", self.reward_scale)
        if self.name != RADIOLOCATION and (self.reward_loc != 0 or self.reward_scale != 1):
            pair = (self.reward_loc, self.reward_scale)
            _fail("TaskConfig.reward_loc and reward_scale", "0 and 1 for gymnasium tasks", pair)

    @property
    def is_radiolocation(self) -> bool:
        return self.name == RADIOLOCATION


@dataclass
class CollectorConfig:
    total_frames: int = 500_000
    frames_per_batch: int = 1_024  # across all num_envs environments
    init_random_frames: int = 10_000  # uniformly random actions first (rounded up to a batch)
    learning_starts: int | None = None  # frames before the first update; None = init_random_frames

    def __post_init__(self) -> None:
        for name in ("total_frames", "frames_per_batch"):
            if not _int(getattr(self, name), 1):
                _fail(f"CollectorConfig.{name}", "an integer >= 1", getattr(self, name))
        if not _int(self.init_random_frames, 0):
            _fail("CollectorConfig.init_random_frames", "an integer >= 0", self.init_random_frames)
        if self.learning_starts is not None and not _int(self.learning_starts, 0):
            _fail("CollectorConfig.learning_starts", "null or an integer >= 0", self.learning_starts)


@dataclass
class BufferConfig:
    size: int = 100_000
    batch_size: int = 256
    prioritized: bool = False  # needs torchrl's compiled extension
    alpha: float = 0.6
    beta: float = 0.4
    in_checkpoint: bool = True  # store the buffer in checkpoints (exact resume)

    def __post_init__(self) -> None:
        for name in ("size", "batch_size"):
            if not _int(getattr(self, name), 1):
                _fail(f"BufferConfig.{name}", "an integer >= 1", getattr(self, name))
        for name in ("prioritized", "in_checkpoint"):
            if not isinstance(getattr(self, name), bool):
                _fail(f"BufferConfig.{name}", "true or false", getattr(self, name))
        for name in ("alpha", "beta"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not 0 <= v <= 1:
                _fail(f"BufferConfig.{name}", "in [0, 1]", v)


@dataclass
class UpdateConfig:
    utd_ratio: float = 1.0  # gradient updates per collected frame

    def __post_init__(self) -> None:
        v = self.utd_ratio
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or not 0 < v <= 64:
            _fail("UpdateConfig.utd_ratio", "in (0, 64]", v)


@dataclass
class EvalConfig:
    interval_frames: int = 20_000  # 0 = only at the end
    episodes: int = 16  # radiolocation: one batched env of this size; gym: sequential episodes
    seed_offset: int = 1_000  # the evaluation env is seeded seed + seed_offset, every time
    max_steps: int = 1_000  # per gym episode (radiolocation episodes last env.horizon steps)
    burn_in_steps: int = 20  # tracking error is also reported after this many steps (SPEC 8)

    def __post_init__(self) -> None:
        if not _int(self.interval_frames, 0):
            _fail("EvalConfig.interval_frames", "an integer >= 0", self.interval_frames)
        for name in ("episodes", "max_steps"):
            if not _int(getattr(self, name), 1):
                _fail(f"EvalConfig.{name}", "an integer >= 1", getattr(self, name))
        for name in ("seed_offset", "burn_in_steps"):
            if not _int(getattr(self, name), 0):
                _fail(f"EvalConfig.{name}", "an integer >= 0", getattr(self, name))


@dataclass
class LoggerConfig:
    csv: bool = True
    wandb_mode: str = "offline"  # "offline" | "online" | "disabled"; `--wandb` overrides it
    project: str = "bearingrl"
    group: str | None = None
    progress_bar: bool = True

    def __post_init__(self) -> None:
        if self.wandb_mode not in WANDB_MODES:
            _fail("LoggerConfig.wandb_mode", f"one of {list(WANDB_MODES)}", self.wandb_mode)


@dataclass
class CheckpointConfig:
    interval_frames: int = 50_000  # 0 = only at the end
    keep: int = 3  # most recent checkpoints kept (plus latest.pt)

    def __post_init__(self) -> None:
        if not _int(self.interval_frames, 0):
            _fail("CheckpointConfig.interval_frames", "an integer >= 0", self.interval_frames)
        if not _int(self.keep, 1):
            _fail("CheckpointConfig.keep", "an integer >= 1", self.keep)


@dataclass
class TrainConfig:
    """Everything a training run needs; the resolved copy is saved with the run and its checkpoints."""

    algorithm: str = ""
    seed: int = 0
    threads: int = 1  # torch intra-op threads (one is often fastest on small shared CPUs)
    device: str = "cpu"
    run_dir: str = "runs"  # runs are written to run_dir/name
    name: str | None = None  # None = <algorithm>_<task>_s<seed>_<timestamp>
    env: EnvConfig = field(default_factory=EnvConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    update: UpdateConfig = field(default_factory=UpdateConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)

    def __post_init__(self) -> None:
        if not _int(self.seed, 0):
            _fail("TrainConfig.seed", "an integer >= 0", self.seed)
        if not _int(self.threads, 1):
            _fail("TrainConfig.threads", "an integer >= 1", self.threads)
        if self.name is not None and (not isinstance(self.name, str) or "/" in self.name or not self.name):
            _fail("TrainConfig.name", "null or a non-empty name without '/'", self.name)
        if self.buffer.batch_size > self.buffer.size:
            _fail("BufferConfig.batch_size", f"at most buffer.size={self.buffer.size}", self.buffer.batch_size)
        b = self.task.num_envs
        if self.collector.frames_per_batch % b:
            _fail(
                "CollectorConfig.frames_per_batch", f"a multiple of task.num_envs={b}", self.collector.frames_per_batch
            )


@dataclass
class DQNTrainConfig(TrainConfig):
    algorithm: str = "dqn"
    algo: DQNConfig = field(default_factory=DQNConfig)


@dataclass
class DDPGTrainConfig(TrainConfig):
    algorithm: str = "ddpg"
    algo: DDPGConfig = field(default_factory=DDPGConfig)


@dataclass
class TD3TrainConfig(TrainConfig):
    algorithm: str = "td3"
    algo: TD3Config = field(default_factory=TD3Config)


TRAIN_CONFIGS: dict[str, type[TrainConfig]] = {"dqn": DQNTrainConfig, "ddpg": DDPGTrainConfig, "td3": TD3TrainConfig}
ACTION_SPACES = {"dqn": "discrete", "ddpg": "continuous", "td3": "continuous"}


def train_config_from_dict(algorithm: str, data: dict[str, Any]) -> TrainConfig:
    """Validate a nested dict into the algorithm's ``TrainConfig``."""
    if algorithm not in TRAIN_CONFIGS:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose one of {sorted(TRAIN_CONFIGS)}")
    data = dict(data)
    given = data.get("algorithm", algorithm)
    if given != algorithm:
        raise ValueError(f"this config is for algorithm {given!r}, not {algorithm!r}")
    data["algorithm"] = algorithm
    env = data.get("env")
    if env is None or isinstance(env, dict):  # the action space follows the algorithm unless given
        data["env"] = {"action_space": ACTION_SPACES[algorithm], **(env or {})}
    cfg = from_dict(TRAIN_CONFIGS[algorithm], data, where=f"{algorithm} config")
    check_compatible(cfg)
    return cfg


def load_train_config(
    algorithm: str, path: str | Path | None = None, overrides: list[str] | None = None
) -> TrainConfig:
    """YAML file (optional) + dotted ``key=value`` overrides -> a validated ``TrainConfig``."""
    data: dict[str, Any] = {}
    if path is not None:
        loaded = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(loaded, dict):
            raise ValueError(f"{path}: the top level must be a mapping")
        data = loaded
    data = deep_merge(data, parse_overrides(overrides))
    return train_config_from_dict(algorithm, data)


def check_compatible(cfg: TrainConfig) -> None:
    """Cross-section checks that need no env (the action space against the algorithm)."""
    if cfg.task.is_radiolocation:
        needed = ACTION_SPACES[cfg.algorithm]
        if cfg.env.action_space != needed:
            raise ValueError(f"{cfg.algorithm} needs env.action_space={needed!r}, got {cfg.env.action_space!r}")
        if cfg.model.grid_encoder == "none" and not cfg.task.features.mean_cov:
            raise ValueError(
                "model.grid_encoder='none' (no belief grid input) needs task.features.mean_cov=true, "
                "otherwise the network sees only the seeker pose; allowed: mean_cov=true, or grid_encoder 'cnn' | 'mlp'"
            )
    elif cfg.task.features != FeaturesConfig():
        raise ValueError("task.features apply to the radiolocation task only")


def config_to_dict(cfg: TrainConfig) -> dict[str, Any]:
    return to_dict(cfg)


def config_from_saved(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a config saved by ``config_to_dict`` (it names its algorithm)."""
    return train_config_from_dict(data["algorithm"], data)


def flat_config(cfg: TrainConfig) -> dict[str, Any]:
    """``{"algo.tau": 0.005, ...}`` for loggers that want flat hyper-parameters."""
    out: dict[str, Any] = {}

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out[prefix] = node

    walk("", to_dict(cfg))
    return out


__all__ = [
    "BufferConfig",
    "CheckpointConfig",
    "CollectorConfig",
    "DDPGTrainConfig",
    "DQNTrainConfig",
    "EvalConfig",
    "LoggerConfig",
    "TD3TrainConfig",
    "TRAIN_CONFIGS",
    "TaskConfig",
    "TrainConfig",
    "UpdateConfig",
    "check_compatible",
    "config_from_saved",
    "config_to_dict",
    "flat_config",
    "load_train_config",
    "train_config_from_dict",
]
