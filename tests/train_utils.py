"""Tiny training configs shared by the algorithm, training and checkpoint tests.

They start from the dataclass defaults (CNN belief encoder, eager simulator), not from the
shipped configs, and shrink everything so that a collector batch costs milliseconds."""

from __future__ import annotations

from pathlib import Path

from bearingrl.config import apply_overrides
from bearingrl.training.config import TrainConfig, train_config_from_dict

# 200 particles, 4 envs, 10-step episodes, small networks: a collector batch costs milliseconds.
RADIO = [
    "env.n_particles=200",
    "env.bins=20",
    "env.obs_bins=10",
    "env.horizon=10",
    "task.num_envs=4",
    "collector.frames_per_batch=32",
    "collector.total_frames=100000",
    "collector.init_random_frames=32",
    "buffer.size=2000",
    "buffer.batch_size=16",
    "update.utd_ratio=0.5",
    "eval.episodes=2",
    "eval.interval_frames=64",
    "checkpoint.interval_frames=0",
    "model.hidden=[32]",
    "model.embedding_dim=16",
    "model.cnn_channels=[4]",
    "model.grid_hidden=[32]",
    "logger.wandb_mode=disabled",
    "logger.progress_bar=false",
]
GYM = {
    "dqn": ["task.name=CartPole-v1", "task.num_envs=1", "model.hidden=[32]", "eval.max_steps=50"],
    "ddpg": ["task.name=Pendulum-v1", "task.num_envs=1", "model.hidden=[32]", "eval.max_steps=50"],
    "td3": ["task.name=Pendulum-v1", "task.num_envs=1", "model.hidden=[32]", "eval.max_steps=50"],
    "sac": ["task.name=CartPole-v1", "task.num_envs=1", "model.hidden=[32]", "eval.max_steps=50"],
    "csac": ["task.name=Pendulum-v1", "task.num_envs=1", "model.hidden=[32]", "eval.max_steps=50"],
}


def built_in_config(algo: str, overrides: list[str]) -> TrainConfig:
    """The dataclass defaults with ``overrides`` (no YAML file)."""
    return train_config_from_dict(algo, apply_overrides({}, overrides))


# DQN's loss runs eagerly in tests (a compile costs seconds per network shape); the compiled
# path has tests of its own (tests/test_direct_updates.py), which turn it on.
EAGER = {"dqn": ["algo.compile=false"]}


def radio_config(algo: str, run_dir: Path, *extra: str, name: str = "run") -> TrainConfig:
    return built_in_config(algo, [*RADIO, *EAGER.get(algo, []), f"run_dir={run_dir}", f"name={name}", *extra])


def gym_config(algo: str, run_dir: Path, *extra: str, name: str = "run") -> TrainConfig:
    base = [o for o in RADIO if not o.startswith(("env.", "task.num_envs", "eval.episodes"))]
    fixed = [*base, *GYM[algo], *EAGER.get(algo, []), "eval.episodes=1", f"run_dir={run_dir}", f"name={name}"]
    return built_in_config(algo, [*fixed, *extra])


def run_iterations(trainer, n: int) -> list[dict[str, float]]:
    """Metrics of ``n`` more collector iterations, one dict each."""
    out = []
    for _ in range(n):
        trainer.run(max_iterations=1)
        out.append(dict(trainer.last_metrics))
    return out


def train_shipped_tiny(config: str, run_dir: Path, name: str, *extra: str, algo: str = "sac") -> Path:
    """``bearingrl train ALGO --config CONFIG`` (a shipped config) for 256 frames of 2 envs with
    100 particles, a checkpoint every 128 frames; returns the run's folder."""
    from bearingrl.cli import main as cli_main

    overrides = ["collector.total_frames=256", "collector.init_random_frames=128", "collector.frames_per_batch=128"]
    overrides += ["eval.interval_frames=256", "checkpoint.interval_frames=128", "task.num_envs=2"]
    overrides += ["env.n_particles=100", f"run_dir={run_dir}", f"name={name}", "logger.progress_bar=false"]
    assert cli_main(["train", algo, "--config", config, *overrides, *extra, "--wandb", "disabled"]) == 0
    return run_dir / name
