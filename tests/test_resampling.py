"""Stratified resampling (docs/model.md, section 4): validity, unbiasedness, numerical safety, and
agreement with slow, obviously-correct references fed the same uniforms."""

import math

import pytest
import torch

from bearingrl.sim.filter import (
    FilterNoise,
    FilterParams,
    filter_update,
    stabilise_log_weights,
    stratified_resample_indices,
)


def _reference_searchsorted(weights: torch.Tensor, uniforms: torch.Tensor) -> torch.Tensor:
    """Point i of row b is (i + U[b, i]) / N; its ancestor is the first particle whose
    normalised CDF exceeds it (float64, binary search)."""
    w = weights.double()
    cdf = torch.cumsum(w, -1) / w.sum(-1, keepdim=True)
    n = w.shape[-1]
    points = (torch.arange(n, dtype=torch.float64) + uniforms.double()) / n
    return torch.searchsorted(cdf, points, right=True).clamp(max=n - 1)


def _reference_loop(weights: list[float], uniforms: list[float]) -> list[int]:
    """The textbook two-pointer stratified resampler, one row, plain Python floats."""
    n = len(weights)
    total = sum(weights)
    out, j, cdf = [], 0, weights[0] / total
    for i in range(n):
        point = (i + uniforms[i]) / n
        while cdf <= point and j < n - 1:
            j += 1
            cdf += weights[j] / total
        out.append(j)
    return out


def _random_weights(batch, n, gen, spread=2.0, dtype=torch.float32):
    return torch.exp(spread * torch.randn(batch, n, generator=gen, dtype=torch.float64)).to(dtype)


def _counts(indices: torch.Tensor, n: int) -> torch.Tensor:
    return torch.zeros(indices.shape[0], n, dtype=torch.int64).scatter_add_(1, indices, torch.ones_like(indices))


@pytest.mark.parametrize(("batch", "n"), [(1, 1), (3, 2), (5, 17), (4, 2000)])
def test_indices_are_a_valid_non_decreasing_resample(batch, n):
    gen = torch.Generator().manual_seed(n)
    w = _random_weights(batch, n, gen)
    idx = stratified_resample_indices(w, torch.rand(batch, n, generator=gen))
    assert idx.dtype == torch.int64 and idx.shape == (batch, n)
    assert bool(((idx >= 0) & (idx < n)).all())
    assert bool((idx[:, 1:] >= idx[:, :-1]).all())


def test_zero_weight_particles_are_never_selected():
    gen = torch.Generator().manual_seed(0)
    w = _random_weights(64, 100, gen)
    w[:, ::3] = 0.0  # includes the first particle; the last (index 99) has weight
    idx = stratified_resample_indices(w, torch.rand(64, 100, generator=gen))
    assert not bool((idx % 3 == 0).any())


def test_matches_a_searchsorted_reference_exactly_in_float64():
    gen = torch.Generator().manual_seed(1)
    w = _random_weights(32, 1000, gen, dtype=torch.float64)
    u = torch.rand(32, 1000, generator=gen, dtype=torch.float64)
    assert torch.equal(stratified_resample_indices(w, u), _reference_searchsorted(w, u))


def test_matches_a_python_loop_reference_exactly_in_float64():
    gen = torch.Generator().manual_seed(2)
    w = _random_weights(6, 200, gen, spread=3.0, dtype=torch.float64)
    w[0, 50:150] = 0.0
    u = torch.rand(6, 200, generator=gen, dtype=torch.float64)
    idx = stratified_resample_indices(w, u)
    for b in range(6):
        assert idx[b].tolist() == _reference_loop(w[b].tolist(), u[b].tolist())


def test_float32_agrees_with_the_reference_up_to_rounding_at_cdf_boundaries():
    """In float32 a point within ~1e-7 of a CDF step may pick the neighbour, so copy counts
    may differ by at most one and only a tiny share of indices (< 0.1 %) may differ."""
    gen = torch.Generator().manual_seed(3)
    w = _random_weights(16, 5000, gen)
    u = torch.rand(16, 5000, generator=gen)
    idx = stratified_resample_indices(w, u)
    ref = _reference_searchsorted(w, u)
    assert (idx != ref).double().mean().item() < 1e-3
    assert (_counts(idx, 5000) - _counts(ref, 5000)).abs().max().item() <= 1


