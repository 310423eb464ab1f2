"""Time to quality (``bearingrl bench quality RECIPE_DIR ...``): how long each seed of a trained
recipe took to reach the quality it ships with, read from the seeds' own training logs.

A recipe's policy per seed is the mean of its last checkpoints' weights, so the time to its
shipped quality is the seed's whole training run: the wall seconds its loop logged at its last
frame (``csv/scalars/time/elapsed_s.csv``). Beside it, the time at which the seed's in-training
evaluation (``csv/scalars/eval/tracking_error_burn_in_m.csv``, a few episodes each, so a trailing
mean over ``--window`` evaluations) came within ``--tolerance`` of its final value and stayed
there: how much of the budget the quality needed. A row per recipe folder gives the median over
its seeds with the min-max range, the median frames per second of the loop's batches (steady
against pauses and neighbours, unlike the wall time), and the machine the seeds' provenance
names. Nothing is trained or timed here: the figures are those of the runs as they ran, so the
wall times carry whatever else ran beside them (two seeds at a time on two cores is the recipe's
default).
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import dataclass
from pathlib import Path

from bearingrl.yamlio import load_yaml

DEFAULTS = dict(window=3, tolerance=0.10)
ERROR_METRIC, ELAPSED_METRIC, FPS_METRIC = "eval/tracking_error_burn_in_m", "time/elapsed_s", "time/fps"
ERROR_LOG, ELAPSED_LOG, FPS_LOG = (Path("csv/scalars") / f"{m}.csv" for m in (ERROR_METRIC, ELAPSED_METRIC, FPS_METRIC))


def _yaml_of(path: Path) -> dict:
    """A run's YAML file as a dict (empty when it is missing)."""
    return (load_yaml(path.read_text()) or {}) if path.is_file() else {}


def time_to_quality(
    errors: list[tuple[float, float]], elapsed: list[tuple[float, float]], window: int, tolerance: float
) -> float:
    """Seconds until the trailing mean of ``window`` evaluations' ``errors`` came within
    ``tolerance`` (a fraction) of its last value and stayed there; the time is that of the last
    logged batch at or before the evaluation's frame. ``ValueError`` for an empty log."""
    if not errors or not elapsed:
        raise ValueError("time_to_quality needs at least one evaluation and one timed batch")
    values = [e for _, e in errors]
    smooth = [statistics.fmean(values[max(0, i - window + 1) : i + 1]) for i in range(len(values))]
    bound = smooth[-1] * (1 + tolerance)
    first = len(smooth) - 1
    while first > 0 and smooth[first - 1] <= bound:
        first -= 1
    frame = errors[first][0]
    before = [s for f, s in elapsed if f <= frame]
    return before[-1] if before else elapsed[0][1]


@dataclass(frozen=True)
class SeedTiming:
    """One seed's training run as its logs say."""

    seed_dir: Path
    frames: int
    wall_s: float
    frames_per_s: float  # median over the loop's batches
    quality_s: float  # time_to_quality
    final_error_m: float  # the trailing mean of the last evaluations
    cpu: str


def seed_timing(seed_dir: Path, window: int, tolerance: float) -> SeedTiming:
    """``SeedTiming`` of one trained seed folder (``ValueError`` naming a missing log)."""
    from bearingrl.sweep.adapter import read_curve  # the one reader of a run's CSV log

    curves = {}
    for metric, log in ((ERROR_METRIC, ERROR_LOG), (ELAPSED_METRIC, ELAPSED_LOG), (FPS_METRIC, FPS_LOG)):
        if not (seed_dir / log).is_file():
            raise ValueError(f"{seed_dir}: no {log} (is it a finished training run?)")
        curve = read_curve(seed_dir, metric)
        if curve is None:
            raise ValueError(f"{seed_dir}: its training logs are empty")
        order = curve[0].argsort(kind="stable")
        curves[metric] = list(zip(curve[0][order].tolist(), curve[1][order].tolist()))
    errors, elapsed, fps = curves[ERROR_METRIC], curves[ELAPSED_METRIC], curves[FPS_METRIC]
    provenance = seed_dir / "provenance.yaml"
    machine = _yaml_of(provenance).get("machine", {})
    cpu = f"{machine.get('cpu', '?')}, {machine.get('cpu_count', '?')} cores"
    tail = [e for _, e in errors[-window:]]
    return SeedTiming(
        seed_dir=seed_dir,
        frames=int(elapsed[-1][0]),
        wall_s=elapsed[-1][1],
        frames_per_s=statistics.median(v for _, v in fps),
        quality_s=time_to_quality(errors, elapsed, window, tolerance),
        final_error_m=statistics.fmean(tail),
        cpu=cpu,
    )


