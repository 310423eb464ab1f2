"""DQN, DDPG, TD3, discrete and continuous SAC built from TorchRL parts; only what differs lives here."""

from bearingrl.algorithms.base import ActorCriticConfig, Algorithm, AlgorithmConfig
from bearingrl.algorithms.csac import CSAC, CSACConfig
from bearingrl.algorithms.ddpg import DDPG, DDPGConfig
from bearingrl.algorithms.dqn import DQN, DQNConfig
from bearingrl.algorithms.networks import ModelConfig, ObservationLayout
from bearingrl.algorithms.registry import ALGORITHMS, get_algorithm
from bearingrl.algorithms.sac import SAC, SACConfig
from bearingrl.algorithms.td3 import TD3, TD3Config

__all__ = [
    "ALGORITHMS",
    "ActorCriticConfig",
    "Algorithm",
    "AlgorithmConfig",
    "CSAC",
    "CSACConfig",
    "DDPG",
    "DDPGConfig",
    "DQN",
    "DQNConfig",
    "ModelConfig",
    "ObservationLayout",
    "SAC",
    "SACConfig",
    "TD3",
    "TD3Config",
    "get_algorithm",
]
