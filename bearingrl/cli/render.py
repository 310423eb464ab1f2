"""``bearingrl render``: one episode of a policy as an animated GIF (Pillow; no ffmpeg).

Example: ``bearingrl render --policy greedy --seed 3 --out ep.gif``. The episode uses the
evaluation set's world with env seed ``--seed`` (B = 1); ``--png`` also writes the
4-panel progression figure.
"""

from __future__ import annotations

import argparse

from bearingrl.cli.common import (
    add_set_argument,
    add_threads_argument,
    describe,
    policies_from_args,
    positive_int,
    scenario_from_args,
    seed_int,
    set_threads,
    writable_file,
)

FPS_MAX = 100  # GIF frame durations are in hundredths of a second


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument(
        "--policy",
        default="greedy",
        help="policy spec: random, greedy, greedy:K=16, or a checkpoint path (default: greedy)",
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="env seed of the episode (default: 0)")
    parser.add_argument("--out", default="episode.gif", help="GIF path (default: episode.gif)")
    parser.add_argument("--eval-set", default="v1", help="evaluation set whose world is used (default: v1)")
    add_set_argument(parser)
    parser.add_argument("--steps", type=positive_int, default=None, help="steps to render (default: the horizon)")
    parser.add_argument("--fps", type=fps_int, default=8, help=f"frames per second, 1 to {FPS_MAX} (default: 8)")
    parser.add_argument("--every", type=positive_int, default=1, help="render every k-th step (default: 1)")
    parser.add_argument("--png", default=None, help="also write the progression panel to this PNG")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_threads_argument(parser)


def fps_int(text: str) -> int:
    """An ``argparse`` type: frames per second in ``[1, FPS_MAX]`` (a GIF frame lasts at least 10 ms)."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not 1 <= value <= FPS_MAX:
        raise argparse.ArgumentTypeError(f"frames per second must be an integer in [1, {FPS_MAX}], got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    set_threads(args.threads)
    from bearingrl.evaluation.episode_plot import plot_episode_snapshots, render_gif
    from bearingrl.evaluation.evaluator import record_episode
    from bearingrl.evaluation.policy_spec import PolicyError

    # Every argument and both output paths are checked before the episode runs.
    eval_set = scenario_from_args(args)
    (policy,) = policies_from_args(args.policy, "--policy", eval_set.env, single=True)
    writable_file(args.out, "--out", (".gif",))
    if args.png:
        writable_file(args.png, "--png", (".png",))
    try:
        episode = record_episode(policy, eval_set.env, seed=args.seed, steps=args.steps)
    except PolicyError as err:
        print(f"error: {err}")
        return 1
    path = render_gif(episode, args.out, fps=args.fps, every=args.every, progress=not args.no_progress)
    final = episode["tracking_error"][-1]
    print(f"animation: {path} ({len(episode['frames'])} states; final tracking error {final:.1f} m)")
    if args.png:
        print(f"figure: {plot_episode_snapshots(episode, args.png)}")
    return 0
