"""Shielded policy specs: ``<spec>+shield`` or ``<spec>+shield:threshold=0.05:d=15``.

Any policy spec (a planner, ``pretrained:<name>``, a checkpoint path) followed by ``+shield``
runs under ``bearingrl.envs.SafetyShield`` (put over the policy's own transform; the env emits
the particles the shield reads). Shield parameters: ``threshold`` (largest predicted collision
mass, default 0.05) and ``d`` (the safe distance in metres, default the world's).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from bearingrl.yamlio import load_yaml

SHIELD_MARK = "+shield"
SHIELD_PARAMS = {"threshold": "threshold", "d": "safe_distance_m"}


def split_shield(text: str) -> tuple[str, dict[str, Any]] | None:
    """``"greedy:K=4+shield:threshold=0.1"`` -> ``("greedy:K=4", {"threshold": 0.1})``;
    ``None`` for a spec without ``+shield``. ``ValueError`` on unknown shield parameters."""
    if SHIELD_MARK not in text:
        return None
    inner, _, tail = text.rpartition(SHIELD_MARK)
    if not inner.strip():
        raise ValueError(f"policy spec {text!r}: '+shield' needs a policy before it")
    return inner.strip(), shield_params(tail.split(":"), f"policy spec {text!r}: shield parameter")


def shield_params(items, where: str = "shield parameter") -> dict[str, Any]:
    """``["threshold=0.1", "d=18"]`` -> ``{"threshold": 0.1, "safe_distance_m": 18}`` (the keys of
    ``SHIELD_PARAMS`` to ``SafetyShield`` / ``ShieldConfig`` fields; blank items skipped);
    ``ValueError`` starting with ``where`` on an item that is not ``key=value`` with a known key."""
    params: dict[str, Any] = {}
    for item in (x.strip() for x in items if x.strip()):
        key, sep, raw = item.partition("=")
        if not sep or key.strip() not in SHIELD_PARAMS:
            raise ValueError(f"{where} {item!r} must be key=value with key in {list(SHIELD_PARAMS)}")
        params[SHIELD_PARAMS[key.strip()]] = load_yaml(raw)
    return params


def shield_help() -> str:
    """The ``+shield`` suffix for ``--help`` texts."""
    return (
        "\nany spec + shield: <spec>+shield[:threshold=0.05][:d=<safe distance m>]"
        " (e.g. pretrained:sac_entropy_shield_avg5+shield:threshold=0.01)"
    )


def prepare_shielded(spec, inner):
    """``inner`` (the ``PreparedPolicy`` of ``spec.name``) with the shield on top (``spec.kind ==
    "shielded"``, ``spec.params`` the shield's keyword arguments); ``ValueError`` on bad shield values."""
    from bearingrl.envs.shield import SafetyShield

    SafetyShield(inner.env_config, **spec.params)  # fail early on bad values
    inner_transform = inner.make_transform

    def make_transform(_config=inner.env_config, _params=spec.params):
        shield = SafetyShield(_config, **_params)
        if inner_transform is None:
            return shield
        from torchrl.envs import Compose

        # one flat Compose: a transform that reads the env below it (``transform.parent``, as the
        # sensor features do) cannot find it from inside a nested Compose that comes first
        inner = inner_transform()
        parts = list(inner.transforms) if isinstance(inner, Compose) else [inner]
        return Compose(*parts, shield)

    return replace(
        inner,
        label=spec.label,
        slug=spec.slug,
        needs_state=True,
        make_transform=make_transform,
        description=f"{inner.description} + {SafetyShield(inner.env_config, **spec.params)!r}",
        fingerprint=f"{inner.fingerprint} + shield {sorted(spec.params.items())}" if inner.fingerprint else "",
    )


__all__ = ["SHIELD_MARK", "SHIELD_PARAMS", "prepare_shielded", "shield_help", "shield_params", "split_shield"]
