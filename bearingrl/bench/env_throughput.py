"""Simulator throughput: env-steps/s and particle-updates/s (bearingrl bench env).

Three ways to advance ``B`` environments with ``N`` particles by one step, timed in one
process, round-robin, so that the ratios compare like with like on a shared machine:

- ``torchrl_env``: ``RadiolocationEnv.step`` on a preallocated TensorDict (everything a
  collector pays per step: action checks, the sim step, the summaries, the output TensorDict);
- ``bare_sim``: ``Simulator.step`` followed by ``Simulator.summarise`` (the batched simulator);
- ``naive_loop``: a Python loop over the ``B`` environments, each a separate ``B = 1``
  simulator (what one would write without batching); the speed-up column divides its step
  time by the others'.

A cell is the median over repetitions of the mean step time of a repetition (each at least
``min_rep_s`` long), after warm-up steps, with the min-max range next to it and a ``*`` where
that range exceeds half the median (``bearingrl.bench.timing``). Particle-updates/s =
``B * N / median step time``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import torch

from bearingrl.bench.timing import Timing, calls_to_fill, measure, spread_note, write_table
from bearingrl.cli.common import nonnegative_int, positive_int, seconds

PATHS = ("torchrl_env", "bare_sim", "naive_loop")
FULL = dict(batch="1,16,64,256", particles="1000,2000,5000", threads="1,2", reps=5, warmup=3, min_time=0.2)
QUICK = dict(batch="1,16", particles="1000", threads="1", reps=3, warmup=2, min_time=0.02)
N_ACTION_SEQUENCE = 16  # distinct pre-drawn actions, cycled


@dataclass
class Row:
    """One cell of the table: ``path`` at ``threads``, ``batch`` envs, ``particles`` each."""

    path: str
    threads: int
    batch: int
    particles: int
    step_s: float  # median wall-clock seconds per step (all B envs)
    cpu_s: float = math.nan  # median process CPU seconds per step (all threads)
    speedup: float | None = None  # naive_loop step time / this step time
    timing: Timing | None = None  # every repetition's wall and CPU seconds per step

    @property
    def env_steps_per_s(self) -> float:
        return self.batch / self.step_s

    @property
    def particle_updates_per_s(self) -> float:
        return self.batch * self.particles / self.step_s


# ----------------------------------------------------------------------------- the three paths


def _config(particles: int):
    from bearingrl.config import EnvConfig

    # A horizon no benchmark reaches, so no step is a reset.
    return EnvConfig(n_particles=particles, horizon=1_000_000)


def _velocities(batch: int, speed: float, seed: int, device) -> list[torch.Tensor]:
    from bearingrl.envs import discrete_directions

    gen = torch.Generator().manual_seed(seed)
    table = discrete_directions(24) * speed
    return [table[torch.randint(0, 25, (batch,), generator=gen)].to(device) for _ in range(N_ACTION_SEQUENCE)]


def make_torchrl_env_step(batch: int, particles: int, device="cpu", seed: int = 0) -> Callable[[], None]:
    """``env.step`` on a preallocated TensorDict with random discrete actions."""
    from bearingrl.envs import RadiolocationEnv

    env = RadiolocationEnv(_config(particles), batch_size=[batch], device=device, seed=seed)
    td = env.reset()
    gen = torch.Generator().manual_seed(seed)
    actions = [torch.randint(0, 25, (batch,), generator=gen).to(device) for _ in range(N_ACTION_SEQUENCE)]
    counter = [0]

    def step() -> None:
        td.set("action", actions[counter[0] % N_ACTION_SEQUENCE])
        env.step(td)
        counter[0] += 1

    return step


def make_bare_sim_step(batch: int, particles: int, device="cpu", seed: int = 0) -> Callable[[], None]:
    """``Simulator.step`` + ``Simulator.summarise`` on a batch of ``B`` environments."""
    from bearingrl.sim import make_simulator

    cfg = _config(particles)
    sim = make_simulator(cfg)
    gen = torch.Generator(device=device).manual_seed(seed)
    holder = [sim.initial_state(batch, gen, device)]
    velocities = _velocities(batch, cfg.seeker_speed_mps, seed, device)
    counter = [0]

    def step() -> None:
        holder[0], _ = sim.step(holder[0], velocities[counter[0] % N_ACTION_SEQUENCE], gen)
        sim.summarise(holder[0])
        counter[0] += 1

    return step


def make_naive_loop_step(batch: int, particles: int, device="cpu", seed: int = 0) -> Callable[[], None]:
    """The unbatched baseline: a Python loop over ``B`` separate ``B = 1`` simulators."""
    from bearingrl.sim import make_simulator

    cfg = _config(particles)
    sim = make_simulator(cfg)
    gen = torch.Generator(device=device).manual_seed(seed)
    states = [sim.initial_state(1, gen, device) for _ in range(batch)]
    velocities = [[v[b : b + 1] for b in range(batch)] for v in _velocities(batch, cfg.seeker_speed_mps, seed, device)]
    counter = [0]

    def step() -> None:
        vel = velocities[counter[0] % N_ACTION_SEQUENCE]
        for b in range(batch):
            states[b], _ = sim.step(states[b], vel[b], gen)
            sim.summarise(states[b])
        counter[0] += 1

    return step


MAKERS: dict[str, Callable[..., Callable[[], None]]] = {
    "torchrl_env": make_torchrl_env_step,
    "bare_sim": make_bare_sim_step,
    "naive_loop": make_naive_loop_step,
}


# ----------------------------------------------------------------------------- timing


def measure_cell(
    batch: int,
    particles: int,
    threads: int,
    paths: Sequence[str] = PATHS,
    reps: int = 5,
    warmup: int = 3,
    min_rep_s: float = 0.2,
    device="cpu",
) -> list[Row]:
    """Time every path for one (threads, B, N), round-robin over repetitions."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        steps = {p: MAKERS[p](batch, particles, device) for p in paths}
        for step in steps.values():
            for _ in range(warmup):
                step()
        inner = {p: calls_to_fill(s, min_rep_s) for p, s in steps.items()}
        timings = measure(steps, reps, inner)
    finally:
        torch.set_num_threads(previous)
    rows = [
        Row(p, threads, batch, particles, timings[p].median, timings[p].cpu_median, timing=timings[p]) for p in paths
    ]
    naive = next((r for r in rows if r.path == "naive_loop"), None)
    if naive is not None:
        for r in rows:
            r.speedup = naive.step_s / r.step_s
    return rows


