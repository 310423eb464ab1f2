"""Simulator backends head to head (issue 5): eager vs compiled, and the TorchRL wrapper's cost.

All numbers of one table come from one process, round-robin, so ratios compare like with
like on a shared machine. Each cell is the median over repetitions of the mean step time.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import torch


def _machine() -> str:
    cpu = platform.processor() or "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return f"{cpu}, {os.cpu_count()} logical cores, torch {torch.__version__}, threads {torch.get_num_threads()}"


def _time(fn, reps: int, inner: int) -> float:
    for _ in range(3):
        fn()
    samples = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - t0) / inner)
    return statistics.median(samples)


def bench_backends(batches, particles, reps: int = 5, device: str = "cpu") -> list[dict]:
    """Rows of ``{B, N, backend, compile_s, step_ms, env_steps_s, mpu_s}`` plus env overhead."""
    from bearingrl import EnvConfig, RadiolocationEnv

    rows = []
    for n in particles:
        for b in batches:
            inner = max(3, min(200, int(2e6 // (b * n))))
            timings = {}
            for backend in ("eager", "compiled"):
                env = RadiolocationEnv(EnvConfig(n_particles=n, backend=backend), batch_size=[b], device=device, seed=0)
                td = env.reset()
                td["action"] = torch.zeros(b, dtype=torch.int64, device=device)
                sim, gen = env.simulator, torch.Generator(device=device).manual_seed(0)
                state = env.sim_state
                velocity = torch.zeros(b, 2, device=device)
                t0 = time.perf_counter()
                sim.step_and_summarise(state, velocity, gen)
                compile_s = time.perf_counter() - t0

                def bare(sim=sim, state=state, velocity=velocity, gen=gen):
                    sim.step_and_summarise(state, velocity, gen)

                def wrapped(env=env, td=td):
                    env.step(td)

                timings[backend] = (compile_s, bare, wrapped)
            measured = {}
            for _ in range(reps):  # round-robin so noise hits every variant alike
                for backend, (_, bare, wrapped) in timings.items():
                    measured.setdefault((backend, "bare"), []).append(_time(bare, 1, inner))
                    measured.setdefault((backend, "env"), []).append(_time(wrapped, 1, inner))
            for backend, (compile_s, _, _) in timings.items():
                step = statistics.median(measured[(backend, "bare")])
                env_step = statistics.median(measured[(backend, "env")])
                rows.append(
                    dict(
                        B=b,
                        N=n,
                        backend=backend,
                        first_call_s=compile_s,
                        step_ms=step * 1e3,
                        env_step_ms=env_step * 1e3,
                        env_steps_s=b / step,
                        mpu_s=b * n / step / 1e6,
                        wrapper_overhead=env_step / step - 1.0,
                    )
                )
    return rows


def format_table(rows: list[dict]) -> str:
    lines = [
        "| B | N | backend | first call (s) | bare step (ms) | env-steps/s | M particle-updates/s | vs eager | TorchRL env step (ms) | wrapper overhead |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    eager = {(r["B"], r["N"]): r for r in rows if r["backend"] == "eager"}
    for r in rows:
        ratio = eager[(r["B"], r["N"])]["step_ms"] / r["step_ms"]
        lines.append(
            f"| {r['B']} | {r['N']} | {r['backend']} | {r['first_call_s']:.2f} | {r['step_ms']:.3f} | "
            f"{r['env_steps_s']:,.0f} | {r['mpu_s']:.1f} | {ratio:.2f}x | {r['env_step_ms']:.3f} | "
            f"{100 * r['wrapper_overhead']:+.0f}% |"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--batch", default="1,16,64,256", help="comma-separated batch sizes")
    parser.add_argument("--particles", default="2000,5000", help="comma-separated particle counts")
    parser.add_argument("--reps", type=int, default=5, help="repetitions per cell (median)")
    parser.add_argument("--device", default="cpu")


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(getattr(args, "threads", 1) or 1)
    batches = [int(x) for x in args.batch.split(",")]
    particles = [int(x) for x in args.particles.split(",")]
    rows = bench_backends(batches, particles, args.reps, args.device)
    text = f"Machine: {_machine()}\n\n" + format_table(rows)
    print(text)
    out = getattr(args, "out", None)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text + "\n")
    return 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default=None)
    raise SystemExit(run(parser.parse_args()))


if __name__ == "__main__":
    main()
