"""Build a ``Simulator`` from an ``EnvConfig`` (degrees to radians, defaults resolved)."""

from __future__ import annotations

import math

from bearingrl.config import EnvConfig
from bearingrl.sim.filter import FilterParams
from bearingrl.sim.sensors import sensor_from_config
from bearingrl.sim.simulator import Simulator
from bearingrl.sim.types import SimParams


def sim_params_from_config(cfg: EnvConfig) -> SimParams:
    """Resolve an ``EnvConfig`` into the simulator's SI/radian parameters."""
    speed_max = cfg.target_speed_max_mps if cfg.target_speed_max_mps is not None else 1.25 * cfg.target_speed_mps
    filt = FilterParams(
        domain_size_m=cfg.domain_size_m,
        dt_s=cfg.dt_s,
        n_particles=cfg.n_particles,
        speed_max_mps=speed_max,
        pos_noise_m=cfg.pos_noise_m,
        vel_noise_mps=cfg.vel_noise_mps,
        ess_fraction=cfg.ess_fraction,
        inject_fraction=cfg.inject_fraction,
    )
    seeker_start = None
    if cfg.seeker_start is not None:
        n, e, h_deg = cfg.seeker_start
        seeker_start = (float(n), float(e), math.radians(h_deg) % (2 * math.pi))
    target_start = None if cfg.target_start is None else tuple(float(x) for x in cfg.target_start)
    return SimParams(
        filter=filt,
        seeker_speed_mps=cfg.seeker_speed_mps,
        max_turn_rad=None if cfg.max_turn_deg is None else math.radians(cfg.max_turn_deg),
        target_speed_mps=cfg.target_speed_mps,
        bins=cfg.bins,
        obs_bins=cfg.obs_bins,
        safe_distance_m=cfg.safe_distance_m,
        seeker_start=seeker_start,
        target_start=target_start,
        reward_weights=(float(cfg.lambda_entropy), float(cfg.lambda_tracking), float(cfg.lambda_collision)),
        n_emitters=cfg.n_emitters,
    )


def make_simulator(cfg: EnvConfig) -> Simulator:
    """The simulator an ``EnvConfig`` describes."""
    return Simulator(sim_params_from_config(cfg), sensor_from_config(cfg), backend=cfg.backend)