def run_benchmark(
    batches: Sequence[int],
    particles: Sequence[int],
    threads: Sequence[int] = (1,),
    paths: Sequence[str] = PATHS,
    reps: int = 5,
    warmup: int = 3,
    min_rep_s: float = 0.2,
    device="cpu",
    progress: Callable[[str], None] | None = None,
) -> list[Row]:
    """All cells of the grid threads x B x N, each with every path."""
    unknown = sorted(set(paths) - set(PATHS))
    if unknown:
        raise ValueError(f"unknown path(s) {unknown}; valid: {list(PATHS)}")
    rows: list[Row] = []
    for t in threads:
        for n in particles:
            for b in batches:
                t0 = time.perf_counter()
                cell = measure_cell(b, n, t, paths, reps, warmup, min_rep_s, device)
                rows += cell
                if progress is not None:
                    summary = ", ".join(f"{r.path} {r.step_s * 1e3:.3f} ms" for r in cell)
                    progress(f"threads={t} B={b} N={n}: {summary} ({time.perf_counter() - t0:.1f} s)")
    return rows


# ----------------------------------------------------------------------------- report


def machine_info() -> dict[str, str]:
    """CPU model, core counts, software versions and the load, for the table header."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 0
    try:
        import torchrl

        torchrl_version = torchrl.__version__
    except ImportError:  # pragma: no cover - a hard dependency
        torchrl_version = "not installed"
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": cpu,
        "cores": f"{os.cpu_count()} logical ({usable} usable by this process)",
        "software": f"python {platform.python_version()}, torch {torch.__version__}, torchrl {torchrl_version}",
        "load": "{:.2f} {:.2f} {:.2f}".format(*load),
        "omp": os.environ.get("OMP_NUM_THREADS", "unset"),
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }


def machine_line(threads: int, load: bool = True) -> str:
    """``"<cpu>, <cores>; <software>; torch threads N; load L"``: the machine a table's figures
    come from, as the benchmarks' headers name it."""
    info = machine_info()
    line = f"{info['cpu']}, {info['cores']}; {info['software']}; torch threads {threads}"
    return f"{line}; load {info['load']}" if load else line


