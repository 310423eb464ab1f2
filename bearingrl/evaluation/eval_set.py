"""The fixed evaluation set: a scenario (``EnvConfig``), a seed, and how episodes are batched.

``load_eval_set("v1")`` reads ``bearingrl/data/eval_set_v1.yaml`` (a name) or any YAML path.
``chunk_seeds(seed, episodes, chunk_size)`` derives one seed per batched env with numpy's
``SeedSequence``, so chunks never share a stream and nearby base seeds do not overlap.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bearingrl.config import EnvConfig, from_dict, to_dict
from bearingrl.stats.metrics import check_lost_track_m
from bearingrl.yamlio import load_yaml

ROLES = ("", "test", "validation")


@dataclass
class EvalSet:
    """A versioned evaluation set (see ``bearingrl/data/eval_set_v1.yaml`` and, for suite v2,
    ``eval_set_v2_default.yaml``)."""

    name: str = "v1"
    description: str = ""
    seed: int = 20240601
    episodes: int = 100
    chunk_size: int = 50
    burn_in_steps: int = 20
    confidence_threshold: float = 0.5
    # the error (m) above which an episode's last 10 steps count as a lost track; null: the
    # world's safe distance d (v1's sets); suite v2 declares each world's by
    # ``metrics.lost_track_rule`` (four times greedy's validation median)
    lost_track_m: float | None = None
    # "test" (score a frozen policy once), "validation" (make choices on it) or "" (v1's sets)
    role: str = ""
    # True: each chunk's policy is built afresh with the chunk's seed, so chunks are
    # independent (resumable, order-free); False (v1): one policy runs through every chunk.
    chunk_policy_seeds: bool = False
    env: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        for name in ("seed", "episodes", "chunk_size", "burn_in_steps"):
            v = getattr(self, name)
            low = 0 if name in ("seed", "burn_in_steps") else 1
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise ValueError(f"EvalSet.{name} must be an integer >= {low}, got {v!r}")
        c = self.confidence_threshold
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 < float(c) <= 1.0:
            raise ValueError(f"EvalSet.confidence_threshold must be in (0, 1], got {self.confidence_threshold!r}")
        check_lost_track_m("EvalSet.lost_track_m", self.lost_track_m)
        if self.role not in ROLES:
            raise ValueError(f"EvalSet.role must be one of {list(ROLES)}, got {self.role!r}")
        if not isinstance(self.chunk_policy_seeds, bool):
            raise ValueError(f"EvalSet.chunk_policy_seeds must be true or false, got {self.chunk_policy_seeds!r}")

    def with_overrides(self, **changes: Any) -> EvalSet:
        """A copy with some fields replaced (``None`` values are ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["env"] = to_dict(self.env)
        return out


# suite v2's set-name prefixes before the world ("v2val_front_back" -> "front_back"); whether a set
# is a test set is its role's business (``is_test_set``), not its name's
V2_PREFIXES = ("v2", "v2b", "v2c", "v2val")


def is_test_set(set_name: str | Path) -> bool:
    """Whether ``set_name`` (a packaged set's name or a YAML path) is a test set, whose scores may
    be quoted: its own ``role`` field says so, never its name (validation sets are for choosing
    only; a name no set has is not a test set)."""
    try:
        return load_eval_set(set_name).role == "test"
    except (ValueError, OSError):
        return False


def world_name(set_name: str) -> str:
    """The world an evaluation set's name stands for: ``"v2_front_back"``, ``"v2val_front_back"``,
    ``"v2b_front_back"`` and ``"v2c_front_back"`` (a second and a third test set) ->
    ``"front_back"``; other names (v1's sets) are their own world."""
    prefix, sep, rest = set_name.partition("_")
    return rest if sep and prefix in V2_PREFIXES else set_name


def chunk_seeds(seed: int, episodes: int, chunk_size: int) -> list[tuple[int, int]]:
    """``[(env_seed, n_episodes), ...]``: the batched envs that make up ``episodes`` episodes."""
    n_chunks = -(-episodes // chunk_size)
    children = np.random.SeedSequence(seed).spawn(n_chunks)
    sizes = [min(chunk_size, episodes - c * chunk_size) for c in range(n_chunks)]
    return [(int(child.generate_state(1, dtype=np.uint32)[0]), size) for child, size in zip(children, sizes)]


def eval_set_path(name_or_path: str | Path) -> Path:
    """The YAML file of a packaged eval set name (``"v1"``) or a path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    packaged = resources.files("bearingrl") / "data" / f"eval_set_{name_or_path}.yaml"
    if not packaged.is_file():
        available = sorted(
            p.name for p in (resources.files("bearingrl") / "data").iterdir() if p.name.startswith("eval_set_")
        )
        raise ValueError(
            f"unknown evaluation set {str(name_or_path)!r}; packaged sets: {available}, or give a YAML path"
        )
    return Path(str(packaged))


def load_eval_set(name_or_path: str | Path = "v1", env_overrides: dict[str, Any] | None = None) -> EvalSet:
    """Load an eval set; ``env_overrides`` (``EnvConfig`` fields) change its scenario."""
    path = eval_set_path(name_or_path)
    try:
        data = load_yaml(path.read_text(encoding="utf-8")) or {}
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (an evaluation set is YAML)") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        why = str(getattr(err, "problem", None) or err).splitlines()[0]
        raise ValueError(f"{path}: not valid YAML{where} ({why})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: the top level must be a mapping")
    env = data.pop("env", None)
    if env is not None and not isinstance(env, dict):
        raise ValueError(f"{path}: env must be a mapping of EnvConfig fields, got {env!r}")
    env = dict(env or {})
    env.update(env_overrides or {})
    valid = [f.name for f in dataclasses.fields(EvalSet) if f.name != "env"]
    unknown = sorted(set(data) - set(valid))
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; valid keys: {valid + ['env']}")
    return EvalSet(**data, env=from_dict(EnvConfig, env, "EvalSet.env"))


__all__ = ["ROLES", "EvalSet", "chunk_seeds", "eval_set_path", "is_test_set", "load_eval_set", "world_name"]
