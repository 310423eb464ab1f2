"""The simulator's data types, shared by the torch simulator and the numba kernels.

``SimParams`` (the resolved parameters), ``SimState`` (the batched world and belief),
``StepNoise`` (the random inputs of one step), ``BeliefSummary`` (what a step reports) and
``TABLE_COLUMNS`` (the columns of the per-step table). Plain dataclasses of tensors and
floats: nothing here computes a step, so ``bearingrl.sim.simulator`` and
``bearingrl.kernels`` both import this module and neither imports the other's internals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from bearingrl.sim.filter import FilterNoise, FilterParams


@dataclass(frozen=True)
class SimParams:
    """Everything the simulator needs, in SI units and radians (resolved from ``EnvConfig``)."""

    filter: FilterParams
    seeker_speed_mps: float = 5.0
    max_turn_rad: float | None = None
    target_speed_mps: float = 1.7
    bins: int = 50
    obs_bins: int = 25
    safe_distance_m: float = 15.0
    seeker_start: tuple[float, float, float] | None = None  # (n, e, h_rad)
    target_start: tuple[float, float, float, float] | None = None
    reward_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)  # eq. 10's (l1, l2, l3)
    n_emitters: int = 1  # K: a state has B * K rows, row b * K + k is env b's emitter k (sim.emitters)

    @property
    def domain_size_m(self) -> float:
        return self.filter.domain_size_m

    @property
    def dt_s(self) -> float:
        return self.filter.dt_s


@dataclass
class SimState:
    """The batched world and belief.

    ``seeker [B, 3]`` (n, e, h rad), ``target [B, 4]`` (n, e, vn, ve),
    ``particles [4, B, N]``, ``logw [B, N]`` or None (uniform). With ``K`` emitters ``B`` counts
    rows, ``K`` per env (``sim.emitters``).
    """

    seeker: torch.Tensor
    target: torch.Tensor
    particles: torch.Tensor
    logw: torch.Tensor | None = None

    def where(self, mask: torch.Tensor, other: SimState) -> SimState:
        """Rows where ``mask [B]`` is true come from ``other``, the rest from ``self``."""
        logw = None
        if self.logw is not None or other.logw is not None:
            zeros = torch.zeros_like(self.particles[0])
            mine = self.logw if self.logw is not None else zeros
            theirs = other.logw if other.logw is not None else zeros
            logw = torch.where(mask[:, None], theirs, mine)
        return SimState(
            seeker=torch.where(mask[:, None], other.seeker, self.seeker),
            target=torch.where(mask[:, None], other.target, self.target),
            particles=torch.where(mask[None, :, None], other.particles, self.particles),
            logw=logw,
        )


@dataclass
class BeliefSummary:
    """Per-env outputs of a step, all ``[B]`` unless stated.

    ``entropy_norm`` is H_n, ``tracking_error_m`` is ``|E[b] - theta|`` (privileged),
    ``collision_fraction`` the belief mass within ``d`` of the seeker, ``near_collision``
    whether the *true* target is within ``d``, ``mean [B, 4]``, ``belief [B, m_obs, m_obs]``.
    """

    entropy_norm: torch.Tensor
    tracking_error_m: torch.Tensor
    collision_fraction: torch.Tensor
    near_collision: torch.Tensor
    mean: torch.Tensor
    belief: torch.Tensor
    table: torch.Tensor | None = None  # the step's ``step_table``, where the backend wrote it

    def reward_terms(self, domain_size_m: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The three terms of eq. 10, each in [0, 1]: entropy, tracking, collision."""
        tracking = torch.add(1.0, self.tracking_error_m, alpha=-1.0 / (domain_size_m * math.sqrt(2.0))).clamp_(0.0, 1.0)
        collision = torch.sub(1.0, self.collision_fraction).clamp_(0.0, 1.0)  # a float32 mass may pass 1 by a rounding
        return self.entropy_norm, tracking, collision


# The per-env scalars of a step, as the columns of one ``[B, 10]`` table
# (``simulator.step_table``): the env's small output keys are views of it (one split instead of
# a tensor op per key).
TABLE_COLUMNS = (
    "entropy",  # H_n, eq. 10's first term
    "tracking",  # E_n = clamp(1 - |E[b] - theta| / (L sqrt 2), 0, 1) (privileged)
    "collision",  # C = 1 - belief mass within d of the seeker
    "tracking_error_m",  # |E[b] - theta| (privileged)
    "entropy_norm",  # H_n again (its own column: the env's info key)
    "reward",  # eq. 10: l1 H_n + l2 E_n + l3 C with SimParams.reward_weights
    "seeker_n/L",
    "seeker_e/L",
    "sin_h",
    "cos_h",
)


@dataclass
class StepNoise:
    """Random inputs of one simulator step: ``observation [B]`` and the filter's noise."""

    observation: torch.Tensor
    filter: FilterNoise
