"""Greedy planner latency (bearingrl bench greedy): milliseconds per decision for K samples and N particles.

Each cell times ``GreedyPolicy.__call__`` on the TensorDict of a ``B``-env
``RadiolocationEnv(emit_state=True)`` a few steps into an episode (so the belief is no longer
the prior). Next to it, in the same process and round-robin with it, one env step at the same
``N`` and ``B`` is timed: on a shared machine absolute times move with the load, the ratio
"decision / env step" much less. A cell is the median over repetitions of the mean call time
of a repetition (each at least ``min_time`` seconds), after warm-up calls. ``--compile`` adds
the ``GreedyPolicy(backend="compiled")`` time of every cell (compiled during warm-up, not timed);
``--fused`` the ``GreedyPolicy(backend="fused")`` time (the numba kernel, compiled or loaded
from numba's disk cache during warm-up) and its speed-up over the eager decision, and the
``GreedyPolicy(backend="fused", fused_rng="counter")`` time (the kernel draws its own random
numbers; not the eager planner's draws, the same quantity). Every time is shown with its min-max
range over the repetitions, ``*`` where that range exceeds half the median (``bearingrl.bench.timing``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from datetime import UTC, datetime

import torch

from bearingrl.bench.timing import Timing, measure, spread_note, write_table
from bearingrl.cli.common import nonnegative_int, positive_int, positive_ints, seconds
from bearingrl.sim.sensors import SENSORS

FULL = dict(samples="1,4,16", particles="1000,2000,5000,10000", batch="1", reps=5, warmup=3, min_time=0.2)
QUICK = dict(samples="1", particles="1000", batch="1", reps=2, warmup=1, min_time=0.02)


def _ints(text: str) -> list[int]:
    values = positive_ints(text)
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}")
    return values


def make_cell(
    samples: int,
    particles: int,
    batch: int,
    seed: int = 0,
    compile: bool = False,
    fused: bool = False,
    sensor: str = "bearing",
) -> tuple[Callable[[], None], ...]:
    """``(decide, env_step)`` closures for one cell, then ``decide_compiled`` with ``compile``
    and ``decide_fused``, ``decide_fused_counter`` with ``fused`` (in that order)."""
    from bearingrl.config import EnvConfig
    from bearingrl.envs import RadiolocationEnv
    from bearingrl.policies import GreedyPolicy

    cfg = EnvConfig(n_particles=particles, horizon=1_000_000, sensor=sensor)
    env = RadiolocationEnv(cfg, batch_size=[batch], seed=seed, emit_state=True)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set("action", torch.randint(0, cfg.n_actions, (batch,), generator=gen)))["next"]
    policy = GreedyPolicy(cfg, samples=samples, seed=seed)
    compiled = GreedyPolicy(cfg, samples=samples, seed=seed, backend="compiled") if compile else None
    fast = GreedyPolicy(cfg, samples=samples, seed=seed, backend="fused") if fused else None
    counter = GreedyPolicy(cfg, samples=samples, seed=seed, backend="fused", fused_rng="counter") if fused else None
    actions = torch.randint(0, cfg.n_actions, (batch,), generator=gen)
    step_td = td.clone().set("action", actions)

    def decide() -> None:
        policy(td)

    def env_step() -> None:
        env.step(step_td)

    fns = [decide, env_step]
    if compiled is not None:

        def decide_compiled() -> None:
            compiled(td)

        fns.append(decide_compiled)
    if fast is not None:

        def decide_fused() -> None:
            fast(td)

        def decide_fused_counter() -> None:
            counter(td)

        fns += [decide_fused, decide_fused_counter]
    return tuple(fns)


def rollout_latency(
    samples: int, particles: int, batch: int, steps: int = 200, reps: int = 5, seed: int = 0, sensor: str = "bearing"
) -> dict[str, Timing]:
    """Seconds per decision inside a rollout (``--rollout``): ``env.step`` then ``policy(td)``
    on the fresh TensorDict of every step, as in a collector, timing only the policy call (one
    sample per rollout of ``steps`` decisions, a tenth of them for the slow eager planner;
    ``reps`` rollouts round-robin over the planners, after 20 untimed steps each). Unlike the
    main table, every decision sees new tensors just written by the env step (no cached views,
    caches shared with the env)."""
    from bearingrl.config import EnvConfig
    from bearingrl.envs import RadiolocationEnv
    from bearingrl.policies import GreedyPolicy

    cfg = EnvConfig(n_particles=particles, horizon=1_000_000, sensor=sensor)
    planners = {
        "eager": GreedyPolicy(cfg, samples=samples, seed=seed),
        "fused": GreedyPolicy(cfg, samples=samples, seed=seed, backend="fused"),
        "fused counter RNG": GreedyPolicy(cfg, samples=samples, seed=seed, backend="fused", fused_rng="counter"),
    }
    decide, next_td = {}, {}
    for name, policy in planners.items():
        env = RadiolocationEnv(cfg, batch_size=[batch], seed=seed, emit_state=True)
        box = {"td": env.reset(), "decided": False}

        def step_env(env=env, box=box):  # the untimed env step before each decision
            if box["decided"]:
                box["td"], box["decided"] = env.step(box["td"])["next"], False
            return box["td"]

        def call(td, policy=policy, box=box) -> None:
            box["td"], box["decided"] = policy(td), True

        decide[name], next_td[name] = call, step_env
    inner = {name: max(1, steps // 10 if name == "eager" else steps) for name in planners}
    return measure(decide, reps, inner, warmup=20, setup=next_td)


def run_benchmark(
    samples,
    particles,
    batch,
    reps=5,
    warmup=3,
    min_time=0.2,
    compile=False,
    progress=None,
    fused=False,
    sensor="bearing",
) -> list[dict]:
    cells = {
        (k, n, b): make_cell(k, n, b, compile=compile, fused=fused, sensor=sensor)
        for b in batch
        for n in particles
        for k in samples
    }
    timed = measure(
        {(key, i): fn for key, fns in cells.items() for i, fn in enumerate(fns)},
        reps,
        min_time=min_time,
        warmup=warmup,
        on_repetition=(lambda r: progress(f"repetition {r}/{reps} done")) if progress else None,
    )
    rows = []
    for key, fns in cells.items():
        k, n, b = key
        measured = [timed[(key, i)] for i in range(len(fns))]
        d, s = measured[0].median, measured[1].median
        row = {"K": k, "N": n, "B": b, "ms_per_decision": 1e3 * d, "cpu_ms_per_decision": 1e3 * measured[0].cpu_median}
        row.update(ms_per_env_step=1e3 * s, ratio=d / s, timing_decision=measured[0], timing_env_step=measured[1])
        if compile:
            row["ms_per_decision_compiled"] = 1e3 * measured[2].median
            row["cpu_ms_per_decision_compiled"] = 1e3 * measured[2].cpu_median
            row["timing_compiled"] = measured[2]
        if fused:
            f, c = measured[-2].median, measured[-1].median
            row["ms_per_decision_fused"] = 1e3 * f
            row["cpu_ms_per_decision_fused"] = 1e3 * measured[-2].cpu_median
            row["fused_speedup"] = d / f
            row["ms_per_decision_fused_counter"] = 1e3 * c
            row["cpu_ms_per_decision_fused_counter"] = 1e3 * measured[-1].cpu_median
            row["fused_counter_speedup"] = d / c
            row["timing_fused"], row["timing_fused_counter"] = measured[-2], measured[-1]
        rows.append(row)
    return rows


def markdown(rows: list[dict], info: dict[str, str]) -> str:
    compiled = bool(rows) and "ms_per_decision_compiled" in rows[0]
    fused = bool(rows) and "ms_per_decision_fused" in rows[0]
    header = ["K", "N", "B", "ms / decision", "CPU ms / decision", "ms / env step", "decision / env step"]
    header += ["ms / decision, compiled", "CPU ms / decision, compiled"] if compiled else []
    header += ["ms / decision, fused", "CPU ms / decision, fused", "fused vs eager"] if fused else []
    header += ["ms / decision, fused counter RNG", "CPU ms, fused counter RNG", "counter vs eager"] if fused else []
    lines = [
        f"Greedy planner latency, {info['sensor']} sensor, {info['when']}; {info['cpu']}; {info['software']}; "
        f"{info['threads']} torch thread(s); load average {info['load_start']} (start) / {info['load_end']} (end).",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for r in rows:
        cells = [r["K"], r["N"], r["B"], *_wall_cpu(r, "timing_decision", "ms_per_decision", "cpu_ms_per_decision")]
        env = r.get("timing_env_step")
        cells += [env.cell() if env is not None else f"{r['ms_per_env_step']:.3f}", f"{r['ratio']:.1f}"]
        if compiled:
            cells += _wall_cpu(r, "timing_compiled", "ms_per_decision_compiled", "cpu_ms_per_decision_compiled")
        if fused:
            cells += _wall_cpu(r, "timing_fused", "ms_per_decision_fused", "cpu_ms_per_decision_fused")
            cells.append(f"{r['fused_speedup']:.1f}x")
            cells += _wall_cpu(
                r, "timing_fused_counter", "ms_per_decision_fused_counter", "cpu_ms_per_decision_fused_counter"
            )
            cells.append(f"{r['fused_counter_speedup']:.1f}x")
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines) + "\n\n" + spread_note() + " Ratios and speed-ups use the medians.\n"


def _wall_cpu(row: dict, timing: str, wall: str, cpu: str) -> list[str]:
    """The wall and CPU cells of one measurement: with its spread when the row has its ``Timing``."""
    t = row.get(timing)
    if t is None:
        return [f"{row[wall]:.3f}", f"{row[cpu]:.3f}"]
    return [t.cell(), t.cell(cpu=True)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="a one-cell smoke run (K 1, N 1000)")
    parser.add_argument("--samples", type=_ints, help=f"comma-separated K (default: {FULL['samples']})")
    parser.add_argument("--particles", type=_ints, help=f"comma-separated N (default: {FULL['particles']})")
    parser.add_argument("--batch", type=_ints, help=f"comma-separated B (default: {FULL['batch']})")
    parser.add_argument("--reps", type=positive_int, help=f"repetitions per cell, median (default: {FULL['reps']})")
    parser.add_argument("--warmup", type=nonnegative_int, help=f"warm-up calls per cell (default: {FULL['warmup']})")
    parser.add_argument(
        "--min-time", type=seconds, help=f"seconds per repetition at least (default: {FULL['min_time']})"
    )
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: 1)")
    parser.add_argument(
        "--sensor", choices=sorted(SENSORS), default="bearing", help="the world's sensor (default: bearing)"
    )
    parser.add_argument("--compile", action="store_true", help="also time GreedyPolicy(backend='compiled')")
    parser.add_argument(
        "--fused",
        action="store_true",
        help='also time GreedyPolicy(backend="fused") (the numba kernel) and its speed-up over eager, '
        "with the eager-compatible and the counter RNG",
    )
    parser.add_argument(
        "--rollout",
        action="store_true",
        help="also time eager / fused / fused counter-RNG decisions inside a rollout (fresh TensorDicts)",
    )
    parser.add_argument("--out", default=None, help="also write the Markdown table to this file (default: print only)")


def run(args: argparse.Namespace) -> int:
    from bearingrl.bench.env_throughput import machine_info

    base = QUICK if args.quick else FULL
    torch.set_num_threads(args.threads)
    load_start = machine_info()["load"]
    rows = run_benchmark(
        args.samples or _ints(base["samples"]),
        args.particles or _ints(base["particles"]),
        args.batch or _ints(base["batch"]),
        reps=args.reps or base["reps"],
        warmup=args.warmup if args.warmup is not None else base["warmup"],
        min_time=args.min_time or base["min_time"],
        compile=args.compile,
        fused=args.fused,
        sensor=args.sensor,
        progress=lambda msg: print(msg, file=sys.stderr, flush=True),
    )
    info = machine_info()
    info.update(
        when=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        threads=str(torch.get_num_threads()),
        sensor=args.sensor,
        load_start=load_start,
        load_end=info["load"],
    )
    text = markdown(rows, info)
    if args.rollout:
        lines = ["", "Inside a rollout (ms per decision, `env.step` between decisions; see `rollout_latency`):", ""]
        lines += ["| K | N | B | eager | fused | fused counter RNG |", "|---|---|---|---|---|---|"]
        for r in rows:
            t = rollout_latency(r["K"], r["N"], r["B"], sensor=args.sensor)
            lines.append(f"| {r['K']} | {r['N']} | {r['B']} | " + " | ".join(v.cell() for v in t.values()) + " |")
        text += "\n".join(lines) + "\n"
    print(text)
    write_table(text, args.out)
    return 0
