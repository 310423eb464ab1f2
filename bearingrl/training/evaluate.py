"""Deterministic evaluation during training, on a separate env reseeded before every run.

The same seed every time means every evaluation of a run sees the same episodes, so the
learning curve is not blurred by scenario noise. (The full evaluation protocol, with
confidence intervals and baselines, is ``bearingrl evaluate``.)
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

EPISODE_TOTALS = {
    "return": "eval/return",
    "return_raw": "eval/return_raw",
    "entropy": "eval/return_entropy",
    "tracking": "eval/return_tracking",
    "collision": "eval/return_collision",
    "length": "eval/episode_length",
}


def _first_episode_mask(done: torch.Tensor) -> torch.Tensor:
    """``[E, T]`` true for the steps of each env's first episode (up to and including done)."""
    before = torch.cumsum(done.to(torch.int64), dim=-1) - done.to(torch.int64)
    return before == 0


def evaluate_policy(policy, env, seed: int, episodes: int, max_steps: int, burn_in_steps: int = 20) -> dict[str, float]:
    """Mean totals of ``episodes`` deterministic episodes (``eval/...`` metric names).

    A batched env (radiolocation) runs its ``B`` episodes in one rollout of ``max_steps``;
    an unbatched env (gymnasium) runs them one after the other.
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    env.set_seed(seed)
    rollouts = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        if len(env.batch_size) >= 1:
            rollouts.append(env.rollout(max_steps, policy, break_when_any_done=False, auto_cast_to_device=True))
        else:
            for _ in range(episodes):
                rollouts.append(env.rollout(max_steps, policy, break_when_any_done=True).unsqueeze(0))
    metrics: dict[str, list[torch.Tensor]] = {}
    for td in rollouts:
        for k, v in episode_metrics(td, burn_in_steps).items():
            metrics.setdefault(k, []).append(v)
    return {k: float(torch.cat(v).mean()) for k, v in metrics.items()}


def episode_metrics(td: TensorDictBase, burn_in_steps: int) -> dict[str, torch.Tensor]:
    """Per-episode values ``[E]`` from a rollout ``[E, T]`` (the first episode of each env)."""
    done = td.get(("next", "done")).squeeze(-1)
    mask = _first_episode_mask(done)
    last = mask.sum(-1) - 1  # index of each first episode's last step
    episode = td.get(("next", "episode"))
    rows = torch.arange(done.shape[0])
    result = {
        metric: episode.get(name).squeeze(-1)[rows, last]
        for name, metric in EPISODE_TOTALS.items()
        if name in episode.keys()
    }
    if ("next", "info", "tracking_error") in td.keys(True):
        err = td.get(("next", "info", "tracking_error")).squeeze(-1)
        near = td.get(("next", "info", "near_collision")).squeeze(-1).to(torch.float32)
        ent = td.get(("next", "info", "entropy_norm")).squeeze(-1)
        steps = torch.arange(done.shape[1]).expand_as(err)
        late = mask & (steps >= burn_in_steps)
        m = mask.to(torch.float32)
        result["eval/tracking_error_m"] = (err * m).sum(-1) / m.sum(-1)
        result["eval/tracking_error_after_burn_in_m"] = (err * late).sum(-1) / late.sum(-1).clamp_min(1)
        result["eval/tracking_error_final_m"] = err[rows, last]
        result["eval/near_collision_rate"] = (near * m).sum(-1) / m.sum(-1)
        result["eval/near_collision_episodes"] = ((near * m).sum(-1) > 0).to(torch.float32)
        result["eval/entropy_norm_final"] = ent[rows, last]
    return result
