"""One gradient update (bearingrl bench update): ms per update of each way to compute it.

For each learner (``--algos``, default dqn and td3; sac has the ``torchrl`` way only) with its
shipped config, one process builds one run per way to compute the update and fills its replay
buffer with the same random-policy frames, then times ``algo.update(batch)`` (loss, backward,
optimiser step, target update where due) on freshly sampled batches (sampling is not timed),
round-robin over the ways:

- ``direct``: TD3's loss computed on the batch's tensors (``update_impl: direct``; DQN has
  no direct update any more);
- ``torchrl``: TorchRL's own loss module through tensordict, eagerly (TD3 ``update_impl:
  torchrl``, DQN ``compile: false``);
- ``torchrl+compile``: the same loss module's forward (DQN: ``compile: true``, the shipped way)
  or ``value_loss``/``actor_loss`` (TD3) under ``torch.compile`` (compiled on the untimed
  warm-up calls).

The table gives ms per update (median and range over the repetitions) and each way's ratio to
the learner's first way; the rule of docs/performance.md: TorchRL's path is the only one where
it comes within 10 % of a direct one.
"""

from __future__ import annotations

import argparse
import tempfile
from typing import Any

from bearingrl.cli.common import nonnegative_int, positive_int

DEFAULTS = dict(algos="dqn,td3", reps=7, inner=50, warmup=20, threads=1)
WAYS = ("direct", "torchrl", "torchrl+compile")
OWN_WAYS = {"dqn": ("torchrl", "torchrl+compile"), "sac": ("torchrl",)}  # the ways a learner has


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algos", default=DEFAULTS["algos"], help="learners, comma-separated (default: %(default)s)")
    parser.add_argument(
        "--ways", default=",".join(WAYS), help=f"ways to compute the update, from {list(WAYS)} (default: %(default)s)"
    )
    parser.add_argument(
        "--reps", type=positive_int, default=DEFAULTS["reps"], help="repetitions (default: %(default)s)"
    )
    parser.add_argument(
        "--inner", type=positive_int, default=DEFAULTS["inner"], help="updates per repetition (default: %(default)s)"
    )
    parser.add_argument(
        "--warmup",
        type=nonnegative_int,
        default=DEFAULTS["warmup"],
        help="untimed updates first (default: %(default)s)",
    )
    parser.add_argument(
        "--threads", type=positive_int, default=DEFAULTS["threads"], help="torch threads (default: %(default)s)"
    )
    parser.add_argument("--out", default=None, help="also write the table to this Markdown file (default: print only)")


def _trainer(algorithm: str, way: str, run_dir: str):
    """A run of the shipped config whose buffer holds ``buffer.batch_size`` x 8 random frames."""
    from bearingrl.training.config import load_train_config
    from bearingrl.training.trainer import OffPolicyTrainer

    probe = load_train_config(algorithm)
    frames = probe.buffer.batch_size * 8
    if algorithm == "dqn":
        way_overrides = [f"algo.compile={str(way == 'torchrl+compile').lower()}"]
    elif algorithm == "sac":
        way_overrides = []  # DiscreteSACLoss, eager: its only way
    else:
        way_overrides = [f"algo.update_impl={'direct' if way == 'direct' else 'torchrl'}"]
    cfg = load_train_config(
        algorithm,
        None,
        [
            *way_overrides,
            f"collector.init_random_frames={frames}",
            f"collector.total_frames={frames}",
            "eval.interval_frames=0",
            "checkpoint.interval_frames=0",
            "logger.wandb_mode=disabled",
            "logger.csv=false",
            "logger.progress_bar=false",
            f"run_dir={run_dir}",
            f"name={algorithm}-{way.replace('+', '-')}",
        ],
    )
    trainer = OffPolicyTrainer(cfg)
    batches = frames // cfg.collector.frames_per_batch
    trainer.run(max_iterations=batches)  # random frames only: no update before init_random_frames
    if way == "torchrl+compile" and algorithm == "td3":  # DQN compiles its own (algo.compile)
        import torch

        loss = trainer.algo.loss
        loss.value_loss = torch.compile(loss.value_loss)
        loss.actor_loss = torch.compile(loss.actor_loss)
    return trainer


def measure_updates(algorithm: str, ways: list[str], reps: int, inner: int, warmup: int) -> dict[str, Any]:
    """``{way: Timing}`` of one update of ``algorithm`` (seconds per update)."""
    from bearingrl.bench.timing import measure

    with tempfile.TemporaryDirectory(prefix="bearingrl-bench-update-") as tmp:
        trainers = {way: _trainer(algorithm, way, tmp) for way in ways}
        try:
            contenders = {way: t.algo.update for way, t in trainers.items()}
            setups = {way: t.buffer.sample for way, t in trainers.items()}
            return measure(contenders, reps=reps, inner=inner, warmup=warmup, setup=setups)
        finally:
            for t in trainers.values():
                t.close()


def render_table(timings: dict[str, dict[str, Any]], header: str) -> str:
    from bearingrl.bench.timing import spread_note

    lines = [header, "", "| learner | way | ms per update | x first way |", "|---|---|---|---|"]
    for algorithm, by_way in timings.items():
        base = next(iter(by_way.values()))
        for way, timing in by_way.items():
            lines.append(f"| {algorithm} | {way} | {timing.cell(1e3, 3)} | {timing.median / base.median:.2f} |")
    return "\n".join([*lines, "", spread_note()])


def run(args: argparse.Namespace) -> int:
    import torch

    from bearingrl.algorithms.registry import ALGORITHMS
    from bearingrl.bench.env_throughput import machine_line
    from bearingrl.bench.timing import write_table

    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    ways = [w.strip() for w in args.ways.split(",") if w.strip()]
    bad = [a for a in algos if a not in ALGORITHMS or a == "ddpg"] + [w for w in ways if w not in WAYS]
    if not algos or not ways or bad or args.threads < 1:
        print(
            f"bearingrl bench update: --algos from ['dqn', 'td3', 'sac'], --ways from {list(WAYS)}, --threads >= 1; "
            f"got {bad or algos or ways}"
        )
        return 2
    torch.set_num_threads(args.threads)
    timings = {}
    for algorithm in algos:
        own = [w for w in ways if w in OWN_WAYS.get(algorithm, WAYS)]  # DQN: DQNLoss only; SAC: eager
        if not own:
            continue
        timings[algorithm] = measure_updates(algorithm, own, args.reps, args.inner, args.warmup)
        print(f"{algorithm}: " + ", ".join(f"{w} {t.median * 1e3:.3f} ms" for w, t in timings[algorithm].items()))
    header = (
        f"One gradient update of the shipped configs ({args.reps} repetitions of {args.inner} updates, "
        f"{args.warmup} warm-up, round-robin). Machine: {machine_line(args.threads)}."
    )
    table = render_table(timings, header)
    print(table)
    write_table(table, args.out)
    return 0
