"""The posterior Cramér–Rao bound on the target's position, along each evaluated trajectory.

For the bearing sensor the information matrix of the target state ``x = [n, e, v_n, v_e]``
follows Tichavský's recursion (Tichavský, Muravchik and Nehorai 1998) for linear dynamics and
an additive Gaussian measurement,

    J_k = (Q + F_k J_{k-1}^{-1} F_kᵀ)^{-1} + h_k h_kᵀ / σ²,
    h_k = [−Δe/r², Δn/r², 0, 0],   (Δn, Δe) = target − seeker,  r = |(Δn, Δe)|,

with ``h`` the gradient of the bearing ``atan2(Δe, Δn)`` and ``σ`` the sensor's true noise (rad).
The world's target moves at constant velocity with no process noise, so ``Q = 0`` and the
recursion is, in information form, ``J_k = F_k^{-T} J_{k-1} F_k^{-1} + h_k h_kᵀ / σ²``. ``F_k`` is
the Jacobian of the true step at the true state: the constant-velocity matrix, with a wall
reflection's sign flip on the coordinate that reflected (``∂n'/∂n = −1``, ``∂n'/∂v_n = −dt``,
``∂v_n'/∂v_n = −1``). ``J_0`` is the inverse covariance of the world's start distribution (the
target uniform in ``[0.1 L, 0.9 L]²``, a uniform direction at ``target_speed_mps``). The bound on
the mean squared position error at step ``k`` is the position block's trace of ``J_k^{-1}``.

Evaluated along each episode's true path and the policy's seeker path, it is the bound
conditional on that path (the expectation of ``h hᵀ`` replaced by its value there), a
Monte-Carlo reading of the PCRB of the policy's own trajectories: an estimator that knew the
world's start distribution and the true noise could not do better on average. It does not apply
to the front/back sensor (a one-bit likelihood with no gradient); there the bound is NaN. Pure
numpy, batched over episodes (docs/model.md, "The posterior Cramér–Rao bound").
"""

from __future__ import annotations

import math

import numpy as np


def start_covariance(domain_size_m: float, target_speed_mps: float) -> np.ndarray:
    """The covariance ``[4, 4]`` of the world's target start: each position coordinate uniform
    over ``0.8 L`` (variance ``(0.8 L)² / 12``), each velocity component ``s cos φ`` with ``φ``
    uniform (variance ``s² / 2``), all uncorrelated."""
    pos = (0.8 * domain_size_m) ** 2 / 12.0
    vel = target_speed_mps**2 / 2.0
    return np.diag([pos, pos, vel, vel])


def step_jacobian_inverse(dt: float, reflected: np.ndarray) -> np.ndarray:
    """``F_k^{-1}`` ``[B, 4, 4]`` of the constant-velocity step with the coordinates that reflected
    (``reflected bool [B, 2]``, north and east) flipped; ``F^{-1} = [[S, −dt S], [0, S]]`` with
    ``S = diag(±1)`` (a reflection is its own inverse)."""
    batch = reflected.shape[0]
    sign = np.where(reflected, -1.0, 1.0)  # [B, 2]
    inverse = np.zeros((batch, 4, 4))
    for c in range(2):  # the two coordinates: a fixed 2, not a loop over episodes
        inverse[:, c, c] = sign[:, c]
        inverse[:, c, c + 2] = -dt * sign[:, c]
        inverse[:, c + 2, c + 2] = sign[:, c]
    return inverse


def bearing_gradient(seeker_ne: np.ndarray, target_ne: np.ndarray) -> np.ndarray:
    """``h`` ``[B, 4]``: the gradient of ``atan2(Δe, Δn)`` with respect to the target state."""
    dn = target_ne[:, 0] - seeker_ne[:, 0]
    de = target_ne[:, 1] - seeker_ne[:, 1]
    r2 = np.maximum(dn * dn + de * de, 1e-12)
    zeros = np.zeros_like(dn)
    return np.stack([-de / r2, dn / r2, zeros, zeros], axis=-1)


class BearingPCRB:
    """The recursion of the module docstring for a batch of ``B`` episodes.

    ``step(seeker_ne [B, 2], target [B, 4], reflected [B, 2])`` takes one measurement from the
    seeker's new position of the target's new state and returns the bound on the mean squared
    position error ``[B]`` (m²) after it."""

    def __init__(self, batch: int, dt_s: float, sigma_deg: float, start_cov: np.ndarray):
        self.dt = float(dt_s)
        self.sigma = math.radians(float(sigma_deg))
        self.info = np.broadcast_to(np.linalg.inv(start_cov), (batch, 4, 4)).copy()

    def step(self, seeker_ne: np.ndarray, target: np.ndarray, reflected: np.ndarray) -> np.ndarray:
        inverse = step_jacobian_inverse(self.dt, np.asarray(reflected, dtype=bool))
        self.info = np.einsum("bji,bjk,bkl->bil", inverse, self.info, inverse)  # F^{-T} J F^{-1}
        h = bearing_gradient(np.asarray(seeker_ne, dtype=np.float64), np.asarray(target, dtype=np.float64))
        self.info = self.info + h[:, :, None] * h[:, None, :] / self.sigma**2
        return self.position_mse()

    def position_mse(self) -> np.ndarray:
        """The bound on the mean squared position error ``[B]``: the trace of ``J^{-1}``'s
        position block."""
        covariance = np.linalg.inv(self.info)
        return covariance[:, 0, 0] + covariance[:, 1, 1]


__all__ = ["BearingPCRB", "bearing_gradient", "start_covariance", "step_jacobian_inverse"]
