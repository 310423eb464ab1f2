"""Distil a tree planner into the shipped DQN's network: behaviour cloning of its decisions.

    python experiments/distill_tree.py --teacher mcts:iterations=10:depth=9 --rollouts 4 \
        --out runs/distill/dqn_distilled_fb.pt

The teacher plays training episodes of the student's world (seeds far from every evaluation
set's: 770_000 + rollout), ``--envs`` at a time, in the env the student trains in (the
``dqn_entropy_shield_front_back`` config: its features and its shield's safe-action mask). The
student is that config's Q-network, trained with cross-entropy between its action values (kept
to the mask, as its greedy action is) and the teacher's action; steps where the mask forbids
the teacher's action are left out. The result is written in the format of ``bearingrl export``,
so ``bearingrl compare --policies <file>`` scores it with its shield like any trained DQN.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch


def collect(cfg, teacher: str, rollouts: int, envs: int):
    """``(inputs, mask, actions)`` of the teacher's decisions on ``rollouts x envs`` episodes."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from bearingrl.evaluation.policy_spec import prepare_policy
    from bearingrl.training.factory import make_algorithm
    from bearingrl.training.tasks import task_of

    task = task_of(cfg)
    key = cfg.task.shield.mask_key
    inputs, masks, actions = [], [], []
    for r in range(rollouts):
        env = task.make_env(cfg, seed=770_000 + r, num_envs=envs)
        if r == 0:
            layout = make_algorithm(cfg, env).layout
        planner = prepare_policy(teacher, cfg.env).make_module(770_000 + r)
        t0 = time.perf_counter()
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.rollout(cfg.env.horizon, planner, break_when_any_done=False, auto_cast_to_device=True)
        flat = td.reshape(-1)
        inputs.append([flat.get(k) for k in layout.in_keys])
        masks.append(flat.get(key) if key is not None else torch.ones(flat.shape[0], dtype=torch.bool))
        actions.append(flat.get("action").long())
        env.close()
        print(f"rollout {r + 1}/{rollouts}: {flat.shape[0]} decisions in {time.perf_counter() - t0:.0f} s", flush=True)
    cat = [torch.cat([x[i] for x in inputs]) for i in range(len(inputs[0]))]
    return layout, cat, torch.cat(masks), torch.cat(actions)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--teacher", default="mcts:iterations=10:depth=9", help="planner spec (default: %(default)s)")
    parser.add_argument(
        "--config", default="dqn_entropy_shield_front_back", help="student config (default: %(default)s)"
    )
    parser.add_argument("--rollouts", type=int, default=4, help="teacher rollouts (default: %(default)s)")
    parser.add_argument("--envs", type=int, default=250, help="envs per rollout (default: %(default)s)")
    parser.add_argument("--epochs", type=int, default=30, help="passes over the decisions (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="the student's seed (default: %(default)s)")
    parser.add_argument("--out", required=True, help="the policy file to write")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from bearingrl.algorithms.base import observation_net
    from bearingrl.files import atomic_torch_save
    from bearingrl.training.config import config_to_dict, load_train_config
    from bearingrl.training.policy_io import POLICY_FORMAT, build_policy

    cfg = load_train_config("dqn", args.config, [f"seed={args.seed}"])
    layout, inputs, mask, actions = collect(cfg, args.teacher, args.rollouts, args.envs)
    keep = mask.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    inputs, mask, actions = [x[keep] for x in inputs], mask[keep], actions[keep]
    print(f"{actions.numel()} decisions kept ({(~keep).sum()} the mask forbids)", flush=True)
    torch.manual_seed(args.seed)
    policy = build_policy(cfg)
    net = observation_net(policy)
    optim = torch.optim.Adam(net.parameters(), lr=1e-3)
    n = actions.numel()
    held = torch.randperm(n)[: n // 10]  # a tenth held out: the agreement on decisions it did not train on
    train = torch.ones(n, dtype=torch.bool)
    train[held] = False
    idx = train.nonzero().squeeze(-1)
    for epoch in range(args.epochs):
        perm = idx[torch.randperm(idx.numel())]
        for start in range(0, perm.numel(), 512):
            b = perm[start : start + 512]
            logits = net(*(x[b] for x in inputs)).masked_fill(~mask[b], -1e9)
            loss = torch.nn.functional.cross_entropy(logits, actions[b])
            optim.zero_grad()
            loss.backward()
            optim.step()
        with torch.no_grad():
            logits = net(*(x[held] for x in inputs)).masked_fill(~mask[held], -1e9)
            agree = float((logits.argmax(-1) == actions[held]).float().mean())
        print(f"epoch {epoch + 1}: loss {float(loss.detach()):.3f}, held-out agreement with the teacher {agree:.3f}")
    payload = {
        "format": POLICY_FORMAT,
        "config": config_to_dict(cfg),
        "policy": policy.state_dict(),
        "name": f"dqn_distilled_{args.teacher}",
        "frames": int(n),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_torch_save(payload, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
