"""Sanity benchmark (bearingrl bench sanity): the same DDPG/TD3 code on Pendulum-v1, DQN on CartPole-v1.

Each run trains from the shipped ``bearingrl/configs/sanity/<algo>_<env>.yaml`` and stops at
the first deterministic evaluation whose mean return beats the threshold (Pendulum: > -250
within 10k frames; CartPole: >= 475 within 300k frames). Seeds run one after the other (the
machine is small and shared). Writes ``<out>/<run>.json`` per run and ``<out>/table.md``; the
exit status is 1 if a run missed its threshold.

    OMP_NUM_THREADS=1 bearingrl bench sanity --algos td3 ddpg dqn --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from bearingrl.cli.common import positive_int, seed_int

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs" / "sanity"  # the shipped sanity configs
# algorithm -> (config file in CONFIG_DIR, gymnasium id, threshold test, threshold as text)
TASKS = {
    "ddpg": ("ddpg_pendulum.yaml", "Pendulum-v1", lambda r: r > -250.0, "> -250"),
    "td3": ("td3_pendulum.yaml", "Pendulum-v1", lambda r: r > -250.0, "> -250"),
    "dqn": ("dqn_cartpole.yaml", "CartPole-v1", lambda r: r >= 475.0, ">= 475"),
}


def run_one(algo: str, seed: int, out: Path, threads: int) -> dict:
    """Train ``algo`` with ``seed`` until its threshold (or its frame budget); the result row,
    also written to ``<out>/<run>.json``."""
    from bearingrl.training.config import load_train_config
    from bearingrl.training.trainer import OffPolicyTrainer

    filename, env_name, reached, _ = TASKS[algo]
    name = f"{algo}_{env_name.split('-')[0].lower()}_s{seed}"
    cfg = load_train_config(
        algo,
        CONFIG_DIR / filename,
        [f"seed={seed}", f"threads={threads}", f"name={name}", f"run_dir={out / 'runs'}", "logger.progress_bar=false"],
    )
    t0 = time.perf_counter()
    c0 = time.process_time()
    trainer = OffPolicyTrainer(cfg, stop_on_eval=lambda m: reached(m["eval/return"]))
    try:
        summary = trainer.run()
    finally:
        trainer.close()
    result = {
        "algorithm": algo,
        "env": env_name,
        "seed": seed,
        "reached": bool(summary["stopped_early"]),
        "frames": summary["frames"],
        "eval_return": summary["last_eval"].get("eval/return"),
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "eval_s": summary["eval_s"],
        "evals": summary["evals"],
        "load_avg_1min": os.getloadavg()[0],
    }
    (out / f"{name}.json").write_text(json.dumps(result, indent=1))
    print(
        f"{algo} seed {seed}: {'reached' if result['reached'] else 'NOT reached'} at {result['frames']} frames, "
        f"eval {result['eval_return']:.1f}, {result['wall_s']:.0f} s wall",
        flush=True,
    )
    return result


def table(results: list[dict]) -> str:
    """The Markdown table of ``run_one`` rows."""
    columns = [
        "algorithm",
        "env",
        "seed",
        "threshold",
        "reached",
        "frames to threshold",
        "eval return at stop",
        "wall s",
        "of which eval s",
        "CPU s",
        "load (1 min)",
    ]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in results:
        thr = TASKS[r["algorithm"]][3]
        lines.append(
            f"| {r['algorithm'].upper()} | {r['env']} | {r['seed']} | {thr} | {'yes' if r['reached'] else 'no'} | "
            f"{r['frames']:,} | {r['eval_return']:.1f} | {r['wall_s']:.0f} | {r['eval_s']:.0f} | {r['cpu_s']:.0f} | "
            f"{r['load_avg_1min']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algos",
        nargs="+",
        default=["td3", "ddpg", "dqn"],
        choices=sorted(TASKS),
        help="learners to run, in this order (default: td3 ddpg dqn)",
    )
    parser.add_argument(
        "--seeds", nargs="+", type=seed_int, default=[0, 1, 2], help="seeds per learner (default: 0 1 2)"
    )
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")
    parser.add_argument(
        "--out", type=Path, default=Path("results/sanity"), help="output folder (default: results/sanity)"
    )


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    results = [run_one(a, s, args.out, args.threads) for a in args.algos for s in args.seeds]
    text = table(results)
    (args.out / "table.md").write_text(text)
    print(text)
    return 0 if all(r["reached"] for r in results) else 1
