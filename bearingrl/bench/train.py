"""Training throughput (bearingrl bench train ALGO): frames/s, gradient updates/s and where the wall time goes.

Runs the real training loop (``OffPolicyTrainer``: collector, replay buffer, losses, target
updates, evaluation, CSV/wandb logging, checkpoints) on a fixed short budget from the shipped
config (or ``--config``), in a temporary run directory, and prints one Markdown table: per
variant the frames/s and updates/s over the whole run, and the wall seconds of each phase of
the loop (``bearingrl.training.timing.PHASES``; target updates are timed inside the update
and shown on their own).

``--variant NAME:key=value,key=value`` (repeatable) adds settings to compare with the config
as it is; all variants run in this one process, one after the other, ``--repeats`` times
round-robin, so their ratios are comparable on a shared machine. A cell is the median over
repeats, with the min-max range when there are several. Process CPU time is printed next to
wall time: on a loaded machine it is the steadier of the two.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from typing import Any

from bearingrl.bench.timing import write_table
from bearingrl.cli.common import positive_int
from bearingrl.training.timing import PHASES

DEFAULTS = dict(frames=20480, repeats=1, threads=1)


def _variant(text: str) -> tuple[str, list[str]]:
    name, sep, rest = text.partition(":")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--variant must be NAME:key=value[,key=value...], got {text!r}")
    overrides = [kv.strip() for kv in rest.split(",") if kv.strip()]
    bad = [kv for kv in overrides if "=" not in kv]
    if bad:
        raise argparse.ArgumentTypeError(f"--variant {name}: {bad[0]!r} is not key=value")
    return name, overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bearingrl.algorithms.registry import ALGORITHMS

    parser.add_argument(
        "algorithm", choices=list(ALGORITHMS), help="which learner's loop to time (default: none, required)"
    )
    parser.add_argument(
        "--config", default=None, help="a shipped config name or a YAML path (default: the algorithm's shipped config)"
    )
    parser.add_argument(
        "--frames",
        type=positive_int,
        default=DEFAULTS["frames"],
        help=f"frames per run (default: {DEFAULTS['frames']})",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a training-config override for every variant (repeatable) (default: none)",
    )
    parser.add_argument(
        "--variant",
        dest="variants",
        type=_variant,
        action="append",
        default=[],
        metavar="NAME:K=V,K=V",
        help="a variant to time next to the config as it is (repeatable) (default: none)",
    )
    parser.add_argument(
        "--repeats",
        type=positive_int,
        default=DEFAULTS["repeats"],
        help=f"round-robin repeats (default: {DEFAULTS['repeats']})",
    )
    parser.add_argument(
        "--threads",
        type=positive_int,
        default=DEFAULTS["threads"],
        help=f"torch threads (default: {DEFAULTS['threads']})",
    )
    parser.add_argument("--out", default=None, help="also write the table to this Markdown file (default: print only)")


def _config(args: argparse.Namespace, overrides: list[str], run_dir: str):
    from bearingrl.training.config import load_train_config

    fixed = [
        f"collector.total_frames={args.frames}",
        f"threads={args.threads}",
        f"run_dir={run_dir}",
        "logger.progress_bar=false",
    ]
    return load_train_config(args.algorithm, args.config, [*args.overrides, *overrides, *fixed])


def time_run(cfg) -> dict[str, Any]:
    """Train ``cfg`` once; frames, updates, wall and CPU seconds and the seconds per phase."""
    from bearingrl.training.trainer import OffPolicyTrainer

    trainer = OffPolicyTrainer(cfg)
    target = trainer.algo.target_updater
    step = target.step

    def timed_target_step(*a, **k):
        with trainer.clock("target_update"):
            return step(*a, **k)

    target.step = timed_target_step  # an instance attribute: only this run's updater is timed
    cpu0, wall0 = time.process_time(), time.perf_counter()
    try:
        trainer.run()
    finally:
        trainer.close()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    phases = dict(trainer.clock.seconds)
    phases["update"] = phases.get("update", 0.0) - phases.get("target_update", 0.0)
    return {
        "frames": trainer.frames,
        "updates": trainer.algo.num_updates,
        "wall_s": wall,
        "cpu_s": cpu,
        "phases": phases,
    }


def _cell(values: list[float], fmt: str) -> str:
    mid = statistics.median(values)
    if len(values) == 1:
        return format(mid, fmt)
    return f"{format(mid, fmt)} ({format(min(values), fmt)}-{format(max(values), fmt)})"


def render_table(results: dict[str, list[dict[str, Any]]], header: str) -> str:
    """One row per variant: rates, wall and CPU time, then seconds (share of wall) per phase."""
    phases = [
        p
        for p in (*PHASES[:4], "target_update", *PHASES[4:])
        if any(p in r["phases"] for rs in results.values() for r in rs)
    ]
    cols = ["variant", "frames/s", "updates/s", "wall s", "CPU s", *[f"{p} s" for p in phases], "other s"]
    lines = [header, "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for name, runs in results.items():
        row = [
            name,
            _cell([r["frames"] / r["wall_s"] for r in runs], ".0f"),
            _cell([r["updates"] / r["wall_s"] for r in runs], ".0f"),
            _cell([r["wall_s"] for r in runs], ".1f"),
            _cell([r["cpu_s"] for r in runs], ".1f"),
        ]
        for p in phases:
            secs = [r["phases"].get(p, 0.0) for r in runs]
            share = statistics.median([r["phases"].get(p, 0.0) / r["wall_s"] for r in runs])
            row.append(f"{_cell(secs, '.1f')} ({share:.0%})")
        row.append(_cell([r["wall_s"] - sum(r["phases"].values()) for r in runs], ".1f"))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import torch

    from bearingrl.bench.env_throughput import machine_line

    if args.frames < 1 or args.repeats < 1 or args.threads < 1:
        print("bearingrl bench train: --frames, --repeats and --threads must be integers >= 1")
        return 2
    variants = [("config", []), *args.variants]
    names = [n for n, _ in variants]
    if len(set(names)) != len(names):
        print(f"bearingrl bench train: variant names must differ, got {names}")
        return 2
    torch.set_num_threads(args.threads)
    results: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    with tempfile.TemporaryDirectory(prefix="bearingrl-bench-train-") as tmp:
        try:  # every variant's config is checked before any of them trains
            configs = {name: _config(args, overrides, tmp) for name, overrides in variants}
        except (ValueError, FileNotFoundError) as err:
            print(f"bearingrl bench train: {err}")
            return 2
        for rep in range(args.repeats):
            for name, cfg in configs.items():
                cfg.name = f"{name}_r{rep}"
                r = time_run(cfg)
                results[name].append(r)
                print(
                    f"{name} (repeat {rep + 1}/{args.repeats}): {r['frames']} frames, {r['updates']} updates, "
                    f"{r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU",
                    flush=True,
                )
    settings = ", ".join(f"{n}: {' '.join(o) or 'as configured'}" for n, o in variants)
    header = (
        f"Training loop of {args.algorithm} (config {args.config or args.algorithm}; {args.frames} frames per run, "
        f"{args.repeats} repeat(s), round-robin; {' '.join(args.overrides) or 'no extra overrides'}). "
        f"Variants: {settings}. Machine: {machine_line(args.threads)}."
    )
    table = render_table(results, header)
    print(table)
    write_table(table, args.out)
    return 0
