"""Pure-torch simulator: geometry, world, sensors, particle filter, belief summaries, the one-step look-ahead.

Nothing here imports torchrl. Shapes: seeker ``[B, 3]``, target ``[B, 4]``, particles
``[4, B, N]`` (structure of arrays). The angle convention lives in ``geometry``. The data
types are in ``types``; the numba kernels of ``backend="fused"`` are ``bearingrl.kernels``,
imported only when that backend is used.
"""

from bearingrl.sim.factory import make_simulator, sim_params_from_config
from bearingrl.sim.filter import FilterParams
from bearingrl.sim.sensors import BearingSensor, FrontBackSensor
from bearingrl.sim.simulator import (
    BACKENDS,
    FUSED_FALLBACK,
    Simulator,
    fused_unavailable,
    sim_step,
    step_table,
    summarise,
    warn_fused_fallback,
)
from bearingrl.sim.types import TABLE_COLUMNS, BeliefSummary, SimParams, SimState, StepNoise

__all__ = [
    "BACKENDS",
    "FUSED_FALLBACK",
    "TABLE_COLUMNS",
    "BearingSensor",
    "BeliefSummary",
    "FilterParams",
    "FrontBackSensor",
    "SimParams",
    "SimState",
    "Simulator",
    "StepNoise",
    "fused_unavailable",
    "make_simulator",
    "sim_params_from_config",
    "sim_step",
    "step_table",
    "summarise",
    "warn_fused_fallback",
]