def test_expected_copy_count_equals_n_times_weight():
    """Over R = 4000 independent draws (rows) of the same weights the mean copy count of
    particle i is N w_i. A stratified count spans at most two partial strata, so its variance
    is at most 0.5 and the standard error of the mean at most sqrt(0.5 / R) = 0.011; the
    tolerance is 5 of those (0.056 copies)."""
    reps, n = 4000, 64
    gen = torch.Generator().manual_seed(4)
    w = _random_weights(1, n, gen, spread=1.5).expand(reps, n).contiguous()
    idx = stratified_resample_indices(w, torch.rand(reps, n, generator=gen))
    mean_count = _counts(idx, n).double().mean(0)
    expected = n * w[0].double() / w[0].double().sum()
    assert (mean_count - expected).abs().max().item() < 5 * math.sqrt(0.5 / reps)
    # and each count is floor or ceil of N w_i, or one off that (low variance)
    counts = _counts(idx, n).double()
    assert ((counts - expected).abs() < 2.0).all()


def test_expected_copy_count_over_many_seeds_for_a_peaked_distribution():
    """Same as above with a few heavy particles among many light ones, over 200 seeds."""
    n, seeds = 500, 200
    w = torch.full((n,), 1e-3)
    w[[3, 250, 499]] = torch.tensor([0.2, 0.1, 0.05])
    totals = torch.zeros(n, dtype=torch.float64)
    for seed in range(seeds):
        gen = torch.Generator().manual_seed(seed)
        idx = stratified_resample_indices(w[None], torch.rand(1, n, generator=gen))
        totals += _counts(idx, n)[0].double()
    expected = n * w.double() / w.double().sum()
    assert (totals / seeds - expected).abs().max().item() < 5 * math.sqrt(0.5 / seeds)


@pytest.mark.parametrize(
    "case",
    ["all_minus_1e30", "all_minus_inf", "one_dominates", "one_finite_rest_minus_inf", "huge_spread", "mixed"],
)
def test_never_nan_for_degenerate_log_weights(case):
    n = 1000
    logw = torch.zeros(4, n)
    if case == "all_minus_1e30":
        logw[:] = -1e30
    elif case == "all_minus_inf":
        logw[:] = -math.inf
    elif case == "one_dominates":
        logw[:] = -1e30
        logw[:, 123] = 0.0
    elif case == "one_finite_rest_minus_inf":
        logw[:] = -math.inf
        logw[:, 7] = -5e4
    elif case == "huge_spread":
        logw = torch.linspace(-1e6, 1e3, n).expand(4, n).clone()
    else:
        logw[0] = -math.inf
        logw[1] = -1e30
        logw[2, :500] = -math.inf
        logw[3] = torch.randn(n) * 1e4
    stable = stabilise_log_weights(logw)
    assert bool(torch.isfinite(stable).all())
    weights = stable.exp()
    assert bool((weights.sum(-1) > 0).all())
    idx = stratified_resample_indices(weights, torch.rand(4, n, generator=torch.Generator().manual_seed(0)))
    assert bool(((idx >= 0) & (idx < n)).all())
    if case in ("all_minus_1e30", "all_minus_inf"):
        # uniform weights: stratified resampling keeps every particle exactly once
        assert torch.equal(idx, torch.arange(n).expand(4, n))
    if case == "one_dominates":
        assert bool((idx == 123).all())
    if case == "one_finite_rest_minus_inf":
        assert bool((idx == 7).all())


@pytest.mark.parametrize("ess_fraction", [None, 0.5])
@pytest.mark.parametrize("fill", [-1e30, -math.inf])
def test_filter_update_stays_finite_when_every_particle_is_impossible(ess_fraction, fill):
    params = FilterParams(n_particles=200, ess_fraction=ess_fraction)
    gen = torch.Generator().manual_seed(0)
    particles = torch.rand(4, 3, 200, generator=gen) * 200
    loglik = torch.full((3, 200), fill)
    logw = None if ess_fraction is None else torch.zeros(3, 200)
    noise = FilterNoise(torch.randn(4, 3, 200, generator=gen), torch.rand(3, 200, generator=gen))
    out, out_logw = filter_update(particles, logw, loglik, noise, params)
    assert bool(torch.isfinite(out).all())
    if out_logw is not None:
        assert bool(torch.isfinite(out_logw).all())
        assert bool(torch.isfinite(torch.softmax(out_logw, -1)).all())
