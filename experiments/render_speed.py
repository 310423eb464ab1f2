"""``bearingrl render``'s GIF writer against the one of an earlier commit, in one process.

    python experiments/render_speed.py --before b988599 --reps 2

Records one greedy episode (the v1 world, env seed 3, 100 steps), then writes it as a GIF with
``render_gif`` from ``bearingrl/evaluation/episode_plot.py`` as it was at ``--before`` (read with
``git show``) and as it is now, alternating, ``--reps`` times each; prints the wall seconds of
every run and the ratio of the best ones, and the pixels that differ between the two GIFs in a
few frames.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="the commit whose render_gif is the reference")
    parser.add_argument("--reps", type=int, default=2, help="runs of each (default: %(default)s)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from PIL import Image

    import bearingrl.evaluation.episode_plot as now
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.evaluation.evaluator import record_episode

    root = Path(__file__).resolve().parents[1]
    source = subprocess.run(
        ["git", "show", f"{args.before}:bearingrl/evaluation/episode_plot.py"],
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    with tempfile.TemporaryDirectory() as tmp:
        old_file = Path(tmp) / "episode_plot_before.py"
        old_file.write_text(source)
        spec = importlib.util.spec_from_file_location("episode_plot_before", old_file)
        before = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(before)
        episode = record_episode("greedy", load_eval_set("v1").env, seed=3)
        times: dict[str, list[float]] = {"before": [], "now": []}
        for _ in range(args.reps):
            for name, module in (("before", before), ("now", now)):
                t0 = time.perf_counter()
                module.render_gif(episode, Path(tmp) / f"{name}.gif")
                times[name].append(time.perf_counter() - t0)
        gifs = {name: Image.open(Path(tmp) / f"{name}.gif") for name in times}
        differing = []
        for i in (0, 30, 60, gifs["now"].n_frames - 1):
            frames = []
            for gif in gifs.values():
                gif.seek(i)
                frames.append(np.asarray(gif.convert("RGB")).astype(int))
            differing.append(int((frames[0] != frames[1]).any(-1).sum()))
    for name, values in times.items():
        print(
            f"{name} ({args.before if name == 'before' else 'working tree'}): "
            + ", ".join(f"{v:.1f} s" for v in values)
        )
    print(f"ratio of the best runs: {min(times['before']) / min(times['now']):.2f}x")
    print(f"pixels that differ in frames 0, 30, 60 and the last: {differing}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
