"""The fused predicted collision mass of the safety shield (``envs.shield``, fused worlds).

``collision_mass(particles, weights, seeker, moved, ...)`` computes what
``envs.shield.predicted_collision_mass`` computes with torch: per env ``b`` and candidate
``c``, the weight of the particles that, moved one step by the filter's motion model without
process noise (reflected at the walls), lie within ``d`` of the moved seeker ``moved[b, c]``.
The torch path materialises ``[B, C, N]`` distances; this kernel moves each particle once and
skips every particle that no candidate can reach: a moved seeker is at most
``r_b = max_c |moved[b, c] - seeker[b]|`` from the seeker, so by the triangle inequality a
particle farther than ``d + r_b`` (with a margin for float rounding) from the seeker is outside
every candidate's disc. Most particles are far, so the cost is about one pass over ``N``.

The per-particle arithmetic is the torch path's in float32 (the same move, fold and squared
distance); the sums run in float64 in particle order, so a mass agrees with torch's to float32
rounding, not bit for bit. That is why the shield uses it only in worlds with
``backend="fused"``: the eager reference keeps its numbers.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

from bearingrl.kernels.fastmath import STRICT, f32


@njit(**STRICT)
def _fold(x, size):
    # sim.world.reflect_in_domain for one coordinate: decided on the unfolded position.
    if x < f32(0.0) or x > size:
        y = abs(abs(x) - size)
        y = size - y
        return min(max(y, f32(0.0)), size)
    return x


@njit(**STRICT)
def _collision_mass_kernel(particles, weights, seeker, moved, dt, size, d2, out):
    batch, n = weights.shape
    c = moved.shape[1]
    d = np.sqrt(np.float64(d2))
    for b in range(batch):
        sn = np.float64(seeker[b, 0])
        se = np.float64(seeker[b, 1])
        reach = 0.0
        for j in range(c):
            r = np.sqrt((np.float64(moved[b, j, 0]) - sn) ** 2 + (np.float64(moved[b, j, 1]) - se) ** 2)
            reach = max(reach, r)
        reach = (d + reach) * (1.0 + 1e-5) + 1e-3
        reach2 = reach * reach
        acc = np.zeros(c, dtype=np.float64)
        for i in range(n):
            pn = _fold(particles[b, i, 0] + particles[b, i, 2] * dt, size)
            pe = _fold(particles[b, i, 1] + particles[b, i, 3] * dt, size)
            if (np.float64(pn) - sn) ** 2 + (np.float64(pe) - se) ** 2 > reach2:
                continue
            w = np.float64(weights[b, i])
            for j in range(c):
                dx = pn - moved[b, j, 0]
                dy = pe - moved[b, j, 1]
                if dx * dx + dy * dy < d2:
                    acc[j] += w
        for j in range(c):
            out[b, j] = acc[j]


def collision_mass(
    particles: torch.Tensor,
    weights: torch.Tensor,
    seeker: torch.Tensor,
    moved: torch.Tensor,
    dt_s: float,
    domain_size_m: float,
    safe_distance_m: float,
) -> torch.Tensor:
    """``particles [B, N, 4]``, ``weights [B, N]``, ``seeker [B, 3]``, moved seekers
    ``moved [B, C, >=2]`` -> the predicted collision mass ``[B, C]`` (float32, CPU)."""
    p = particles.detach().to(torch.float32).contiguous().numpy()
    w = weights.detach().to(torch.float32).contiguous().numpy()
    s = seeker.detach()[:, 0:2].to(torch.float32).contiguous().numpy()
    m = moved.detach()[..., 0:2].to(torch.float32).contiguous().numpy()
    out = np.empty((w.shape[0], m.shape[1]), dtype=np.float32)
    _collision_mass_kernel(p, w, s, m, f32(dt_s), f32(domain_size_m), f32(safe_distance_m**2), out)
    return torch.from_numpy(out)


__all__ = ["collision_mass"]
