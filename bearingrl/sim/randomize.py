"""Domain randomization: every episode of every env of a batch with its own world.

``EnvConfig.randomize`` names ranges (``config.RANDOMIZE_RANGES``): the true bearing noise
``sigma_deg``, the true target speed ``target_speed_mps`` (the filter's prior speed range
follows it, ``1.25 x`` the speed unless ``target_speed_max_mps`` fixes it), the filter's
assumed noise as a ratio of the true one, ``filter_sigma_ratio``, and the sensor itself:
``front_back_prob`` gives each episode the boolean front/back sensor with that probability. ``draw_episode_params``
draws them uniformly for the envs that start an episode; ``episode_simulator`` builds the
simulator whose sensor and filter carry one value per env (``[B]`` tensors broadcast through
the eager simulator's batched functions, so the step stays one batched pass).

``filter_parameters`` is what the agent may know of its world: the filter's own assumed
noise and prior speed range and which sensor it reads (never the true noise, which may differ
from the filter's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from bearingrl.config import RANDOMIZE_RANGES, EnvConfig
from bearingrl.sim.sensors import BearingSensor, FrontBackSensor, MixedSensor
from bearingrl.sim.simulator import Simulator

# The scales of ``filter_parameters``'s first two columns (the default world's values give 0.5,
# 0.43); the third is 1.0 where the episode's sensor is the boolean front/back one.
FILTER_SIGMA_SCALE_DEG = 10.0
FILTER_SPEED_SCALE_MPS = 5.0
FILTER_PARAMETER_NAMES = ("filter_sigma_deg/10", "filter_speed_max_mps/5", "front_back_sensor")


@dataclass
class EpisodeParams:
    """The world of each env's current episode, all ``[B]`` float32."""

    sigma_rad: torch.Tensor  # the true bearing noise
    filter_sigma_rad: torch.Tensor  # the filter's assumed noise
    target_speed_mps: torch.Tensor  # the true target speed
    speed_max_mps: torch.Tensor  # the filter's prior speed range [0, speed_max]
    front_back: torch.Tensor  # 1.0 where the episode's sensor is the front/back one, else 0.0

    def where(self, mask: torch.Tensor, other: EpisodeParams) -> EpisodeParams:
        """Rows where ``mask [B]`` is true come from ``other``."""
        return EpisodeParams(*(torch.where(mask, b, a) for a, b in zip(self.as_tuple(), other.as_tuple(), strict=True)))

    def as_tuple(self) -> tuple[torch.Tensor, ...]:
        return (self.sigma_rad, self.filter_sigma_rad, self.target_speed_mps, self.speed_max_mps, self.front_back)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"values": torch.stack(self.as_tuple()).clone()}

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor], device) -> EpisodeParams:
        rows = list(state["values"].to(device).clone().unbind(0))
        if len(rows) == 4:  # saved before the sensor could be randomized: every episode had the bearing sensor
            rows.append(torch.zeros_like(rows[0]))
        return cls(*rows)


def fixed_episode_params(cfg: EnvConfig, batch: int, device) -> EpisodeParams:
    """Every env with the config's own values."""

    def full(value: float) -> torch.Tensor:
        return torch.full((batch,), float(value), dtype=torch.float32, device=device)

    sigma = math.radians(cfg.sigma_deg)
    filter_sigma = math.radians(cfg.filter_sigma_deg) if cfg.filter_sigma_deg is not None else sigma
    speed_max = cfg.target_speed_max_mps if cfg.target_speed_max_mps is not None else 1.25 * cfg.target_speed_mps
    front_back = 1.0 if cfg.sensor == "front_back" else 0.0
    return EpisodeParams(full(sigma), full(filter_sigma), full(cfg.target_speed_mps), full(speed_max), full(front_back))


def draw_episode_params(cfg: EnvConfig, batch: int, generator: torch.Generator | None, device) -> EpisodeParams:
    """One draw per env of every range in ``cfg.randomize`` (in ``RANDOMIZE_RANGES`` order, one
    ``[B, k]`` uniform block from ``generator``, with one more column for the sensor when
    ``front_back_prob`` is drawn); the rest are the config's values."""
    ranges = cfg.randomize or {}
    keys = [k for k in RANDOMIZE_RANGES if k in ranges]
    fixed = fixed_episode_params(cfg, batch, device)
    if not keys:
        return fixed
    mixed = "front_back_prob" in ranges
    u = torch.rand(batch, len(keys) + int(mixed), generator=generator, device=device)
    drawn = {k: ranges[k][0] + (ranges[k][1] - ranges[k][0]) * u[:, i] for i, k in enumerate(keys)}
    sigma = torch.deg2rad(drawn["sigma_deg"]) if "sigma_deg" in drawn else fixed.sigma_rad
    if "filter_sigma_ratio" in drawn:
        filter_sigma = sigma * drawn["filter_sigma_ratio"]
    elif cfg.filter_sigma_deg is not None:
        filter_sigma = fixed.filter_sigma_rad
    else:
        filter_sigma = sigma
    speed = drawn.get("target_speed_mps", fixed.target_speed_mps)
    speed_max = fixed.speed_max_mps if cfg.target_speed_max_mps is not None else 1.25 * speed
    front_back = (u[:, -1] < drawn["front_back_prob"]).to(torch.float32) if mixed else fixed.front_back
    return EpisodeParams(sigma, filter_sigma, speed, speed_max, front_back)


def episode_simulator(
    base: Simulator, params: EpisodeParams, front_back_sensor: FrontBackSensor | None = None
) -> Simulator:
    """``base`` with one sensor noise, filter noise, target speed and prior range per env, and
    ``front_back_sensor`` in the envs whose draw gave them the boolean sensor (eager
    backend: the per-env values broadcast through its batched functions)."""
    p = base.params
    sim_params = replace(
        p,
        target_speed_mps=params.target_speed_mps,
        filter=replace(p.filter, speed_max_mps=params.speed_max_mps[:, None]),
    )
    sensor = base.sensor
    if isinstance(sensor, BearingSensor):
        sensor = BearingSensor(params.sigma_rad, params.filter_sigma_rad)
        if front_back_sensor is not None:  # front_back_prob: the boolean sensor where the draw says so
            sensor = MixedSensor(sensor, front_back_sensor, params.front_back > 0.5)
    return Simulator(sim_params, sensor, backend="eager")


def filter_parameters(params: EpisodeParams) -> torch.Tensor:
    """``[B, 3]``: the filter's assumed noise and prior speed range, scaled to O(1), and
    whether its sensor is the front/back one (``FILTER_PARAMETER_NAMES``)."""
    return torch.stack(
        (
            torch.rad2deg(params.filter_sigma_rad) / FILTER_SIGMA_SCALE_DEG,
            params.speed_max_mps / FILTER_SPEED_SCALE_MPS,
            params.front_back,
        ),
        dim=-1,
    )


__all__ = [
    "FILTER_PARAMETER_NAMES",
    "EpisodeParams",
    "draw_episode_params",
    "episode_simulator",
    "filter_parameters",
    "fixed_episode_params",
]
