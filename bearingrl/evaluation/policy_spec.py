"""Policy specs: ``"random"``, ``"greedy"``, ``"greedy:K=4"``, ``"greedy:K=16:seed=3"`` or a
checkpoint path, or ``"pretrained:<name>"`` (a policy shipped in ``bearingrl/data/policies``),
turned into what the evaluator runs.

A planner spec is ``name[:key=value[:key=value...]]`` (values parsed as YAML). Anything that is
an existing path, contains a ``/`` or ends in ``.pt``, ``.pth`` or ``.ckpt`` is a checkpoint,
loaded with ``bearingrl.training.policy_io.load_policy``.
Any spec followed by ``+shield`` runs under the safety shield; an ``mcts`` spec followed by
``+prior:<learned spec>`` ranks its root's actions by that learned policy (the modifiers' table:
``evaluation/spec_modifiers.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bearingrl.config import EnvConfig
from bearingrl.evaluation.spec_modifiers import BY_KIND, MODIFIERS, PRIOR
from bearingrl.yamlio import load_yaml

CHECKPOINT_SUFFIXES = (".pt", ".pth", ".ckpt")
PRETRAINED_PREFIX = "pretrained:"  # "pretrained:NAME" = bearingrl/data/policies/NAME.pt
# Fields of the policy's own training config that define its interface (what it observes and
# how it acts), taken over when a checkpoint is evaluated; everything else is the eval world.
INTERFACE_FIELDS = ("action_space", "n_headings", "obs_bins")


class PolicyError(RuntimeError):
    """A policy failed: it raised, returned no or an invalid action, or could not be loaded."""

    def __init__(self, label: str, message: str):
        super().__init__(f"policy {label!r}: {message}")
        self.label = label


@dataclass(frozen=True)
class PolicySpec:
    """A parsed spec: ``kind`` is ``"planner"``, ``"checkpoint"``, ``"shielded"`` or ``"guided"``."""

    text: str
    kind: str
    name: str
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return self.text

    @property
    def slug(self) -> str:
        """A file-name-safe version of the label."""
        keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in self.text)
        return keep.strip("_.") or "policy"


def spec_kinds() -> str:
    """What a policy spec may be, with the names available here (for error messages)."""
    from bearingrl.policies import PLANNERS
    from bearingrl.training.policy_io import pretrained_names

    shipped = ", ".join(f"pretrained:{n}" for n in pretrained_names()) or "none shipped"
    return (
        f"a policy spec is a planner ({', '.join(PLANNERS)}; parameters as name:key=value), "
        f"a shipped policy ({shipped}), or a checkpoint path (a ckpt_*.pt file, a run directory "
        f"or an exported policy file, ending in {', '.join(CHECKPOINT_SUFFIXES)})"
    )


def _is_checkpoint(text: str) -> bool:
    """A path, unless it starts as a planner with parameters (``pvnet:file=runs/x/net.pt``)."""
    head, sep, _ = text.partition(":")
    if sep:
        from bearingrl.policies import PLANNERS

        if head.strip() in PLANNERS:
            return False
    return "/" in text or text.endswith(CHECKPOINT_SUFFIXES) or Path(text).exists()


def parse_policy_spec(text: str) -> PolicySpec:
    """Parse one spec (see the module docstring); ``ValueError`` on malformed parameters."""
    text = text.strip()
    if not text:
        raise ValueError("empty policy spec")
    for modifier in MODIFIERS:  # "<spec>+shield[:key=value...]", "<mcts spec>+prior:<learned spec>"
        if (found := modifier.split(text)) is not None:
            inner, params = found
            parse_policy_spec(inner)
            if modifier is PRIOR and parse_policy_spec(params["prior"]).kind != "checkpoint":
                raise ValueError(f"policy spec {text!r}: the prior must be a learned policy, got {params['prior']!r}")
            return PolicySpec(text=text, kind=modifier.kind, name=inner, params=params)
    if text.startswith(PRETRAINED_PREFIX):  # a policy shipped with the package
        from bearingrl.training.policy_io import pretrained_path

        try:
            path = pretrained_path(text[len(PRETRAINED_PREFIX) :])
        except ValueError as err:
            raise ValueError(f"{err}; {spec_kinds()}") from None
        return PolicySpec(text=text, kind="checkpoint", name=str(path))
    if _is_checkpoint(text):
        return PolicySpec(text=text, kind="checkpoint", name=text)
    name, *items = text.split(":")
    params: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"policy spec {text!r}: parameter {item!r} must look like key=value")
        key, raw = item.split("=", 1)
        try:
            value = load_yaml(raw)
        except Exception:  # yaml's own errors: an unclosed bracket, a stray quote
            raise ValueError(f"policy spec {text!r}: parameter {key.strip()}={raw!r} is not a value") from None
        flat = isinstance(value, list) and all(isinstance(v, (int, float, str, bool)) for v in value)
        if isinstance(value, dict) or (isinstance(value, list) and not flat):
            raise ValueError(
                f"policy spec {text!r}: parameter {key.strip()} must be a number, a word or a list of numbers "
                f"or words, got {raw!r}"
            )
        params[key.strip()] = value
    return PolicySpec(text=text, kind="planner", name=name.strip(), params=params)


def parse_policy_list(text: str) -> list[PolicySpec]:
    """``"random,greedy,greedy:K=16"`` -> specs (labels must be unique)."""
    specs = [parse_policy_spec(part) for part in text.split(",") if part.strip()]
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"policy labels must be unique, got {labels}")
    if not specs:
        raise ValueError("no policy given")
    return specs


@dataclass
class PreparedPolicy:
    """What the evaluator needs to run a policy.

    ``make_module(seed)`` builds a fresh module (planners get their own seeded generator);
    ``make_transform()`` a fresh transform to put over the base env (or ``None``);
    ``env_config`` the evaluation world adapted to the policy's interface;
    ``needs_state`` whether the env must emit the privileged ``("state", ...)`` keys;
    ``fingerprint`` identifies the policy for the chunk cache (``evaluation.chunks``: the
    planner and its parameters, or a hash of the checkpoint's bytes; empty for a module handed
    over in Python, which is then never cached); ``privileged`` whether it reads the true
    target (a reference, not a baseline).
    """

    label: str
    slug: str
    make_module: Callable[[int], Any]
    env_config: EnvConfig
    needs_state: bool = False
    make_transform: Callable[[], Any] | None = None
    description: str = ""
    fingerprint: str = ""
    privileged: bool = False
    outside_training: str = ""  # a learned policy evaluated outside its training world: how


# World fields a learned policy's training and evaluation worlds are compared on.
WORLD_FIELDS = (
    "sensor",
    "sigma_deg",
    "p_correct",
    "target_speed_mps",
    "seeker_speed_mps",
    "domain_size_m",
    "safe_distance_m",
    "dt_s",
    "horizon",
    "n_particles",
)


def outside_training(trained, world) -> str:
    """How the evaluation ``world`` (``EnvConfig``) differs from the ``trained`` one, counting
    the training's randomized ranges and sensor mix as covered; ``""`` when it does not."""
    ranges = dict(trained.randomize or {})
    mixed = ranges.get("front_back_prob", [0.0, 0.0])[1] > 0.0
    diffs = []
    for name in WORLD_FIELDS:
        want, got = getattr(trained, name), getattr(world, name)
        if want == got:
            continue
        if name == "sensor" and mixed:
            continue
        if name in ranges and ranges[name][0] <= got <= ranges[name][1]:
            continue
        if name == "p_correct" and world.sensor != "front_back" and trained.sensor != "front_back" and not mixed:
            continue  # the bearing sensor does not read it
        if name == "sigma_deg" and world.sensor == "front_back":
            continue
        covered = (
            f" (trained on {ranges[name][0]:g}-{ranges[name][1]:g})" if name in ranges else f" (trained on {want})"
        )
        diffs.append(f"{name}={got}{covered}")
    return ", ".join(diffs)


