"""Algorithms by name (``bearingrl train {dqn,ddpg,td3,sac,csac}``): the one registry of learners.

Everything else that depends on the algorithm is derived from it: the ``algo`` section of a
training config (``ALGORITHMS[name].config_class``), the action space a run needs
(``ALGORITHMS[name].action_space``), the CLI's choices; tests iterate over it.
"""

from __future__ import annotations

from bearingrl.algorithms.base import Algorithm
from bearingrl.algorithms.csac import CSAC
from bearingrl.algorithms.ddpg import DDPG
from bearingrl.algorithms.dqn import DQN
from bearingrl.algorithms.sac import SAC
from bearingrl.algorithms.td3 import TD3

ALGORITHMS: dict[str, type[Algorithm]] = {cls.name: cls for cls in (DQN, DDPG, TD3, SAC, CSAC)}


def get_algorithm(name: str) -> type[Algorithm]:
    """The algorithm class called ``name``; ``ValueError`` listing the names otherwise."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}") from None


__all__ = ["ALGORITHMS", "get_algorithm"]
