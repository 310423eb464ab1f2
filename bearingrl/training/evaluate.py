"""Deterministic evaluation during training, on a separate env reseeded before every run.

The same seed every time means every evaluation of a run sees the same episodes, so the
learning curve is not blurred by scenario noise. (The full evaluation protocol, with
confidence intervals and baselines, is ``bearingrl evaluate``.)

Metric names: ``eval/<total>`` for the episode totals kept by ``EpisodeSums`` (the return the
agent learns from, ``return_raw`` = eq. 10 with the config's lambdas, the per-term returns, the
length), and, on the radiolocation env, ``eval/<name>`` for every metric of
``bearingrl.stats.metrics.EPISODE_METRICS`` (computed by that module, so the numbers are
the point estimates ``bearingrl evaluate`` would put in its table for the same episodes) plus
``eval/entropy_norm_final``. A metric that is undefined for these episodes (the tracking error
after a burn-in longer than the episode, the median time to confidence when fewer than half the
episodes reach it) is left out rather than logged as NaN or inf.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase

from bearingrl.evaluation.evaluator import step_records
from bearingrl.stats.metrics import StepRecords, aggregate, episode_metrics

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
    """Mean totals of ``episodes`` deterministic episodes and the evaluation metrics
    (``eval/...`` names, see the module docstring).

    A batched env (radiolocation) runs its ``B`` episodes in one rollout of ``max_steps``
    (its horizon: one whole episode each); an unbatched env (gymnasium) runs them one after
    the other.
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
    totals: dict[str, list[torch.Tensor]] = {}
    for td in rollouts:
        for k, v in episode_totals(td).items():
            totals.setdefault(k, []).append(v)
    metrics = {k: float(torch.cat(v).mean()) for k, v in totals.items()}
    if ("next", "info", "tracking_error") in rollouts[0].keys(True):
        records = StepRecords.concatenate([first_episodes(td) for td in rollouts])
        metrics.update(tracking_metrics(records, burn_in_steps))
    return metrics


def episode_totals(td: TensorDictBase) -> dict[str, torch.Tensor]:
    """The ``EpisodeSums`` totals ``[E]`` of the first episode of each env of a rollout ``[E, T]``."""
    done = td.get(("next", "done")).squeeze(-1)
    last = _first_episode_mask(done).sum(-1) - 1  # index of each first episode's last step
    episode = td.get(("next", "episode"))
    rows = torch.arange(done.shape[0])
    return {
        metric: episode.get(name).squeeze(-1)[rows, last]
        for name, metric in EPISODE_TOTALS.items()
        if name in episode.keys()
    }


def first_episodes(td: TensorDictBase) -> StepRecords:
    """The ``StepRecords`` of each env's first episode in a radiolocation rollout ``[E, T]``.
    Every episode has the same length there (truncation at the horizon, no termination); a
    rollout whose first episodes differ in length is refused."""
    lengths = _first_episode_mask(td.get(("next", "done")).squeeze(-1)).sum(-1)
    if bool((lengths != lengths[0]).any()):
        raise ValueError(f"evaluation episodes must all have the same length, got {lengths.tolist()}")
    return step_records(td[:, : int(lengths[0])])


def tracking_metrics(records: StepRecords, burn_in_steps: int) -> dict[str, float]:
    """``eval/<name>`` for the finite point estimates of ``bearingrl.stats.metrics``
    (``aggregate(episode_metrics(records))``), and ``eval/entropy_norm_final``."""
    summary = aggregate(episode_metrics(records, burn_in_steps), records.steps)
    out = {f"eval/{name}": est.value for name, est in summary.items() if math.isfinite(est.value)}
    out["eval/entropy_norm_final"] = float(np.mean(records.entropy_norm[:, -1], dtype=np.float64))
    return out


__all__ = ["EPISODE_TOTALS", "episode_totals", "evaluate_policy", "first_episodes", "tracking_metrics"]
