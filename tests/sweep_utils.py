"""The tiny sweep of the sweep tests: 2 settings x 2 seeds of a 128-frame DQN, 4 evaluation episodes."""

from __future__ import annotations

from pathlib import Path

import yaml

TINY = [
    "env.n_particles=100",
    "env.bins=20",
    "env.obs_bins=10",
    "env.horizon=20",
    "task.num_envs=4",
    "collector.frames_per_batch=32",
    "collector.total_frames=128",
    "collector.init_random_frames=32",
    "buffer.size=1000",
    "buffer.batch_size=16",
    "update.utd_ratio=0.25",
    "eval.episodes=2",
    "eval.interval_frames=64",
    "eval.burn_in_steps=5",  # shorter than the 20-step episodes, so the tracking curve is defined
    "checkpoint.interval_frames=64",
    "model.hidden=[16]",
    "model.embedding_dim=8",
    "model.cnn_channels=[2]",
    "model.grid_hidden=[16]",
    "algo.compile=false",  # DQN's loss eagerly: a compile costs seconds per trial
]
TINY_EVAL = {
    "set": "v1",
    "episodes": 4,
    "chunk_size": 4,
    "burn_in_steps": 5,
    "env": {"n_particles": 100, "bins": 20, "obs_bins": 10, "horizon": 20},
}
FAILING = "s01-seed1"


def tiny_sweep(path: Path, name: str = "tiny", **changes) -> Path:
    data = {
        "name": name,
        "algorithm": "dqn",
        "overrides": [*TINY, "logger.wandb_mode=offline"],
        "seeds": [0, 1],
        "space": {"env.lambda_collision": [1.0, 5.0]},
        "evaluation": TINY_EVAL,
        "max_failures": 1,
        **changes,
    }
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
