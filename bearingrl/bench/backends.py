"""Simulator backends head to head (bearingrl bench backends): eager, compiled, fused; the TorchRL wrapper's cost.

All numbers of one table come from one process, round-robin, so ratios compare like with
like on a shared machine. Each cell is the median over repetitions of the mean step time,
with the min-max range next to it and a ``*`` where that range exceeds half the median
(``bearingrl.bench.timing``).
The bare step advances its own state (as the env does), from the state right after reset.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from bearingrl.bench.timing import measure, spread_note, stamp, write_table
from bearingrl.cli.common import positive_int
from bearingrl.config import MAX_EMITTERS
from bearingrl.sim import BACKENDS


def _load() -> str:
    try:
        return "loadavg " + " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "loadavg unknown"


def _contenders(b: int, n: int, backend: str, device: str, emitters: int = 1):
    """(first call s, bare step fn, env step fn) for one backend and shape (``emitters``: K, the
    bare step then advances ``b * K`` rows)."""
    from bearingrl import EnvConfig, RadiolocationEnv
    from bearingrl.sim.emitters import to_rows

    cfg = EnvConfig(n_particles=n, backend=backend, n_emitters=emitters)
    env = RadiolocationEnv(cfg, batch_size=[b], device=device, seed=0)
    td = env.reset()
    td["action"] = torch.zeros(b, dtype=torch.int64, device=device)
    sim, gen = env.simulator, torch.Generator(device=device).manual_seed(0)
    velocity = to_rows(env.action_to_velocity(td["action"]), emitters)
    box = [env.sim_state]
    t0 = time.perf_counter()
    box[0] = sim.step_and_summarise(box[0], velocity, gen)[0]
    first_call_s = time.perf_counter() - t0

    def bare():
        box[0] = sim.step_and_summarise(box[0], velocity, gen)[0]

    def wrapped():
        env.step(td)

    for _ in range(3):
        bare()
        wrapped()
    return first_call_s, bare, wrapped


def bench_backends(
    batches, particles, reps: int = 5, device: str = "cpu", backends=BACKENDS, emitters=(1,)
) -> list[dict]:
    """Rows of ``{B, N, K, backend, first_call_s, step_ms, step_cpu_ms, env_step_ms, env_steps_s,
    mpu_s, wrapper_overhead}`` (medians; ``mpu_s`` counts ``B * N * K`` particle updates a step)
    and the ``Timing`` of each measurement, ``step_timing`` and ``env_timing``. Every ``K`` of
    one ``(B, N)`` is timed in the same round-robin, so their ratio compares like with like."""
    rows = []
    for n in particles:
        for b in batches:
            inner = max(3, min(300, int(2e6 // (b * n * max(emitters)))))
            contenders = {(name, k): _contenders(b, n, name, device, k) for k in emitters for name in backends}
            fns = {}
            for name, (_, bare, wrapped) in contenders.items():
                fns[(name, "bare")], fns[(name, "env")] = bare, wrapped
            measured = measure(fns, reps, inner)  # round-robin so noise hits every variant alike
            for name, (first_call_s, _, _) in contenders.items():
                bare_timing, env_timing = measured[(name, "bare")], measured[(name, "env")]
                step, step_cpu, env_step = bare_timing.median, bare_timing.cpu_median, env_timing.median
                backend, k = name
                rows.append(
                    dict(
                        B=b,
                        N=n,
                        K=k,
                        backend=backend,
                        first_call_s=first_call_s,
                        step_ms=step * 1e3,
                        step_cpu_ms=step_cpu * 1e3,
                        env_step_ms=env_step * 1e3,
                        env_steps_s=b / step,
                        mpu_s=b * n * k / step / 1e6,
                        wrapper_overhead=env_step / step - 1.0,
                        step_timing=bare_timing,
                        env_timing=env_timing,
                    )
                )
    return rows


def format_table(rows: list[dict]) -> str:
    lines = [
        "| B | N | K | backend | first call (s) | bare step (ms) | bare step, CPU (ms) | env-steps/s "
        "| M particle-updates/s | vs eager | TorchRL env step (ms) | wrapper overhead |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    eager = {(r["B"], r["N"], r["K"]): r for r in rows if r["backend"] == "eager"}
    for r in rows:
        base = eager.get((r["B"], r["N"], r["K"]))
        ratio = f"{base['step_ms'] / r['step_ms']:.2f}x" if base else "-"
        bare, env = r.get("step_timing"), r.get("env_timing")
        step = bare.cell() if bare is not None else f"{r['step_ms']:.3f}"
        step_cpu = bare.cell(cpu=True) if bare is not None else f"{r['step_cpu_ms']:.3f}"
        env_step = env.cell() if env is not None else f"{r['env_step_ms']:.3f}"
        lines.append(
            f"| {r['B']} | {r['N']} | {r['K']} | {r['backend']} | {r['first_call_s']:.2f} | {step} | "
            f"{step_cpu} | "
            f"{r['env_steps_s']:,.0f} | {r['mpu_s']:.1f} | {ratio} | {env_step} | "
            f"{100 * r['wrapper_overhead']:+.0f}% |"
        )
    return "\n".join(lines) + "\n\n" + spread_note() + " Rates, ratios and the overhead use the medians."


def check_targets(rows: list[dict]) -> list[str]:
    """The fused backend's speed targets (docs/experiments/2026-12-13-performance-fast-backends.md),
    each as a line with the measured number."""
    eager = {(r["B"], r["N"]): r for r in rows if r["backend"] == "eager" and r["K"] == 1}
    one = {(r["B"], r["N"]): r for r in rows if r["backend"] == "fused" and r["K"] == 1}
    out = []
    for r in rows:
        if r["backend"] != "fused":
            continue
        key = (r["B"], r["N"])
        if r["K"] > 1:  # several emitters: the rate per particle update within 2.5x of one emitter's
            if key in one:
                ratio = one[key]["mpu_s"] / r["mpu_s"]
                verdict = "met" if ratio <= 2.5 else "NOT met"
                out.append(
                    f"B={r['B']} N={r['N']} K={r['K']}: {r['mpu_s']:.1f} M p-u/s, {ratio:.2f}x K=1's time per "
                    f"particle update (target <= 2.5x): {verdict}"
                )
            continue
        if r["B"] >= 16 and r["N"] in (2000, 5000):
            ok = r["mpu_s"] >= 30.0
            verdict = "met" if ok else "NOT met"
            out.append(f"B={r['B']} N={r['N']}: {r['mpu_s']:.1f} M p-u/s (target >= 30): {verdict}")
            if key in eager:
                ratio = eager[key]["step_ms"] / r["step_ms"]
                verdict = "met" if ratio >= 3 else "NOT met"
                out.append(f"B={r['B']} N={r['N']}: {ratio:.2f}x eager (target >= 3x): {verdict}")
        if key == (1, 2000):
            ok = r["env_steps_s"] >= 6000
            verdict = "met" if ok else "NOT met"
            out.append(f"B=1 N=2000: {r['env_steps_s']:,.0f} env-steps/s (target >= 6,000): {verdict}")
        if key == (64, 2000):
            ok = r["wrapper_overhead"] <= 0.30
            out.append(
                f"B=64 N=2000: TorchRL env {100 * r['wrapper_overhead']:+.0f}% vs bare (target <= +30%): "
                f"{'met' if ok else 'NOT met'}"
            )
    return out


def emitter_counts(text: str) -> tuple[int, ...]:
    """``"1,2"`` -> ``(1, 2)``; an ``argparse`` error naming the allowed range otherwise."""
    try:
        counts = tuple(int(x) for x in text.split(","))
    except ValueError:
        counts = ()
    if not counts or not all(1 <= k <= MAX_EMITTERS for k in counts):
        raise argparse.ArgumentTypeError(f"must be comma-separated integers in [1, {MAX_EMITTERS}], got {text!r}")
    return counts


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--batch", default="1,16,64", help="comma-separated batch sizes (default: %(default)s)")
    parser.add_argument(
        "--particles", default="2000,5000", help="comma-separated particle counts (default: %(default)s)"
    )
    parser.add_argument(
        "--backends", default=",".join(BACKENDS), help="comma-separated backends (default: %(default)s)"
    )
    parser.add_argument(
        "--reps", type=positive_int, default=7, help="repetitions per cell, median (default: %(default)s)"
    )
    parser.add_argument(
        "--emitters",
        type=emitter_counts,
        default=(1,),
        help=f"comma-separated emitter counts K, 1 to {MAX_EMITTERS} (default: 1)",
    )
    parser.add_argument("--device", default="cpu", help="torch device (default: %(default)s)")
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--out", default=None, help="also write the table to this file (default: print only)")


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(getattr(args, "threads", 1) or 1)
    batches = [int(x) for x in args.batch.split(",")]
    particles = [int(x) for x in args.particles.split(",")]
    backends = tuple(x.strip() for x in getattr(args, "backends", ",".join(BACKENDS)).split(","))
    emitters = tuple(getattr(args, "emitters", (1,)))
    before = _load()
    rows = bench_backends(batches, particles, args.reps, args.device, backends, emitters)
    from bearingrl.bench.env_throughput import machine_line

    machine = machine_line(torch.get_num_threads(), load=False)
    text = f"{stamp(args, 'backends')}\nMachine: {machine}\nLoad: {before} before, {_load()} after\n\n" + format_table(
        rows
    )
    targets = check_targets(rows)
    if targets:
        text += "\n\nTargets (fused):\n" + "\n".join(f"- {line}" for line in targets)
    print(text)
    write_table(text, getattr(args, "out", None))
    return 0
