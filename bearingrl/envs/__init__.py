"""TorchRL environments, their transforms and the gymnasium adapter."""

from bearingrl.envs.radiolocation import RadiolocationEnv, discrete_directions, reads_state
from bearingrl.envs.shield import SafetyShield

__all__ = ["RadiolocationEnv", "SafetyShield", "discrete_directions", "reads_state"]