def format_markdown(rows: Sequence[Row], settings: dict[str, object], info: dict[str, str] | None = None) -> str:
    """The table with a header that says on what and how it was measured."""
    info = info if info is not None else machine_info()
    lines = [
        f"- Machine: {info['cpu']}, {info['cores']}; {info['software']}",
        f"- When: {info['date']}; load average at the start {info.get('load_start', info['load'])}, "
        f"at the end {info['load']}; OMP_NUM_THREADS={info['omp']}",
        "- Settings: default `EnvConfig` except `n_particles` (float32, device "
        f"{settings.get('device', 'cpu')}), random discrete actions; per cell {settings['warmup']} warm-up "
        f"steps, then the median of {settings['reps']} repetitions of >= {settings['min_rep_s']} s each, "
        "round-robin over the paths",
        "- Paths: `torchrl_env` = `RadiolocationEnv.step` on a preallocated TensorDict; `bare_sim` = "
        "`Simulator.step` + `Simulator.summarise`; `naive_loop` = a Python loop over B separate B = 1 simulators. "
        "Speed-up = naive-loop step time / this path's step time (same threads, B, N). Rates use wall-clock "
        "time; CPU ms/step is the process CPU time per step (all threads), which a busy shared machine "
        "disturbs less.",
        "",
        "| threads | B | N | path | ms/step | CPU ms/step | env-steps/s | M particle-updates/s "
        "| speed-up vs naive loop |",
        "|---:|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        speedup = "" if r.speedup is None else f"{r.speedup:.1f}x"
        wall = f"{r.step_s * 1e3:.3f}" if r.timing is None else r.timing.cell()
        cpu = f"{r.cpu_s * 1e3:.3f}" if r.timing is None else r.timing.cell(cpu=True)
        lines.append(
            f"| {r.threads} | {r.batch} | {r.particles} | {r.path} | {wall} | {cpu} | "
            f"{r.env_steps_per_s:,.0f} | {r.particle_updates_per_s / 1e6:.2f} | {speedup} |"
        )
    return "\n".join(lines) + "\n\n" + spread_note() + " Rates and speed-ups use the medians.\n"


# ----------------------------------------------------------------------------- command line


def _ints(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    full, quick = FULL, QUICK
    quick_grid = f"B {quick['batch']}, N {quick['particles']}"
    parser.add_argument("--quick", action="store_true", help=f"a small grid for smoke-testing ({quick_grid})")
    parser.add_argument("--threads", type=_ints, help=f"comma-separated torch threads (default: {full['threads']})")
    parser.add_argument("--batch", type=_ints, help=f"comma-separated batch sizes B (default: {full['batch']})")
    parser.add_argument(
        "--particles", type=_ints, help=f"comma-separated particle counts N (default: {full['particles']})"
    )
    parser.add_argument(
        "--paths", default=",".join(PATHS), help=f"comma-separated subset of {list(PATHS)} (default: all)"
    )
    parser.add_argument(
        "--reps", type=positive_int, help=f"timed repetitions per cell, median (default: {full['reps']})"
    )
    parser.add_argument(
        "--warmup", type=nonnegative_int, help=f"warm-up steps per path and cell (default: {full['warmup']})"
    )
    parser.add_argument(
        "--min-time", type=seconds, help=f"seconds per repetition at least (default: {full['min_time']})"
    )
    parser.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    parser.add_argument(
        "--out", default="results/bench_env.md", help="Markdown file to write; '' = print only (default: %(default)s)"
    )


def _resolve(args: argparse.Namespace) -> dict[str, object]:
    base = QUICK if args.quick else FULL
    return dict(
        threads=args.threads or _ints(base["threads"]),
        batches=args.batch or _ints(base["batch"]),
        particles=args.particles or _ints(base["particles"]),
        paths=[p.strip() for p in args.paths.split(",") if p.strip()],
        reps=args.reps if args.reps is not None else base["reps"],
        warmup=args.warmup if args.warmup is not None else base["warmup"],
        min_rep_s=args.min_time if args.min_time is not None else base["min_time"],
        device=args.device,
    )


def run(args: argparse.Namespace) -> int:
    settings = _resolve(args)
    start_load = machine_info()["load"]

    def progress(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    rows = run_benchmark(
        settings["batches"],
        settings["particles"],
        settings["threads"],
        settings["paths"],
        settings["reps"],
        settings["warmup"],
        settings["min_rep_s"],
        settings["device"],
        progress=progress,
    )
    info = machine_info()
    info["load_start"] = start_load
    text = format_markdown(rows, settings, info)
    print(text)
    write_table(text, args.out)
    return 0
