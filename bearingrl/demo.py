"""``bearingrl demo``: a short rollout for newcomers.

Runs a random policy on the default world, prints the tracking error every few steps, and
writes one PNG of the particles, the seeker and target tracks. (Later issues extend the demo
to a comparison of planners.)
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results/demo", help="output folder (default: results/demo)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    parser.add_argument("--steps", type=int, default=100, help="steps to run (default: 100, one episode)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.threads)
    from bearingrl.evaluation.episode_plot import plot_episode_snapshots, record_random_episode

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    episode = record_random_episode(seed=args.seed, steps=args.steps)
    print(f"random policy, default world, seed {args.seed}: tracking error |E[b] - theta| by step")
    for t in range(0, len(episode["tracking_error"]), 10):
        print(f"  step {t + 1:4d}  error {episode['tracking_error'][t]:7.2f} m  H_n {episode['entropy_norm'][t]:.3f}")
    png = plot_episode_snapshots(episode, out / "random_episode.png")
    print(f"figure: {png}")
    return 0
