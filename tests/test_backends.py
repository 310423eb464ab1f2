"""The compiled simulator backend agrees with the eager reference (issue 5)."""

from __future__ import annotations

import pytest
import torch
from backend_utils import assert_curves_agree, tracking_curves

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
    assert_curves_agree(tracking_curves("eager"), tracking_curves("compiled"), 40, 60)


def test_unknown_backend_is_rejected():
    with pytest.raises(ValueError, match="backend"):
        EnvConfig(backend="numba-please")
