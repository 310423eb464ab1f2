"""Fly the pseudo-bearing sensor with your own antenna: load a gain pattern from a CSV file and
score greedy (which plans with the same table) against random, on the same seeded episodes, with
the shipped pattern beside it.

    python examples/antenna_pattern.py                          # a narrow-beam table written here
    python examples/antenna_pattern.py --pattern my_yagi.csv    # your antenna's measured table
    python examples/antenna_pattern.py --episodes 2 --horizon 10 --particles 200   # a smoke run

The file has two columns, ``angle_deg`` (from boresight, the seeker's heading, in [0, 360),
increasing) and ``gain_dbi``; lines starting with ``#`` are comments; the gain is linear between
rows and periodic. The sensor (``sensor: dir_omni``) measures the directional minus the
omnidirectional strength in dB with Gaussian noise (``sensor_params.noise_db``); docs/model.md,
section 3, has the model and every parameter.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import torch

from bearingrl import EnvConfig
from bearingrl.evaluation import EvalSet, evaluate
from bearingrl.sim.antenna import load_pattern


def narrow_beam_rows(step_deg: int = 5) -> list[tuple[int, float]]:
    """A stand-in for a measured table: the end-fire cardioid cubed, a narrower beam with a
    9 dBi peak, floored 35 dB below it."""
    rows = []
    for angle in range(0, 360, step_deg):
        lobe = ((1.0 + math.cos(math.radians(angle))) / 2.0) ** 3
        rows.append((angle, round(9.0 + 10.0 * math.log10(max(lobe, 10**-3.5)), 3)))
    return rows


def eval_set(pattern: str, episodes: int, horizon: int, particles: int) -> EvalSet:
    """A small evaluation set of the default world with the pseudo-bearing sensor and ``pattern``."""
    env = EnvConfig(
        sensor="dir_omni",
        sensor_params={"pattern": pattern, "noise_db": 2.0},
        horizon=horizon,
        n_particles=particles,
        backend="eager",  # the fused kernels know the bearing and front/back sensors only
    )
    return EvalSet(
        name="my_antenna",
        description=f"the default world with the pseudo-bearing sensor, pattern {pattern}",
        seed=11,
        episodes=episodes,
        chunk_size=min(episodes, 16),
        burn_in_steps=min(20, horizon - 1),
        env=env,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pattern", help="a CSV file angle_deg,gain_dbi (default: a narrow beam written here)")
    parser.add_argument("--episodes", type=int, default=32, help="episodes per policy (default 32)")
    parser.add_argument("--horizon", type=int, default=100, help="steps per episode (default 100)")
    parser.add_argument("--particles", type=int, default=1000, help="particles per belief (default 1000)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.pattern
        if path is None:
            path = str(Path(tmp) / "narrow_beam.csv")
            lines = ["angle_deg,gain_dbi", *(f"{a},{g}" for a, g in narrow_beam_rows())]
            Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
        mine = load_pattern(path)  # a bad file fails here, naming its line
        print(f"{path}: {len(mine.angles_deg)} rows, peak {max(mine.gains_dbi):.1f} dBi")
        for label, pattern in (("my antenna", path), ("shipped endfire2", "endfire2")):
            world = eval_set(pattern, args.episodes, args.horizon, args.particles)
            for policy in ("greedy", "random"):
                result = evaluate(policy, world, record_episode=False)
                err = result.summary["tracking_error_burn_in_m"]
                print(f"  {label:>16}, {policy}: tracking error {err.value:6.2f} m [{err.low:.2f}, {err.high:.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
