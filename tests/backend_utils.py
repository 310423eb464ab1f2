"""Shared by the backend agreement tests: tracking-error curves of one backend over seeds."""

from __future__ import annotations

import math

import torch

from bearingrl.config import EnvConfig
from bearingrl.sim import make_simulator


def tracking_curves(backend: str, envs: int = 32, steps: int = 60, seed: int = 7) -> torch.Tensor:
    """Tracking error ``[steps, envs]`` of a seeker circling a stationary target at (100, 100)."""
    sim = make_simulator(EnvConfig(n_particles=500, backend=backend, target_start=[100.0, 100.0, 0.0, 0.0]))
    gen = torch.Generator().manual_seed(seed)
    state = sim.initial_state(envs, gen, "cpu")
    errors = []
    for t in range(steps):
        angle = torch.full((envs,), 0.3 * t)
        velocity = 5.0 * torch.stack((torch.cos(angle), torch.sin(angle)), -1)
        state, _, summary = sim.step_and_summarise(state, velocity, gen)
        errors.append(summary.tracking_error_m)
    return torch.stack(errors)


def assert_curves_agree(a: torch.Tensor, b: torch.Tensor, lo: int, hi: int) -> None:
    """Per-env mean errors over steps ``[lo, hi)`` agree within the 95% CI of the difference
    (plus 0.5 m, as both backends' filters are noisy estimators of the same thing)."""
    mean_a, mean_b = a[lo:hi].mean(0), b[lo:hi].mean(0)
    half_width = 1.96 * math.sqrt(mean_a.var() / a.shape[1] + mean_b.var() / b.shape[1])
    assert abs(mean_a.mean() - mean_b.mean()) <= half_width + 0.5
