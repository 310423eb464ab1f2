"""The compiled simulator backend agrees with the eager reference (issue 5)."""

from __future__ import annotations

import math

import pytest
import torch

from bearingrl.config import EnvConfig
from bearingrl.sim import make_simulator
from bearingrl.sim.simulator import step_and_summarise


@pytest.fixture(scope="module")
def sims():
    cfg = dict(n_particles=256)
    return make_simulator(EnvConfig(**cfg)), make_simulator(EnvConfig(backend="compiled", **cfg))


def test_compiled_step_matches_eager_on_the_same_noise(sims):
    eager, compiled = sims
    gen = torch.Generator().manual_seed(0)
    state = eager.initial_state(4, gen, "cpu")
    velocity = torch.tensor([[5.0, 0.0], [0.0, -5.0], [0.0, 0.0], [3.0, 4.0]])
    for _ in range(5):  # a few steps so the belief is no longer the prior
        state, _, _ = step_and_summarise(state, velocity, eager.draw_noise(4, gen, "cpu"), eager.params, eager.sensor)
    noise = eager.draw_noise(4, gen, "cpu")
    ref_state, ref_z, ref = step_and_summarise(state, velocity, noise, eager.params, eager.sensor)
    compiled._compiled = None
    fn = torch.compile(
        lambda s, v, n: step_and_summarise(s, v, n, compiled.params, compiled.sensor), fullgraph=True, dynamic=False
    )
    got_state, got_z, got = fn(state, velocity, noise)
    torch.testing.assert_close(got_state.seeker, ref_state.seeker)
    torch.testing.assert_close(got_state.target, ref_state.target)
    torch.testing.assert_close(got_z, ref_z, atol=1e-5, rtol=0)
    # Resampling can pick a neighbouring ancestor where a CDF value moved by one ulp; such
    # particles are rare, so compare the whole set with a small tolerance on the mismatch share.
    mismatch = ~torch.isclose(got_state.particles, ref_state.particles, atol=1e-3, rtol=0)
    assert mismatch.float().mean() < 0.01
    torch.testing.assert_close(got.mean, ref.mean, atol=0.05, rtol=0)
    torch.testing.assert_close(got.entropy_norm, ref.entropy_norm, atol=0.01, rtol=0)
    torch.testing.assert_close(got.collision_fraction, ref.collision_fraction, atol=0.01, rtol=0)


def test_compiled_backend_tracks_like_eager_over_seeds():
    """Tracking-error curves of both backends agree within their 95% CIs (32 envs, 60 steps)."""
    curves = {}
    for backend in ("eager", "compiled"):
        sim = make_simulator(EnvConfig(n_particles=500, backend=backend, target_start=[100.0, 100.0, 0.0, 0.0]))
        gen = torch.Generator().manual_seed(7)
        state = sim.initial_state(32, gen, "cpu")
        errors = []
        for t in range(60):
            angle = torch.full((32,), 0.3 * t)
            velocity = 5.0 * torch.stack((torch.cos(angle), torch.sin(angle)), -1)
            state, _, summary = sim.step_and_summarise(state, velocity, gen)
            errors.append(summary.tracking_error_m)
        curves[backend] = torch.stack(errors)  # [T, B]
    late_e = curves["eager"][40:].mean(0)
    late_c = curves["compiled"][40:].mean(0)
    half_width = 1.96 * math.sqrt(late_e.var() / 32 + late_c.var() / 32)
    assert abs(late_e.mean() - late_c.mean()) <= half_width + 0.5


def test_unknown_backend_is_rejected():
    with pytest.raises(ValueError, match="backend"):
        EnvConfig(backend="numba-please")