def recipe_seeds(folder: Path) -> list[Path]:
    """The trained seed folders of a recipe folder (``FOLDER/seeds/s*``), or ``FOLDER`` itself
    when it is one training run."""
    if (folder / ELAPSED_LOG).is_file():
        return [folder]
    seeds = sorted(p for p in (folder / "seeds").glob("s*") if p.is_dir())
    if not seeds:
        raise ValueError(f"{folder}: neither a recipe folder (seeds/s*) nor a training run")
    return seeds


def _cell(values: list[float], scale: float = 1.0, digits: int = 1) -> str:
    values = [v * scale for v in values]
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.median(values):.{digits}f} [{min(values):.{digits}f}, {max(values):.{digits}f}]"


def quality_table(folders: list[Path], window: int, tolerance: float) -> str:
    """The Markdown table, a row per folder (module docstring)."""
    lines = [
        f"| recipe | algorithm | seeds | frames | training (min) | frames/s | to within {100 * tolerance:.0f} % "
        "of the final evaluation (min) | final in-training error (m) | machine |",
        "|---|---|---:|---:|---|---|---|---|---|",
    ]
    for folder in folders:
        seeds = [seed_timing(s, window, tolerance) for s in recipe_seeds(folder)]
        config = _yaml_of(seeds[0].seed_dir / "config.yaml")
        frames = sorted({s.frames for s in seeds})
        lines.append(
            f"| {folder.name} | {config.get('algorithm', '?')} | {len(seeds)} | {'/'.join(f'{f:,}' for f in frames)} | "
            f"{_cell([s.wall_s for s in seeds], 1 / 60)} | {_cell([s.frames_per_s for s in seeds], digits=0)} | "
            f"{_cell([s.quality_s for s in seeds], 1 / 60)} | {_cell([s.final_error_m for s in seeds], digits=2)} | "
            f"{'; '.join(sorted({s.cpu for s in seeds}))} |"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "folders",
        nargs="+",
        type=Path,
        help="recipe folders (runs/recipes/NAME) or training runs (default: none, required)",
    )
    parser.add_argument(
        "--window",
        type=int,
        default=DEFAULTS["window"],
        help=f"evaluations in the trailing mean (default: {DEFAULTS['window']})",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=DEFAULTS["tolerance"],
        help=f"how close to the final evaluation counts as there, a fraction (default: {DEFAULTS['tolerance']})",
    )
    parser.add_argument(
        "--out", default=None, help="also write the table to this Markdown file (default: print it only)"
    )


def run(args: argparse.Namespace) -> int:
    from bearingrl.cli.common import UsageError

    if not isinstance(args.window, int) or args.window < 1:
        raise UsageError("--window", f"must be an integer >= 1, got {args.window!r}")
    if not 0 <= args.tolerance <= 1:
        raise UsageError("--tolerance", f"must be in [0, 1], got {args.tolerance!r}")
    for folder in args.folders:
        if not folder.is_dir():
            raise UsageError("folders", f"{folder} is not a folder")
    try:
        table = quality_table(list(args.folders), args.window, args.tolerance)
    except ValueError as err:
        print(f"bearingrl bench quality: {err}")
        return 1
    print(table)
    if args.out:
        from bearingrl.files import atomic_write_text

        atomic_write_text(Path(args.out), table + "\n")
    return 0


__all__ = ["SeedTiming", "quality_table", "recipe_seeds", "seed_timing", "time_to_quality"]