def _load_checkpoint(spec: PolicySpec):
    try:
        from bearingrl.training.policy_io import load_policy
    except ImportError as err:
        raise PolicyError(
            spec.label,
            "evaluating a checkpoint needs bearingrl.training.policy_io.load_policy, "
            f"which could not be imported ({err})",
        ) from err
    if not Path(spec.name).exists():
        raise PolicyError(spec.label, f"no such file or directory; {spec_kinds()}")
    try:
        return load_policy(spec.name)
    except Exception as err:  # a broken checkpoint
        raise PolicyError(spec.label, f"could not load the checkpoint: {type(err).__name__}: {err}") from err


def prepare_policy(policy: str | PolicySpec | Any, env_config: EnvConfig) -> PreparedPolicy:
    """Resolve a spec string, a ``PolicySpec``, or a ready TensorDict module (used as is; a
    ``PreparedPolicy`` is returned unchanged, so a caller may prepare every policy first). A
    planner or module needs the state keys if one of its ``in_keys`` is ``("state", ...)``
    (``bearingrl.envs.reads_state``)."""
    from bearingrl.envs.radiolocation import reads_state

    if isinstance(policy, str):
        policy = parse_policy_spec(policy)
    if isinstance(policy, PreparedPolicy):
        return policy
    if not isinstance(policy, PolicySpec):
        module = policy
        label = type(module).__name__
        return PreparedPolicy(
            label=label,
            slug=label,
            make_module=lambda seed: module,
            env_config=env_config,
            needs_state=reads_state(module),
            description=repr(module),
        )
    if policy.kind in BY_KIND:  # a modifier over an inner spec (evaluation.spec_modifiers)
        try:
            return BY_KIND[policy.kind].prepare(policy, env_config, prepare_policy)
        except ValueError as err:
            raise PolicyError(policy.label, str(err)) from None
    if policy.kind == "planner":
        from bearingrl.policies import PLANNERS, make_planner

        if policy.name not in PLANNERS:
            raise PolicyError(policy.label, f"unknown policy {policy.name!r}: {spec_kinds()}")

        params = dict(policy.params)
        seed_offset = params.pop("seed", 0)
        if isinstance(seed_offset, bool) or not isinstance(seed_offset, int) or seed_offset < 0:
            raise PolicyError(policy.label, f"seed must be an integer >= 0, got {seed_offset!r}")
        try:
            first = make_planner(policy.name, env_config, seed_offset, **params)  # bad names or params fail here
        except ValueError as err:
            raise PolicyError(policy.label, str(err)) from None

        def make_module(seed: int, _name=policy.name, _params=params, _offset=seed_offset):
            return make_planner(_name, env_config, seed + _offset, **_params)

        return PreparedPolicy(
            label=policy.label,
            slug=policy.slug,
            make_module=make_module,
            env_config=env_config,
            needs_state=reads_state(first),
            description=repr(first),
            fingerprint=f"planner {policy.name} {sorted(params.items())} seed+{seed_offset} {first!r}",
            privileged=bool(getattr(first, "privileged", False)),
        )
    loaded = _load_checkpoint(policy)
    own = getattr(loaded, "env_config", None)
    config = env_config
    if own is not None:
        if own.n_emitters != env_config.n_emitters:  # the network's inputs are sized by K
            raise PolicyError(
                policy.label,
                f"it was trained with n_emitters={own.n_emitters}, the world has n_emitters={env_config.n_emitters}",
            )
        config = replace(env_config, **{k: getattr(own, k) for k in INTERFACE_FIELDS})
        config.validate()
    name = getattr(loaded, "name", None) or Path(policy.name).stem
    from bearingrl.evaluation.chunks import file_digest

    return PreparedPolicy(
        label=policy.label,
        slug=policy.slug,
        make_module=lambda seed: loaded.policy,
        env_config=config,
        needs_state=bool(getattr(loaded, "needs_state", False)),  # trained with the shield: evaluated with it
        make_transform=lambda: loaded.make_transform(backend=config.backend),
        description=f"checkpoint {name}" + (" (trained shield on)" if getattr(loaded, "needs_state", False) else ""),
        fingerprint=f"checkpoint {file_digest(policy.name)}",
        outside_training="" if own is None else outside_training(own, config),
    )


__all__ = [
    "INTERFACE_FIELDS",
    "PolicyError",
    "PolicySpec",
    "PreparedPolicy",
    "parse_policy_list",
    "parse_policy_spec",
    "prepare_policy",
    "spec_kinds",
]
