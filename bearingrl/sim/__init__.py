"""Pure-torch simulator: geometry, world, sensors, particle filter, belief summaries.

Nothing here imports torchrl. Shapes: seeker ``[B, 3]``, target ``[B, 4]``, particles
``[4, B, N]`` (structure of arrays). The angle convention lives in ``geometry``.
"""

from bearingrl.sim.factory import make_simulator, sim_params_from_config
from bearingrl.sim.filter import FilterParams
from bearingrl.sim.sensors import BearingSensor, FrontBackSensor
from bearingrl.sim.simulator import Simulator, sim_step, step_table, summarise
from bearingrl.sim.types import TABLE_COLUMNS, BeliefSummary, SimParams, SimState, StepNoise

__all__ = [
    "TABLE_COLUMNS",
    "BearingSensor",
    "BeliefSummary",
    "FilterParams",
    "FrontBackSensor",
    "SimParams",
    "SimState",
    "Simulator",
    "StepNoise",
    "make_simulator",
    "sim_params_from_config",
    "sim_step",
    "step_table",
    "summarise",
]
