"""Belief summaries of a batched particle set.

Particles are structure-of-arrays ``[4, B, N]`` (n, e, vn, ve). Optional weights are
``[B, N]``, normalised to sum to one per row; ``None`` means uniform (the state right
after resampling), which takes the cheaper unweighted path.
"""

from __future__ import annotations

import math

import torch


def normalised_weights(logw: torch.Tensor) -> torch.Tensor:
    """Softmax of log-weights ``[B, N]`` along particles; finite for any finite input."""
    return torch.softmax(logw, dim=-1)


def effective_sample_size(weights: torch.Tensor | None, n_particles: int) -> torch.Tensor:
    """ESS ``1 / sum w_i^2`` per row ``[B]``; ``N`` for uniform weights."""
    if weights is None:
        raise ValueError("effective_sample_size needs explicit weights; uniform weights give ESS = N")
    return 1.0 / weights.square().sum(-1)


def belief_mean(particles: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean state ``[B, 4]`` (the estimate)."""
    if weights is None:
        return particles.mean(-1).transpose(0, 1)
    return (particles * weights).sum(-1).transpose(0, 1)


def belief_covariance(particles: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Covariance ``[B, 4, 4]`` of the particle set (population form, weights sum to one)."""
    n = particles.shape[-1]
    if weights is None:
        weights = torch.full(particles.shape[1:], 1.0 / n, dtype=particles.dtype, device=particles.device)
    w = weights
    mean = (particles * w).sum(-1, keepdim=True)
    centred = (particles - mean).permute(1, 0, 2)  # [B, 4, N]
    return torch.einsum("bin,bjn,bn->bij", centred, centred, w)


def bin_index(particles: torch.Tensor, domain_size_m: float, bins: int) -> tuple[torch.Tensor, torch.Tensor]:
    """North and east bin of every particle, ``int64 [B, N]`` each, in ``[0, bins)``."""
    scale = bins / domain_size_m
    row = (particles[0] * scale).to(torch.int64).clamp_(0, bins - 1)
    col = (particles[1] * scale).to(torch.int64).clamp_(0, bins - 1)
    return row, col


def histogram(
    particles: torch.Tensor, domain_size_m: float, bins: int, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Normalised histogram ``[B, bins, bins]`` of particle positions over the domain.

    Cell ``[b, i, j]`` holds the mass with north bin ``i`` and east bin ``j`` (``i = 0`` is
    the southern edge). Positions on the far wall fall into the last bin.
    """
    _, batch, n = particles.shape
    row, col = bin_index(particles, domain_size_m, bins)
    flat = row.mul_(bins).add_(col)
    if weights is None:
        # Integer counts, then one division: exact sums (float masses of 1/N drift from 1).
        counts = torch.zeros(batch, bins * bins, dtype=torch.int32, device=particles.device)
        counts.scatter_add_(1, flat, torch.ones_like(flat, dtype=torch.int32))
        return counts.to(particles.dtype).div_(n).view(batch, bins, bins)
    hist = torch.zeros(batch, bins * bins, dtype=particles.dtype, device=particles.device)
    return hist.scatter_add_(1, flat, weights).view(batch, bins, bins)


def pool_histogram(hist: torch.Tensor, out_bins: int) -> torch.Tensor:
    """Sum-pool a ``[B, m, m]`` histogram to ``[B, out_bins, out_bins]`` (``m % out_bins == 0``)."""
    batch, m, _ = hist.shape
    k = m // out_bins
    return hist.view(batch, m, out_bins, k).sum(-1).view(batch, out_bins, k, out_bins).sum(2)


def entropy_norm(hist: torch.Tensor) -> torch.Tensor:
    """``H_n = 1 - H(b) / log M`` per row ``[B]`` for a normalised ``[B, m, m]`` histogram.

    0 for a uniform histogram, 1 for all mass in one bin; clamped to [0, 1] against rounding.
    The simulator's summaries and the greedy planner's branch histograms both use it. ``-H`` is
    ``sum p log max(p, 1e-30)`` (empty cells add 0, as in ``0 log 0 = 0``): 2-3x faster than
    ``xlogy`` on the planner's 25 x K branch histograms, where it is the largest single cost.
    """
    p = hist.flatten(1)
    neg_h = p.clamp_min(1e-30).log_().mul_(p).sum(-1)
    return neg_h.mul_(1.0 / math.log(p.shape[-1])).add_(1.0).clamp_(0.0, 1.0)


def inside_distance(dn: torch.Tensor, de: torch.Tensor, distance_m: float) -> torch.Tensor:
    """``1.0`` where the offset ``(dn, de)`` lies strictly within ``distance_m``, else ``0.0``
    (float, the shape of the offsets): "within d" for every torch computation of a belief mass
    near the seeker (the reward's collision term, the greedy planner's, the shield's). Works in
    place on ``dn``, which must be a temporary of the caller's."""
    return dn.square_().addcmul_(de, de).lt_(distance_m**2)


def collision_fraction(
    particles: torch.Tensor, seeker: torch.Tensor, safe_distance_m: float, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Fraction (probability mass) of particles within ``safe_distance_m`` of the seeker ``[B]``."""
    inside = inside_distance(particles[0] - seeker[:, 0:1], particles[1] - seeker[:, 1:2], safe_distance_m)
    if weights is None:
        return inside.mean(-1)
    return inside.mul_(weights).sum(-1)
