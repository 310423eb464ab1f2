"""Planners that are not learned, with the TensorDict interface of a learned policy.

``RandomPolicy``, ``GreedyPolicy`` and ``MCTSPolicy`` read the env's TensorDict and write ``"action"``, so a
torchrl ``Collector`` and ``bearingrl.evaluation`` run them exactly like a trained actor.
``make_planner(name, config, seed, **params)`` builds one by name (``PLANNERS``).
``PriorGuidedTree`` is the tree with a learned policy ranking its root's actions (spec
``<mcts spec>+prior:<learned spec>``). ``NetworkPolicy`` (``pvnet:file=FILE``) is a policy-value
network of expert iteration acting alone; ``mcts:...:net=FILE`` is the tree with it.
``OrbitReference`` (``orbit``) is privileged: it reads the true target, a reference for how much
a world leaves to win, never a baseline.
"""

from __future__ import annotations

import inspect

from bearingrl.config import EnvConfig
from bearingrl.policies.greedy import GreedyPolicy
from bearingrl.policies.guided import PriorGuidedTree
from bearingrl.policies.mcts import MCTSPolicy
from bearingrl.policies.orbit import OrbitReference
from bearingrl.policies.policy_value import NetworkPolicy
from bearingrl.policies.random_policy import RandomPolicy
from bearingrl.sim.lookahead import planner_lambdas

PLANNERS = {
    "random": RandomPolicy,
    "greedy": GreedyPolicy,
    "mcts": MCTSPolicy,
    "orbit": OrbitReference,
    "pvnet": NetworkPolicy,
}
# Short parameter names accepted in specs like "greedy:K=4".
ALIASES = {"greedy": {"K": "samples"}, "orbit": {"r": "radius_m", "b": "offset_deg"}}
# One weight of eq. 10 each, for the planners with a ``lambdas`` parameter: "mcts:l2=5" is
# ``lambdas=(config's l1, 5, config's l3)`` (a spec list is comma-separated, so a tuple can't
# be written in one).
LAMBDA_KEYS = ("l1", "l2", "l3")


def _lambdas_from_keys(name: str, cls, config: EnvConfig, params: dict) -> dict:
    """``params`` with ``l1``/``l2``/``l3`` folded into ``lambdas`` (the others the config's)."""
    given = [k for k in LAMBDA_KEYS if k in params]
    if not given:
        return params
    if "lambdas" not in inspect.signature(cls).parameters:
        raise ValueError(f"planner {name!r}: {given} are eq. 10's weights, which it has none of")
    if params.get("lambdas") is not None:
        raise ValueError(f"planner {name!r}: give lambdas or {list(LAMBDA_KEYS)}, not both")
    params = dict(params)
    params["lambdas"] = tuple(params.pop(k, d) for k, d in zip(LAMBDA_KEYS, planner_lambdas(config, None)))
    return params


def make_planner(name: str, config: EnvConfig, seed: int = 0, **params):
    """The planner called ``name`` for an env with ``config``; unknown names or parameters
    raise ``ValueError`` listing the valid ones."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; valid planners: {list(PLANNERS)}")
    cls = PLANNERS[name]
    aliases = ALIASES.get(name, {})
    params = _lambdas_from_keys(name, cls, config, {aliases.get(k, k): v for k, v in params.items()})
    valid = [p for p in inspect.signature(cls).parameters if p not in ("config", "seed", "device")]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        shown = valid + list(aliases) + (list(LAMBDA_KEYS) if "lambdas" in valid else [])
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
        if "lambdas" in inspect.signature(cls).parameters:
            params.append("|".join(LAMBDA_KEYS) + " (one of lambdas)")
        lines.append(f"  {name}: " + ", ".join(params))
    return "\n".join(lines)


__all__ = [
    "GreedyPolicy",
    "MCTSPolicy",
    "NetworkPolicy",
    "OrbitReference",
    "PLANNERS",
    "PriorGuidedTree",
    "RandomPolicy",
    "describe_planners",
    "make_planner",
]
