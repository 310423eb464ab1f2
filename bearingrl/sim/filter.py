"""The batched particle filter: prior, predict, weight, stratified resampling.

Particles are structure-of-arrays ``[4, B, N]`` (n, e, vn, ve), so every elementwise pass
reads contiguous memory. Log-weights are ``[B, N]``. Every function is pure and takes its
random numbers as inputs, so a slow reference implementation can be fed the same noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from bearingrl.sim.geometry import TWO_PI, direction_to_ne
from bearingrl.sim.world import reflect_in_domain

LOG_WEIGHT_FLOOR = -1e30


@dataclass(frozen=True)
class FilterParams:
    """Numbers the filter needs, resolved from ``EnvConfig`` (SI units, radians)."""

    domain_size_m: float = 200.0
    dt_s: float = 1.0
    n_particles: int = 2000
    speed_max_mps: float = 2.125
    pos_noise_m: float = 1.0
    vel_noise_mps: float = 0.05
    ess_fraction: float | None = None
    inject_fraction: float = 0.0


def prior_from_uniforms(u: torch.Tensor, params: FilterParams) -> torch.Tensor:
    """Map uniforms ``[4, *S]`` to prior particles ``[4, *S]``: position uniform in the
    domain, direction uniform, speed uniform in ``[0, speed_max]``."""
    size = params.domain_size_m
    direction = u[2] * TWO_PI
    speed = u[3] * params.speed_max_mps
    dn, de = direction_to_ne(direction)
    return torch.stack((u[0] * size, u[1] * size, speed * dn, speed * de))


def sample_prior(batch: int, params: FilterParams, generator: torch.Generator | None, device="cpu") -> torch.Tensor:
    """Draw ``[4, B, N]`` particles from the prior."""
    u = torch.rand(4, batch, params.n_particles, generator=generator, device=device)
    return prior_from_uniforms(u, params)


def predict(particles: torch.Tensor, noise: torch.Tensor, params: FilterParams) -> torch.Tensor:
    """Constant-velocity prediction with Gaussian process noise, reflecting at the walls.

    ``noise`` is standard normal ``[4, B, N]``: position noise ``pos_noise_m`` (m per step)
    on n, e and velocity noise ``vel_noise_mps`` (m/s per step) on vn, ve. The position
    moves with the old velocity: ``x' = x + v dt + q_p eps``, ``v' = v + q_v eps``.
    Returns a new tensor; the input is not modified.
    """
    pos = torch.add(particles[0:2], particles[2:4], alpha=params.dt_s).add_(noise[0:2], alpha=params.pos_noise_m)
    vel = torch.add(particles[2:4], noise[2:4], alpha=params.vel_noise_mps)
    pos, vel = reflect_in_domain(pos, vel, params.domain_size_m)
    return torch.cat((pos, vel))


def stabilise_log_weights(logw: torch.Tensor) -> torch.Tensor:
    """Subtract the per-row maximum so the largest log-weight is 0; ``-inf`` becomes a finite floor.

    Never NaN for finite or ``-inf`` inputs, never all-zero weights after ``exp``.
    """
    logw = logw.clamp(min=LOG_WEIGHT_FLOOR)
    return logw.sub_(logw.amax(-1, keepdim=True))


def systematic_indices(weights: torch.Tensor, n: int, u: torch.Tensor) -> torch.Tensor:
    """Systematic resampling: ``n`` ancestor indices per row of ``weights [B, N]`` (positive row
    sums, unnormalised is fine) at the points ``(k + u[b]) / n`` of the normalised CDF, one
    offset ``u [B]`` in [0, 1) per row. Computed in the dtype of ``weights``; ``int64 [B, n]``."""
    cdf = torch.cumsum(weights, -1)
    cdf = cdf / cdf[:, -1:]
    points = (torch.arange(n, device=weights.device, dtype=weights.dtype)[None] + u[:, None]) / n
    return torch.searchsorted(cdf, points).clamp_(max=weights.shape[-1] - 1)


def stratified_resample_indices(weights: torch.Tensor, uniforms: torch.Tensor) -> torch.Tensor:
    """Stratified resampling in O(N) per row, without binary search.

    ``weights [B, N]`` non-negative with a positive row sum (unnormalised is fine);
    ``uniforms [B, N]`` in [0, 1). Point ``i`` of row ``b`` is ``(i + U[b, i]) / N`` in
    the normalised CDF; it selects the first particle whose CDF exceeds it. Returns
    ``int64 [B, N]`` ancestor indices in non-decreasing order.

    How: the number of points below a CDF value ``c`` is ``k + [U[k] < N c - k]`` with
    ``k = floor(N c)``; counting, for every number of points, how many particles have that
    many points below them, and taking a cumulative sum, gives every point the number of
    particles whose CDF lies at or below it: its ancestor.
    """
    batch, n = weights.shape
    scaled = torch.cumsum(weights, dim=-1)
    scaled.mul_(n / scaled[:, -1:])
    k = scaled.to(torch.int64).clamp_(max=n - 1)  # floor, as scaled >= 0
    below = torch.gather(uniforms, 1, k).lt_(scaled.sub_(k)).to(torch.int64).add_(k)  # in [0, n]
    hits = torch.zeros(batch, n + 1, dtype=torch.int64, device=weights.device)
    hits.scatter_add_(1, below, torch.ones_like(below))
    # The last particle's own count (n, up to rounding) lands in column n and is dropped.
    return torch.cumsum(hits[:, :n], dim=-1).clamp_(max=n - 1)


def gather_particles(particles: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    """Select ancestors: ``[4, B, N]`` gathered along particles by ``indices [B, N]``."""
    return torch.gather(particles, 2, indices.unsqueeze(0).expand(4, -1, -1))


@dataclass
class FilterNoise:
    """Random inputs of one filter step.

    ``process [4, B, N]`` standard normal; ``resample [B, N]`` uniform;
    ``inject [5, B, N]`` uniform (row 0 selects, rows 1..4 draw the prior), or None.
    """

    process: torch.Tensor
    resample: torch.Tensor
    inject: torch.Tensor | None = None


def draw_filter_noise(batch: int, params: FilterParams, generator, device="cpu") -> FilterNoise:
    """Draw the random inputs of one step."""
    n = params.n_particles
    process = torch.randn(4, batch, n, generator=generator, device=device)
    resample = torch.rand(batch, n, generator=generator, device=device)
    inject = None
    if params.inject_fraction > 0.0:
        inject = torch.rand(5, batch, n, generator=generator, device=device)
    return FilterNoise(process, resample, inject)


def filter_update(
    particles: torch.Tensor,
    logw: torch.Tensor | None,
    loglik: torch.Tensor,
    noise: FilterNoise,
    params: FilterParams,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Weight and resample already-predicted particles.

    ``logw`` are the carried log-weights ``[B, N]`` (``None`` = uniform, the default
    resample-every-step mode). Returns the new particles and log-weights (``None`` when every
    row was resampled). With ``ess_fraction`` set, only rows whose ESS falls below
    ``ess_fraction * N`` are resampled; the others keep their weights.
    """
    new_logw = stabilise_log_weights(loglik if logw is None else logw + loglik)
    weights = new_logw.exp() if params.ess_fraction is not None else new_logw.exp_()
    indices = stratified_resample_indices(weights, noise.resample)
    resampled = gather_particles(particles, indices)
    if params.ess_fraction is None:
        out, out_logw = resampled, None
    else:
        w = weights / weights.sum(-1, keepdim=True)
        ess = 1.0 / w.square().sum(-1)
        redo = ess < params.ess_fraction * params.n_particles  # [B]
        out = torch.where(redo[None, :, None], resampled, particles)
        out_logw = torch.where(redo[:, None], torch.zeros_like(new_logw), new_logw)
    if noise.inject is not None:
        chosen = noise.inject[0] < params.inject_fraction  # [B, N]
        out = torch.where(chosen.unsqueeze(0), prior_from_uniforms(noise.inject[1:], params), out)
        if out_logw is not None:
            # An injected particle carries the average weight of its row.
            mean_logw = torch.logsumexp(out_logw, -1, keepdim=True) - torch.log(
                torch.tensor(float(params.n_particles), device=out_logw.device)
            )
            out_logw = torch.where(chosen, mean_logw, out_logw)
    return out, out_logw
