"""Why greedy falls behind random with the pseudo-bearing antenna: where it keeps the target.

    OMP_NUM_THREADS=1 python experiments/antenna_geometry.py --out bearingrl/data/bench/antenna-geometry.md

For greedy and for uniform random actions, in the antenna world (``sensor: dir_omni`` with the
shipped ``endfire2`` pattern) and in the bearing world, ``--envs`` episodes (env seed 7, fused
backend, the default world otherwise): after the evaluation's 20-step burn-in, the mean tracking
error, the mean range from the seeker to the target, and the share of steps with the target
behind the seeker (relative angle beyond 90 degrees). The antenna is fixed to the seeker's body,
so where it points is where the seeker flies.
"""

from __future__ import annotations

import argparse

import torch


def probe(sensor: str, policy: str, envs: int, burn_in: int = 20) -> tuple[float, float, float]:
    """``(mean error m, mean range m, share of steps with the target behind)`` after ``burn_in``."""
    from bearingrl import EnvConfig, RadiolocationEnv
    from bearingrl.policies.greedy import GreedyPolicy

    cfg = EnvConfig(sensor=sensor, backend="fused")
    env = RadiolocationEnv(cfg, batch_size=[envs], seed=7, emit_state=True)
    greedy = GreedyPolicy(cfg, seed=0)
    gen = torch.Generator().manual_seed(0)
    td, errors, ranges, behind = env.reset(), [], [], []
    for t in range(cfg.horizon):
        if policy == "greedy":
            td = greedy(td)
        else:
            td["action"] = torch.randint(0, cfg.n_actions, (envs,), generator=gen)
        td = env.step(td)["next"]
        if t >= burn_in:
            state = env.sim_state
            offset = state.target[:, :2] - state.seeker[:, :2]
            relative = torch.atan2(offset[:, 1], offset[:, 0]) - state.seeker[:, 2]
            errors.append(td["info", "tracking_error"][:, 0])
            ranges.append(offset.norm(dim=-1))
            behind.append((torch.cos(relative) < 0).float())
    return tuple(torch.stack(x).mean().item() for x in (errors, ranges, behind))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", type=int, default=64, help="episodes per row (default: 64)")
    parser.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    lines = [
        f"Written by `python experiments/antenna_geometry.py --envs {args.envs}` (env seed 7, fused backend).",
        "",
        "| world | policy | error after burn-in (m) | range to the target (m) | target behind (% of steps) |",
        "|---|---|---:|---:|---:|",
    ]
    for sensor, world in (("dir_omni", "antenna (endfire2)"), ("bearing", "bearing")):
        for policy in ("greedy", "random"):
            error, distance, behind = probe(sensor, policy, args.envs)
            lines.append(f"| {world} | {policy} | {error:.2f} | {distance:.1f} | {100 * behind:.1f} |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        from bearingrl.files import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
