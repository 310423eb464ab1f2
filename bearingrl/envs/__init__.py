"""TorchRL environments, their transforms and the gymnasium adapter."""

from bearingrl.envs.radiolocation import RadiolocationEnv, discrete_directions, reads_state
from bearingrl.envs.shield import SafetyShield, ShieldConfig

__all__ = ["RadiolocationEnv", "SafetyShield", "ShieldConfig", "discrete_directions", "reads_state"]
