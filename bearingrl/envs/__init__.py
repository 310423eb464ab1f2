"""TorchRL environments, their transforms and the gymnasium adapter."""

from bearingrl.envs.radiolocation import RadiolocationEnv, discrete_directions, reads_state

__all__ = ["RadiolocationEnv", "discrete_directions", "reads_state"]
