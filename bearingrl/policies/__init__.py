"""Planners that are not learned, with the TensorDict interface of a learned policy.

``RandomPolicy``, ``GreedyPolicy`` and ``MCTSPolicy`` read the env's TensorDict and write ``"action"``, so a
torchrl ``Collector`` and ``bearingrl.evaluation`` run them exactly like a trained actor.
``make_planner(name, config, seed, **params)`` builds one by name (``PLANNERS``).
``OrbitReference`` (``orbit``) is privileged: it reads the true target, a reference for how much
a world leaves to win, never a baseline.
"""

from __future__ import annotations

import inspect

from bearingrl.config import EnvConfig
from bearingrl.policies.greedy import GreedyPolicy
from bearingrl.policies.mcts import MCTSPolicy
from bearingrl.policies.orbit import OrbitReference
from bearingrl.policies.random_policy import RandomPolicy

PLANNERS = {"random": RandomPolicy, "greedy": GreedyPolicy, "mcts": MCTSPolicy, "orbit": OrbitReference}
# Short parameter names accepted in specs like "greedy:K=4".
ALIASES = {"greedy": {"K": "samples"}, "orbit": {"r": "radius_m", "b": "offset_deg"}}


def make_planner(name: str, config: EnvConfig, seed: int = 0, **params):
    """The planner called ``name`` for an env with ``config``; unknown names or parameters
    raise ``ValueError`` listing the valid ones."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; valid planners: {list(PLANNERS)}")
    cls = PLANNERS[name]
    aliases = ALIASES.get(name, {})
    params = {aliases.get(k, k): v for k, v in params.items()}
    valid = [p for p in inspect.signature(cls).parameters if p not in ("config", "seed", "device")]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        shown = valid + list(aliases)
        raise ValueError(f"planner {name!r}: unknown parameter(s) {unknown}; valid parameters: {shown}")
    return cls(config, seed=seed, **params)


def describe_planners() -> str:
    """One line per planner: its spec name and constructor parameters with their defaults
    (and the short aliases), for ``--help`` texts."""
    lines = []
    for name, cls in PLANNERS.items():
        aliases = {v: k for k, v in ALIASES.get(name, {}).items()}
        params = [
            f"{p.name}{'|' + aliases[p.name] if p.name in aliases else ''}={p.default!r}"
            for p in inspect.signature(cls).parameters.values()
            if p.name not in ("config", "device")
        ]
        lines.append(f"  {name}: " + ", ".join(params))
    return "\n".join(lines)


__all__ = [
    "GreedyPolicy",
    "MCTSPolicy",
    "OrbitReference",
    "PLANNERS",
    "RandomPolicy",
    "describe_planners",
    "make_planner",
]
