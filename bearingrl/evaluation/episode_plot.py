"""Record one episode with its particles and draw progression snapshots (seed figs. 1 and 3)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

# Okabe-Ito, colour-blind safe.
COLOURS = {"seeker": "#0072B2", "target": "#D55E00", "particles": "#009E73", "estimate": "#CC79A7"}


def record_random_episode(seed: int = 0, steps: int = 100, config=None) -> dict[str, Any]:
    """Run a uniformly random discrete policy on one env and keep every step's state."""
    from bearingrl.config import EnvConfig
    from bearingrl.envs import RadiolocationEnv

    cfg = config if config is not None else EnvConfig()
    env = RadiolocationEnv(cfg, batch_size=(), seed=seed, emit_state=True)
    gen = torch.Generator().manual_seed(seed + 1)
    td = env.reset()
    frames = [_frame(td)]
    errors, entropies = [], []
    for _ in range(min(steps, cfg.horizon)):
        if cfg.action_space == "discrete":
            action = torch.randint(cfg.n_actions, (), generator=gen)
        else:
            action = torch.rand(2, generator=gen) * 2 - 1
        td = env.step(td.set("action", action))["next"]
        frames.append(_frame(td))
        errors.append(float(td["info", "tracking_error"]))
        entropies.append(float(td["info", "entropy_norm"]))
    return {"config": cfg, "frames": frames, "tracking_error": errors, "entropy_norm": entropies}


def _frame(td) -> dict[str, np.ndarray]:
    return {
        "particles": td["state", "particles"].numpy().copy(),
        "seeker": td["state", "seeker"].numpy().copy(),
        "target": td["state", "target"].numpy().copy(),
    }


def plot_episode_snapshots(episode: dict[str, Any], path: str | Path, times: list[int] | None = None) -> Path:
    """Four panels: particles, seeker and target tracks so far, the safe-distance circle.

    Axes are east (x) and north (y) in metres, so north is up as on a map.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = episode["config"]
    frames = episode["frames"]
    last = len(frames) - 1
    times = times or sorted({0, last // 3, 2 * last // 3, last})
    fig, axes = plt.subplots(1, len(times), figsize=(4 * len(times), 4.2), squeeze=False)
    seeker_track = np.stack([f["seeker"][:2] for f in frames])
    target_track = np.stack([f["target"][:2] for f in frames])
    for ax, t in zip(axes[0], times):
        f = frames[t]
        ax.scatter(f["particles"][:, 1], f["particles"][:, 0], s=1, alpha=0.3, color=COLOURS["particles"], label="particles")
        ax.plot(seeker_track[: t + 1, 1], seeker_track[: t + 1, 0], color=COLOURS["seeker"], lw=1.5, label="seeker")
        ax.plot(target_track[: t + 1, 1], target_track[: t + 1, 0], color=COLOURS["target"], lw=1.5, ls="--", label="target")
        ax.plot(f["seeker"][1], f["seeker"][0], "o", color=COLOURS["seeker"])
        ax.plot(f["target"][1], f["target"][0], "*", color=COLOURS["target"], ms=10)
        mean = f["particles"][:, :2].mean(0)
        ax.plot(mean[1], mean[0], "x", color=COLOURS["estimate"], ms=8, mew=2, label="estimate")
        circle = plt.Circle((f["seeker"][1], f["seeker"][0]), cfg.safe_distance_m, fill=False, color=COLOURS["seeker"], ls=":")
        ax.add_patch(circle)
        ax.set_xlim(0, cfg.domain_size_m)
        ax.set_ylim(0, cfg.domain_size_m)
        ax.set_aspect("equal")
        ax.set_title(f"step {t}")
        ax.set_xlabel("east (m)")
    axes[0][0].set_ylabel("north (m)")
    axes[0][0].legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path
