"""Policy-spec modifiers: what follows a spec after ``+`` and changes how it runs.

One table, ``MODIFIERS``, that the spec parser (``policy_spec.parse_policy_spec``), the
preparation (``policy_spec.prepare_policy``), the ``--help`` texts and docs/evaluation.md read:

- ``<spec>+shield[:threshold=0.05][:d=<m>]``: any spec (a planner, ``pretrained:<name>``, a
  checkpoint path) under ``bearingrl.envs.SafetyShield``, put over the policy's own transform (the
  env emits the particles the shield reads); ``threshold`` is the largest predicted collision mass
  (default 0.05), ``d`` the safe distance in metres (default the world's);
- ``<mcts spec>+prior:<learned spec>``: the tree planner with its root's actions ranked by a
  discrete learner's scores (``bearingrl.policies.guided.PriorGuidedTree``), run in the learned
  policy's env (its observation transforms and its shield, over a base env that emits the
  particle state the tree reads).

A new modifier is one ``Modifier`` row: its mark, how it splits a spec's text, how it prepares
the policy, and its help line.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from bearingrl.yamlio import load_yaml

SHIELD_PARAMS = {"threshold": "threshold", "d": "distance_m"}  # spec key -> SafetyShield / ShieldConfig field


@dataclass(frozen=True)
class Modifier:
    """One spec modifier. ``split(text)`` returns ``(inner spec text, params)`` or ``None`` when
    ``text`` does not carry the modifier (``ValueError`` when it carries it badly);
    ``prepare(spec, env_config, prepare_policy)`` returns the ``PreparedPolicy``."""

    kind: str  # the PolicySpec.kind it parses to
    mark: str
    split: Callable[[str], tuple[str, dict[str, Any]] | None]
    prepare: Callable[..., Any]
    help: str


def shield_params(items, where: str = "shield parameter") -> dict[str, Any]:
    """``["threshold=0.1", "d=18"]`` -> ``{"threshold": 0.1, "distance_m": 18}`` (the keys of
    ``SHIELD_PARAMS`` to ``SafetyShield`` / ``ShieldConfig`` fields; blank items skipped);
    ``ValueError`` starting with ``where`` on an item that is not ``key=value`` with a known key."""
    params: dict[str, Any] = {}
    for item in (x.strip() for x in items if x.strip()):
        key, sep, raw = item.partition("=")
        if not sep or key.strip() not in SHIELD_PARAMS:
            raise ValueError(f"{where} {item!r} must be key=value with key in {list(SHIELD_PARAMS)}")
        params[SHIELD_PARAMS[key.strip()]] = load_yaml(raw)
    return params


def _split_shield(text: str) -> tuple[str, dict[str, Any]] | None:
    """``"greedy:K=4+shield:threshold=0.1"`` -> ``("greedy:K=4", {"threshold": 0.1})``."""
    if SHIELD.mark not in text:
        return None
    inner, _, tail = text.rpartition(SHIELD.mark)
    if not inner.strip():
        raise ValueError(f"policy spec {text!r}: '+shield' needs a policy before it")
    return inner.strip(), shield_params(tail.split(":"), f"policy spec {text!r}: shield parameter")


def _prepare_shielded(spec, env_config, prepare_policy):
    """The inner spec's ``PreparedPolicy`` with the shield on top; ``ValueError`` on bad values."""
    from bearingrl.envs.shield import SafetyShield

    inner = prepare_policy(spec.name, env_config)
    SafetyShield(inner.env_config, **spec.params)  # fail early on bad values
    inner_transform = inner.make_transform

    def make_transform(_config=inner.env_config, _params=spec.params):
        from torchrl.envs import Compose

        from bearingrl.envs.shield import shield_stack

        shield = SafetyShield(_config, **_params)
        if inner_transform is None:
            return shield
        return Compose(*shield_stack(inner_transform(), shield))

    return replace(
        inner,
        label=spec.label,
        slug=spec.slug,
        needs_state=True,
        make_transform=make_transform,
        description=f"{inner.description} + {SafetyShield(inner.env_config, **spec.params)!r}",
        fingerprint=f"{inner.fingerprint} + shield {sorted(spec.params.items())}" if inner.fingerprint else "",
    )


def _split_prior(text: str) -> tuple[str, dict[str, Any]] | None:
    """``"mcts:depth=9+prior:pretrained:x"`` -> ``("mcts:depth=9", {"prior": "pretrained:x"})``."""
    if PRIOR.mark not in text:
        return None
    tree, _, prior = text.partition(PRIOR.mark)
    tree, prior = tree.strip(), prior.strip()
    if not tree or not prior:
        raise ValueError(f"policy spec {text!r}: '+prior:' needs a tree spec before it and a learned policy after it")
    if tree.split(":", 1)[0].strip() != "mcts":
        raise ValueError(f"policy spec {text!r}: '+prior:' guides the tree planner only (an 'mcts' spec), got {tree!r}")
    return tree, {"prior": prior}


def _prepare_guided(spec, env_config, prepare_policy):
    """A guided tree: the prior (a learned policy) prepared first, the tree in its world."""
    from bearingrl.policies.guided import PriorGuidedTree

    learned = prepare_policy(spec.params["prior"], env_config)
    tree = prepare_policy(spec.name, learned.env_config)
    prior = learned.make_module(0)
    make_tree = tree.make_module

    def make_module(seed: int):
        return PriorGuidedTree(prior, make_tree(seed))

    return replace(
        learned,
        label=spec.label,
        slug=spec.slug,
        make_module=make_module,
        needs_state=True,
        description=f"{tree.description} with the root ranked by {learned.description}",
        fingerprint=f"guided {tree.fingerprint} prior {learned.fingerprint}",
    )


SHIELD = Modifier(
    kind="shielded",
    mark="+shield",
    split=_split_shield,
    prepare=_prepare_shielded,
    help="any spec + shield: <spec>+shield[:threshold=0.05][:d=<safe distance m>]"
    " (e.g. pretrained:sac_entropy_shield_avg5+shield:threshold=0.01)",
)
PRIOR = Modifier(
    kind="guided",
    mark="+prior:",
    split=_split_prior,
    prepare=_prepare_guided,
    help="mcts spec + learned prior: <mcts spec>+prior:<learned spec>, the root's actions ranked by a"
    " discrete learner's scores (e.g. mcts:iterations=20:depth=9+prior:pretrained:sac_entropy_shield_front_back_avg5)",
)
# in the order a spec's text is split: the shield wraps anything, a guided tree included
MODIFIERS = (SHIELD, PRIOR)
BY_KIND = {m.kind: m for m in MODIFIERS}


def modifiers_help() -> str:
    """Every modifier's line, for ``--help`` texts."""
    return "".join("\n" + m.help for m in MODIFIERS)


__all__ = ["BY_KIND", "MODIFIERS", "Modifier", "PRIOR", "SHIELD", "SHIELD_PARAMS", "modifiers_help", "shield_params"]
