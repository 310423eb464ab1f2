"""The posterior Cramér–Rao bound (bearingrl.stats.pcrb): the recursion against the closed form
for Q = 0 on a fixed seeker path, the reflection's Jacobian against finite differences of the
world's own step, and the bound as the evaluation records it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bearingrl import EnvConfig
from bearingrl.sim.world import reflect_in_domain
from bearingrl.stats.pcrb import BearingPCRB, bearing_gradient, start_covariance, step_jacobian_inverse

DT, SIGMA_DEG = 1.0, 5.0


def _closed_form(x0, seekers, cov0, sigma):
    """``J_k = Φ_k^{-T} (J_0 + Σ_i Φ_iᵀ h_i h_iᵀ Φ_i) Φ_k^{-1}``, ``Φ_i = F^i``: all the
    information about the start, carried to step k (no reflection)."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = DT
    info0 = np.linalg.inv(cov0)
    total, phi, out = info0.copy(), np.eye(4), []
    for seeker in seekers:
        phi = f @ phi
        x = phi @ x0
        h = bearing_gradient(seeker[None], x[None])[0]
        total = total + phi.T @ np.outer(h, h) @ phi / math.radians(sigma) ** 2
        phi_inv = np.linalg.inv(phi)
        cov = np.linalg.inv(phi_inv.T @ total @ phi_inv)
        out.append(cov[0, 0] + cov[1, 1])
    return np.array(out)


def test_the_recursion_is_the_closed_form_with_no_process_noise_on_a_fixed_seeker_path():
    x0 = np.array([60.0, 80.0, 1.2, -0.9])
    steps = 40
    seekers = np.stack([np.array([100.0, 100.0]) + 3.0 * np.array([math.cos(t / 5), math.sin(t / 5)]) * t
                        for t in range(1, steps + 1)])  # fmt: skip
    cov0 = start_covariance(200.0, 1.5)
    pcrb = BearingPCRB(1, DT, SIGMA_DEG, cov0)
    x, got = x0.copy(), []
    for seeker in seekers:
        x = np.array([x[0] + x[2] * DT, x[1] + x[3] * DT, x[2], x[3]])
        got.append(pcrb.step(seeker[None], x[None], np.zeros((1, 2), bool))[0])
    expected = _closed_form(x0, seekers, cov0, SIGMA_DEG)
    np.testing.assert_allclose(got, expected, rtol=1e-8)
    # information about the start only grows, but the position's bound may rise between bearings
    # (the velocity's uncertainty carries into the position): far below the start's spread by the end
    assert got[0] < np.trace(cov0[:2, :2]) and got[-1] < 0.01 * np.trace(cov0[:2, :2])


def test_a_reflections_jacobian_is_the_finite_difference_of_the_worlds_own_step():
    domain = 200.0
    state = np.array([199.0, 50.0, 1.7, -0.4])  # crosses the north wall this step

    def step(x):
        pos, vel = reflect_in_domain(torch.tensor(x[:2] + x[2:] * DT), torch.tensor(x[2:]), domain)
        return np.concatenate([pos.numpy(), vel.numpy()])

    eps = 1e-6
    jac = np.stack([(step(state + eps * e) - step(state - eps * e)) / (2 * eps) for e in np.eye(4)], axis=1)
    moved = step(state)
    reflected = np.sign(moved[2:]) * np.sign(state[2:]) < 0
    assert reflected.tolist() == [True, False]
    np.testing.assert_allclose(step_jacobian_inverse(DT, reflected[None])[0], np.linalg.inv(jac), atol=1e-6)


def test_the_bound_falls_with_the_sensor_noise_and_is_recorded_for_bearings_only():
    from bearingrl.evaluation import evaluate

    world = EnvConfig(n_particles=300, horizon=30, backend="fused")
    runs = {}
    for sigma in (2.0, 10.0):
        runs[sigma] = evaluate("greedy:K=1", world.__class__(**{**world.__dict__, "sigma_deg": sigma}), 8, 3,
                               chunk_size=8, burn_in_steps=10, record_episode=False)  # fmt: skip
    low, high = (runs[s].per_episode["pcrb_rmse_burn_in_m"] for s in (2.0, 10.0))
    assert np.all(np.isfinite(low)) and np.all(low < high)
    bound = runs[2.0].records.pcrb_position_mse
    assert bound.shape == (8, 30) and np.all(bound > 0)
    front_back = evaluate("greedy:K=1", world.__class__(**{**world.__dict__, "sensor": "front_back"}), 4, 3,
                          chunk_size=4, burn_in_steps=10, record_episode=False)  # fmt: skip
    assert np.isnan(front_back.per_episode["pcrb_rmse_burn_in_m"]).all()  # no gradient of a one-bit likelihood
    assert np.isfinite(front_back.per_episode["rmse_burn_in_m"]).all()


@pytest.mark.parametrize("speed", [0.5, 2.5])
def test_the_start_covariance_is_the_worlds_start_distribution(speed):
    gen = np.random.default_rng(0)
    n = 200_000
    pos = gen.uniform(20.0, 180.0, size=(n, 2))
    phi = gen.uniform(0.0, 2 * math.pi, size=n)
    vel = speed * np.stack([np.cos(phi), np.sin(phi)], -1)
    sample = np.cov(np.concatenate([pos, vel], 1).T)
    np.testing.assert_allclose(start_covariance(200.0, speed), sample, atol=0.02 * np.diag(sample).max())
