"""Algorithms by name (``bearingrl train {dqn,ddpg,td3}``); tests iterate over it."""

from __future__ import annotations

from bearingrl.algorithms.base import Algorithm
from bearingrl.algorithms.ddpg import DDPG
from bearingrl.algorithms.dqn import DQN
from bearingrl.algorithms.td3 import TD3

ALGORITHMS: dict[str, type[Algorithm]] = {"dqn": DQN, "ddpg": DDPG, "td3": TD3}


def get_algorithm(name: str) -> type[Algorithm]:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}") from None
