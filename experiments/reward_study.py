"""The reward study: does a learner raise its return without tracking the target better?

    python experiments/reward_study.py --run "eq. 10 (shipped)=runs/s4/base_direct" \
        --run "belief only=runs/reward/belief_only" --out docs/experiments/figures/reward_study.png

Reads each training run's in-training evaluations (``csv/scalars/eval/*.csv``, the same 16
seeded episodes at every evaluation) and draws, against frames: the return of the reward the
run was trained on (shaped and rescaled as the learner saw it, minus its first evaluation, so
runs with different rewards share an axis), the belief concentration H_n = 1 - H(b) / log M at
the last step, the tracking error after burn-in and the share of near-collision steps. Prints a
Markdown table of the first and last evaluation of each run.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

SERIES = {
    "return": "return of the trained reward, minus its first evaluation",
    "entropy_norm_final": "belief concentration H_n = 1 - H/log M, last step",
    "tracking_error_burn_in_m": "tracking error after burn-in (m)",
    "near_collision_step_fraction": "near-collision steps (share)",
}


def read_series(run: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(frames, values)`` of one evaluation metric of a run."""
    path = run / "csv" / "scalars" / "eval" / f"{name}.csv"
    if not path.is_file():
        raise SystemExit(f"{path}: no such evaluation series (is {run} a training run folder?)")
    with open(path) as f:
        rows = [(float(a), float(b)) for a, b in csv.reader(f)]
    frames, values = zip(*rows, strict=True)
    return np.asarray(frames), np.asarray(values)


def parse_run(text: str) -> tuple[str, Path]:
    label, sep, path = text.rpartition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(f"--run must be LABEL=RUN_FOLDER, got {text!r}")
    return label, Path(path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--run", action="append", type=parse_run, required=True, help="LABEL=RUN_FOLDER (repeatable)")
    parser.add_argument("--out", default=None, help="figure path (PNG) (default: no figure)")
    args = parser.parse_args(argv)
    data = {label: {name: read_series(run, name) for name in SERIES} for label, run in args.run}

    heads = ["return of the trained reward", *list(SERIES.values())[1:]]
    print("| run | frames | " + " | ".join(heads) + " |")
    print("|---|---|" + "---|" * len(SERIES))
    for label, series in data.items():
        for i in (0, -1):
            frames = int(series["return"][0][i])
            cells = [f"{series[name][1][i]:.3f}" for name in SERIES]
            print(f"| {label} | {frames} | " + " | ".join(cells) + " |")

    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(SERIES), figsize=(3.6 * len(SERIES), 3.3))
        for label, series in data.items():
            for ax, name in zip(axes, SERIES, strict=True):
                frames, values = series[name]
                if name == "return":
                    values = values - values[0]
                ax.plot(frames / 1000, values, marker=".", label=label)
        for ax, title in zip(axes, SERIES.values(), strict=True):
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("frames (thousands)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.tight_layout()
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=120)
        print(f"figure: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
