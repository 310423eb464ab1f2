"""How much of one tree search's choice is its own noise, and how much a network can learn.

    OMP_NUM_THREADS=1 python experiments/search_noise.py --run runs/exit/exit_pe_gt_s0

1. **Self-agreement**: ``--envs`` episodes of the front/back validation world (env seed 11, the
   actions of the first tree); at every step after the fifth, four trees of seeds 0-3 (the
   search of ``bearingrl expert-iteration``: 20 simulations, depth 9, 200 particles) search the
   same belief. Printed: how often two single searches choose the same action, and how often
   two pooled searches agree with two others (``expert_iteration.pooled_search``).
2. **What a network learns** (with ``--run``, an expert-iteration run folder): its last state's
   targets split 85/15 (seed 0), a fresh network of the run's shape fitted on the 85 % as the
   loop fits (100 epochs), with and without the particle encoder; printed: the cross-entropy to
   the targets and how often its argmax is the target's, on the fitted and the held-out states.
"""

from __future__ import annotations

import argparse

import torch
import torch.nn.functional as F


def self_agreement(envs: int, steps: int) -> tuple[float, float]:
    from bearingrl.envs import RadiolocationEnv
    from bearingrl.evaluation.eval_set import load_eval_set
    from bearingrl.expert_iteration import pooled_search
    from bearingrl.policies.greedy import read_belief_state
    from bearingrl.policies.mcts import MCTSPolicy

    cfg = load_eval_set("v2val_front_back").env
    env = RadiolocationEnv(cfg, batch_size=[envs], seed=11, emit_state=True)
    trees = [MCTSPolicy(cfg, iterations=20, depth=9, particles=200, seed=s) for s in range(4)]
    td = env.reset()
    single, pooled = [], []
    for t in range(steps):
        p, w, s = read_belief_state(td, "search_noise")
        found = [tree.search_roots(p, w, s) for tree in trees]
        if t >= 5:
            single.append(float((found[0].action == found[1].action).float().mean()))
            a = pooled_search(trees[:2], p, w, s).action
            b = pooled_search(trees[2:], p, w, s).action
            pooled.append(float((a == b).float().mean()))
        td = env.step(td.set("action", found[0].action)).get("next").clone()
    return sum(single) / len(single), sum(pooled) / len(pooled)


def fit_agreement(run: str, epochs: int) -> None:
    from bearingrl.policies.policy_value import PolicyValueNet

    state = torch.load(f"{run}/exit_state.pt", weights_only=True)
    data = {k: torch.cat([d[k] for d in state["data"]]) for k in state["data"][0]}
    torch.manual_seed(0)
    n = data["value"].numel()
    order = torch.randperm(n)
    fitted, held = order[: int(0.85 * n)], order[int(0.85 * n) :]
    hidden, scale = tuple(state["settings"]["hidden"]), 1.0 / (1.0 - state["settings"]["discount"])
    for width in (0, 64) if "points" in data else (0,):
        net = PolicyValueNet(data["policy"].shape[-1], hidden, scale, particle_width=width)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        for _ in range(epochs):
            shuffled = fitted[torch.randperm(fitted.numel())]
            for start in range(0, shuffled.numel(), 256):
                b = shuffled[start : start + 256]
                logits, value = net(data["summary"][b], data["points"][b] if width else None)
                loss = -(data["policy"][b] * F.log_softmax(logits, -1)).sum(-1).mean()
                loss = loss + ((value - data["value"][b]) / scale).square().mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        with torch.no_grad():
            for name, rows in (("fitted", fitted), ("held out", held)):
                logits, _ = net(data["summary"][rows], data["points"][rows] if width else None)
                ce = float(-(data["policy"][rows] * F.log_softmax(logits, -1)).sum(-1).mean())
                agree = float((logits.argmax(-1) == data["policy"][rows].argmax(-1)).float().mean())
                print(
                    f"particle width {width}, {name} states ({rows.numel()}): "
                    f"cross-entropy {ce:.3f}, agreement {agree:.3f}"
                )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--run", default=None, help="an expert-iteration run folder (its exit_state.pt)")
    parser.add_argument("--epochs", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    single, pooled = self_agreement(args.envs, args.steps)
    print(f"two single searches choose the same action: {single:.3f}; two pooled pairs: {pooled:.3f}")
    if args.run:
        fit_agreement(args.run, args.epochs)


if __name__ == "__main__":
    main()
