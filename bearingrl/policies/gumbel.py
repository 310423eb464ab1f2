"""The Gumbel root of the tree planner (``MCTSPolicy(root="gumbel")``), batched over envs.

Gumbel search (Danihelka, Guez, Schrittwieser and Silver, ICLR 2022) replaces UCT at the root so
that a handful of simulations still improves on the prior policy:

1. **Sample** ``m`` distinct actions by the Gumbel-top-k trick: ``g(a) + logits(a)`` with
   ``g ~ Gumbel(0, 1)`` i.i.d., the ``m`` largest (``considered``).
2. **Sequential halving** (``halving_schedule``): the simulations are spent in phases; in each,
   every remaining candidate is visited equally often, and after it the better half (by
   ``g + logits + sigma(q)``) goes on, down to two.
3. **Decide** the remaining candidate of the largest ``g + logits + sigma(q)``.
4. **The improved policy** ``softmax(logits + sigma(completed q))``, a policy-improvement target
   (``bearingrl.expert_iteration`` trains on it), where unvisited actions' ``q`` is completed by
   the prior-weighted mean of the visited ones.

``sigma(q) = (c_visit + max_b N(b)) * c_scale * q``, with ``q`` the root's values scaled to
``[0, 1]`` by their range among the visited actions (so it is free of the reward's scale).
"""

from __future__ import annotations

import math

import torch

C_VISIT = 50.0
C_SCALE = 0.1


def halving_schedule(considered: int, simulations: int) -> list[tuple[int, int]]:
    """For each simulation, ``(slot, remaining)``: it visits the ``slot``-th best of the
    ``remaining`` candidates still in the race (sequential halving over ``considered``
    candidates with ``simulations`` in all; ``ceil(log2(considered))`` phases)."""
    if considered < 1 or simulations < 1:
        raise ValueError(
            f"halving_schedule needs considered >= 1 and simulations >= 1, got {considered}, {simulations}"
        )
    phases = max(1, math.ceil(math.log2(considered))) if considered > 1 else 1
    remaining, out = considered, []
    while len(out) < simulations:
        per = max(1, simulations // (phases * remaining))
        for _ in range(per):
            out.extend((k, remaining) for k in range(remaining))
        remaining = max(2, remaining // 2) if remaining > 2 else remaining
    return out[:simulations]


def range_scaled(q: torch.Tensor, visits: torch.Tensor) -> torch.Tensor:
    """``q [B, A]`` scaled to ``[0, 1]`` by its range among the visited actions (``visits > 0``),
    values outside that range clipped to it: the root's values free of the reward's scale."""
    tried = visits > 0
    lo = torch.where(tried, q, math.inf).amin(-1, keepdim=True)
    hi = torch.where(tried, q, -math.inf).amax(-1, keepdim=True)
    span = (hi - lo).clamp_min(1e-9)
    return ((q - torch.where(torch.isfinite(lo), lo, 0.0)) / span).clamp(0.0, 1.0)


def sigma(q: torch.Tensor, visits: torch.Tensor) -> torch.Tensor:
    """``sigma`` of the module docstring for the root's ``q [B, A]`` (already completed where
    unvisited) and ``visits [B, A]``: ``range_scaled(q)`` times ``(C_VISIT + max N) * C_SCALE``."""
    return (C_VISIT + visits.amax(-1, keepdim=True)) * C_SCALE * range_scaled(q, visits)


def completed_q(q: torch.Tensor, visits: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """``q [B, A]`` with each unvisited action's value replaced by the prior-weighted mean of the
    visited ones (zero where none is visited)."""
    tried = visits > 0
    prior = torch.softmax(logits, -1) * tried
    mix = (prior * q).sum(-1, keepdim=True) / prior.sum(-1, keepdim=True).clamp_min(1e-12)
    return torch.where(tried, q, mix)


def improved_policy(q: torch.Tensor, visits: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """``softmax(logits + sigma(completed q))`` ``[B, A]``."""
    return torch.softmax(logits + sigma(completed_q(q, visits, logits), visits), -1)


def candidate_scores(
    gumbel: torch.Tensor, logits: torch.Tensor, q: torch.Tensor, visits: torch.Tensor, candidates: torch.Tensor
) -> torch.Tensor:
    """``g + logits + sigma(q)`` of each candidate ``candidates [B, m]`` (action indices)."""
    score = gumbel + logits + sigma(completed_q(q, visits, logits), visits)
    return score.gather(-1, candidates)


def prior_logits(scores: torch.Tensor) -> torch.Tensor:
    """Logits from scores that are not (greedy's one-step estimates): standardized over the
    actions of each row, ``(s - mean) / std``."""
    return (scores - scores.mean(-1, keepdim=True)) / scores.std(-1, keepdim=True).clamp_min(1e-9)


__all__ = [
    "C_SCALE",
    "C_VISIT",
    "candidate_scores",
    "completed_q",
    "halving_schedule",
    "improved_policy",
    "prior_logits",
    "range_scaled",
    "sigma",
]
