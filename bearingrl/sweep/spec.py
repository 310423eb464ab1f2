"""Sweep files: what to vary, how to evaluate, how to run; expanded into named trials.

A sweep file (YAML, see ``docs/sweeps.md``)::

    name: dqn_collision            # the sweep's folder: <out>/<name>/
    algorithm: dqn
    config: dqn                    # base training config: a shipped name or a path (relative to this file);
                                   # null = the algorithm's shipped config
    overrides: []                  # key=value applied to every trial
    search: grid                   # grid | random
    num_samples: 1                 # random: settings drawn (search_seed makes the draw reproducible)
    seeds: [0, 1, 2]               # every setting runs with every seed (bearingrl sweep --seeds changes them)
    space:                         # any dotted key of the training config (may be empty with seeds)
      env.lambda_collision: [1.0, 5.0, 10.0]   # a list: every value (crossed with the other lists)
      algo.lr: {loguniform: [1.0e-4, 1.0e-3]}  # random search only: uniform | loguniform | randint | choice
      "task.reward_params.l3, task.reward_loc": [[5.0, 6.42], [10.0, 11.32]]  # keys that change together
    evaluation: {set: v1}          # the fixed evaluation set of the final evaluation
    max_failures: 2                # retries of a crashing trial
    cpus_per_trial: 1
    asha: null                     # early stopping for hyper-parameter searches (never seed-only sweeps)

A *setting* is one assignment of every swept key except ``seed``; a *trial* is a setting with one
seed. Settings are drawn here (not by the tuner) so that every seed of a setting trains with the
same values, which the across-seed confidence intervals of the report need. Each trial's full
training config is validated with the training code before any trial starts.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bearingrl.validation import is_int, is_number
from bearingrl.yamlio import load_yaml

SEARCHES = ("grid", "random")
DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")
SEED_KEY = "seed"
TOP_KEYS = (
    "name",
    "algorithm",
    "config",
    "overrides",
    "search",
    "num_samples",
    "search_seed",
    "seeds",
    "space",
    "evaluation",
    "max_failures",
    "cpus_per_trial",
    "asha",
)
EVALUATION_KEYS = ("set", "episodes", "seed", "chunk_size", "burn_in_steps", "env", "average")
ASHA_KEYS = ("metric", "mode", "grace_period_frames", "reduction_factor")


class SweepError(ValueError):
    """A sweep file that cannot run; the message is one line naming the offending key."""


@dataclass
class Evaluation:
    """The fixed evaluation set every trial's final policy is scored on (as ``bearingrl compare``)."""

    set: str = "v1"  # a packaged set name or a YAML path
    episodes: int | None = None  # None = the set's own
    seed: int | None = None
    chunk_size: int | None = None
    burn_in_steps: int | None = None
    env: dict[str, Any] = field(default_factory=dict)  # EnvConfig fields changed in the set's scenario
    # K > 1: score the mean of the weights of each trial's last K checkpoints (``bearingrl export
    # --average K``) instead of its final checkpoint alone
    average: int = 1


@dataclass
class Asha:
    """ASHA early stopping on the in-training evaluation (``eval/...`` metrics, step = frames)."""

    metric: str = "eval/return_raw"
    mode: str = "max"
    grace_period_frames: int = 20_000
    reduction_factor: int = 2


@dataclass
class Setting:
    """One assignment of the swept keys other than ``seed``."""

    index: int
    values: dict[str, Any]

    @property
    def id(self) -> str:
        return f"s{self.index:02d}"

    def label(self, default: str) -> str:
        return ", ".join(f"{k}={format_value(v)}" for k, v in self.values.items()) or default


@dataclass
class Trial:
    """A setting trained with one seed: its name is its folder under ``trials/``."""

    setting: Setting
    seed: int | None  # None = the base config's seed (the sweep does not vary it)
    overrides: list[str]

    @property
    def name(self) -> str:
        return self.setting.id if self.seed is None else f"{self.setting.id}-seed{self.seed}"


@dataclass
class SweepSpec:
    name: str
    algorithm: str
    config: str | None  # absolute path of the base training config, or None
    overrides: list[str]
    search: str
    num_samples: int
    search_seed: int
    seeds: list[int] | None  # None = the base config's seed (the sweep does not vary it)
    space: dict[str, Any]
    evaluation: Evaluation
    max_failures: int
    cpus_per_trial: float
    asha: Asha | None
    source: str = ""  # the sweep file

    @property
    def swept_keys(self) -> list[str]:
        """The entries of ``space`` (an entry may name several keys)."""
        return list(self.space)

    @property
    def config_keys(self) -> list[str]:
        """Every training-config key the sweep varies, ``seed`` excluded."""
        return [key for entry in self.swept_keys for key in split_keys(entry)]

    def settings(self) -> list[Setting]:
        """Grid: the product of the lists. Random: ``num_samples`` draws of the distributions,
        each crossed with the lists (``search_seed`` fixes the draws)."""
        keys = self.swept_keys
        grid_keys = [k for k in keys if isinstance(self.space[k], list)]
        drawn_keys = [k for k in keys if k not in grid_keys]
        combos = list(itertools.product(*(self.space[k] for k in grid_keys)))
        rng = np.random.default_rng(self.search_seed)
        samples = self.num_samples if self.search == "random" else 1
        out = []
        for _ in range(samples):
            drawn = {k: draw(self.space[k], rng) for k in drawn_keys}
            for combo in combos:
                values = {**dict(zip(grid_keys, combo)), **drawn}
                flat: dict[str, Any] = {}
                for entry in keys:
                    names = split_keys(entry)
                    flat.update(zip(names, values[entry]) if len(names) > 1 else {entry: values[entry]})
                out.append(Setting(len(out), flat))
        return out

    def trials(self) -> list[Trial]:
        out = []
        for setting in self.settings():
            for seed in self.seeds or [None]:
                values = dict(setting.values)
                if seed is not None:
                    values[SEED_KEY] = seed
                out.append(Trial(setting, seed, [*self.overrides, *(override(k, v) for k, v in values.items())]))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The resolved sweep (what a resumed sweep must match)."""
        return {
            "name": self.name,
            "algorithm": self.algorithm,
            "config": self.config,
            "overrides": list(self.overrides),
            "search": self.search,
            "num_samples": self.num_samples,
            "search_seed": self.search_seed,
            "seeds": None if self.seeds is None else list(self.seeds),
            "space": self.space,
            "evaluation": dict(vars(self.evaluation)),
            "max_failures": self.max_failures,
            "cpus_per_trial": self.cpus_per_trial,
            "asha": None if self.asha is None else dict(vars(self.asha)),
        }


def split_keys(entry: str) -> list[str]:
    """``"a.b, c.d"`` (keys that change together) -> ``["a.b", "c.d"]``; ``"a.b"`` -> ``["a.b"]``."""
    return [k.strip() for k in entry.split(",")]


def format_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def override(key: str, value: Any) -> str:
    """``key=value`` with the value in YAML flow style (JSON), as the training CLI parses it."""
    return f"{key}={json.dumps(value)}"


def draw(dist: dict[str, Any], rng: np.random.Generator) -> Any:
    ((kind, args),) = dist.items()
    if kind == "choice":
        return args[int(rng.integers(len(args)))]
    low, high = args
    if kind == "uniform":
        return float(rng.uniform(low, high))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(low), math.log(high))))
    return int(rng.integers(low, high))  # randint: high excluded


def _fail(where: str, message: str) -> None:
    raise SweepError(f"{where}: {message}")


def _check_distribution(where: str, dist: Any, search: str) -> None:
    if not isinstance(dist, dict) or len(dist) != 1:
        _fail(where, f"must be a list of values or one of {{{' | '.join(DISTRIBUTIONS)}: ...}}, got {dist!r}")
    if search != "random":
        _fail(where, "a distribution needs search: random (grid search takes lists)")
    ((kind, args),) = dist.items()
    if kind not in DISTRIBUTIONS:
        _fail(where, f"unknown distribution {kind!r}; allowed: {list(DISTRIBUTIONS)}")
    if kind == "choice":
        if not isinstance(args, list) or not args:
            _fail(where, f"choice needs a non-empty list, got {args!r}")
        return
    ok = isinstance(args, list) and len(args) == 2 and all(is_number(a) for a in args)  # finite, not bool
    if not ok or not args[0] < args[1]:
        _fail(where, f"{kind} needs [low, high] with low < high, got {args!r}")
    if kind == "loguniform" and args[0] <= 0:
        _fail(where, f"loguniform needs low > 0, got {args!r}")
    if kind == "randint" and not all(is_int(a) for a in args):
        _fail(where, f"randint needs integer bounds, got {args!r}")


def _int_field(where: str, value: Any, low: int) -> int:
    if not is_int(value) or value < low:
        _fail(where, f"must be an integer >= {low}, got {value!r}")
    return value


def parse_sweep(data: Any, source: str = "<sweep>", base_dir: Path | None = None) -> SweepSpec:
    """Check a sweep mapping (unknown keys, types, the search space) -> ``SweepSpec``.

    The training configs of the trials are checked separately (``validate_trials``)."""
    where = f"sweep file {source}"
    if not isinstance(data, dict):
        _fail(where, "the top level must be a mapping")
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        _fail(where, f"unknown key {unknown[0]!r}; valid keys: {list(TOP_KEYS)}")
    for key in ("name", "algorithm"):
        if key not in data:
            _fail(where, f"missing key {key!r}")
    name = data["name"]
    if not _is_name(name):
        _fail(f"{where}: name", f"must be a folder name without '/', got {name!r}")
    config = data.get("config")
    if config is not None:
        from bearingrl.training.config import resolve_config

        path = Path(config)
        if not path.is_absolute() and base_dir is not None and (base_dir / path).is_file():
            path = base_dir / path
        try:
            path = resolve_config(path if path.is_file() else config, str(data["algorithm"]))
        except FileNotFoundError as err:
            _fail(f"{where}: config", str(err))
        config = str(path.resolve())
    overrides = data.get("overrides") or []
    if not isinstance(overrides, list) or not all(isinstance(o, str) and "=" in o for o in overrides):
        _fail(f"{where}: overrides", f"must be a list of 'key=value' strings, got {overrides!r}")
    search = data.get("search", "grid")
    if search not in SEARCHES:
        _fail(f"{where}: search", f"must be one of {list(SEARCHES)}, got {search!r}")
    num_samples = _int_field(f"{where}: num_samples", data.get("num_samples", 1), 1)
    if search == "grid" and num_samples != 1:
        _fail(f"{where}: num_samples", "applies to search: random only")
    search_seed = _int_field(f"{where}: search_seed", data.get("search_seed", 0), 0)
    space = data.get("space") or {}
    if not isinstance(space, dict):
        _fail(f"{where}: space", f"must be a mapping of dotted keys to values, got {space!r}")
    if SEED_KEY in space:
        _fail(f"{where}: space key 'seed'", "seeds are a field of their own: write seeds: [0, 1, 2] beside space")
    seeds = data.get("seeds")
    if seeds is not None:
        ok = isinstance(seeds, list) and seeds and all(is_int(s) and s >= 0 for s in seeds)
        if not ok or len(set(seeds)) != len(seeds):
            _fail(f"{where}: seeds", f"must be a list of distinct integers >= 0, got {seeds!r}")
    if not space and seeds is None:
        _fail(f"{where}: space", "the sweep varies nothing; give seeds, or at least one dotted key with values")
    for key, values in space.items():
        at = f"{where}: space key {key!r}"
        names = split_keys(str(key))
        if not all(names) or (len(names) > 1 and SEED_KEY in names):
            _fail(at, "must be a dotted config key, or several separated by commas (not 'seed')")
        if len(names) > 1:
            ok = isinstance(values, list) and all(isinstance(v, list) and len(v) == len(names) for v in values)
            if not ok:
                _fail(at, f"keys that change together take a list of [{', '.join(names)}] lists, got {values!r}")
        if isinstance(values, list):
            if not values:
                _fail(at, "the list of values is empty")
            if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
                _fail(at, f"repeats a value: {values!r}")
        else:
            _check_distribution(at, values, search)
    evaluation = _parse_section(f"{where}: evaluation", data.get("evaluation") or {}, Evaluation, EVALUATION_KEYS)
    _int_field(f"{where}: evaluation.average", evaluation.average, 1)
    max_failures = _int_field(f"{where}: max_failures", data.get("max_failures", 2), 0)
    cpus = data.get("cpus_per_trial", 1)
    if not is_number(cpus) or not cpus > 0:
        _fail(f"{where}: cpus_per_trial", f"must be a finite number > 0, got {cpus!r}")
    asha = data.get("asha")
    if asha is not None:
        asha = _parse_section(f"{where}: asha", asha, Asha, ASHA_KEYS)
        if not space:
            _fail(f"{where}: asha", "early stopping is for hyper-parameter searches; this sweep varies only 'seed'")
        if asha.mode not in ("min", "max"):
            _fail(f"{where}: asha.mode", f"must be 'min' or 'max', got {asha.mode!r}")
        if not asha.metric.startswith("eval/"):
            _fail(f"{where}: asha.metric", f"must be an in-training evaluation metric 'eval/...', got {asha.metric!r}")
        _int_field(f"{where}: asha.grace_period_frames", asha.grace_period_frames, 1)
        _int_field(f"{where}: asha.reduction_factor", asha.reduction_factor, 2)
    return SweepSpec(
        name=name,
        algorithm=str(data["algorithm"]),
        config=config,
        overrides=list(overrides),
        search=search,
        num_samples=num_samples,
        search_seed=search_seed,
        seeds=None if seeds is None else [int(x) for x in seeds],
        space=space,
        evaluation=evaluation,
        max_failures=max_failures,
        cpus_per_trial=float(cpus),
        asha=asha,
        source=source,
    )


def _is_name(name: Any) -> bool:
    return isinstance(name, str) and bool(name) and "/" not in name and not name.startswith(".")


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` or ``"0,1,2"`` (or both: ``"0-2,7"``) -> the seeds; ``SweepError`` otherwise."""
    out: list[int] = []
    try:
        for part in str(text).split(","):
            first, _, last = part.strip().partition("-")
            out += list(range(int(first), int(last or first) + 1))
    except ValueError:
        raise SweepError(f"--seeds must look like 0-4 or 0,1,2 (integers >= 0), got {text!r}") from None
    if not out or len(set(out)) != len(out) or min(out) < 0:
        raise SweepError(f"--seeds must name distinct integers >= 0, got {text!r}")
    return out


def with_seeds(spec: SweepSpec, seeds: list[int], name: str | None = None) -> SweepSpec:
    """The sweep with other seeds, under ``name`` (default: ``<name>-seeds<list>``, so that it
    gets a folder of its own; its trials keep their names, so finished trial folders copied
    into it are not trained again)."""
    if name is None:
        contiguous = len(seeds) > 1 and seeds == list(range(seeds[0], seeds[0] + len(seeds)))
        listed = f"{seeds[0]}-{seeds[-1]}" if contiguous else "_".join(map(str, seeds))
        name = f"{spec.name}-seeds{listed}"
    if not _is_name(name):
        raise SweepError(f"--name must be a folder name without '/', got {name!r}")
    return replace(spec, seeds=list(seeds), name=name)


def _parse_section(where: str, data: Any, cls: type, keys: tuple[str, ...]):
    if not isinstance(data, dict):
        _fail(where, f"must be a mapping, got {data!r}")
    unknown = sorted(set(data) - set(keys))
    if unknown:
        _fail(where, f"unknown key {unknown[0]!r}; valid keys: {list(keys)}")
    return cls(**data)


SHIPPED_DIR = Path(__file__).resolve().parents[1] / "configs" / "sweeps"


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file (see the module docstring): a path, or the name of a sweep
    shipped in ``bearingrl/configs/sweeps`` (``"dqn_seeds"``)."""
    path = Path(path)
    if not path.is_file():
        shipped = SHIPPED_DIR / f"{path.as_posix().removesuffix('.yaml')}.yaml"
        if not shipped.is_file():
            names = sorted(p.stem for p in SHIPPED_DIR.glob("*.yaml"))
            raise SweepError(f"no such sweep file: {path} (shipped sweeps: {names})")
        path = shipped
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise SweepError(f"sweep file {path}: not a text file (a sweep file is YAML)") from None
    except yaml.YAMLError as err:
        raise SweepError(f"sweep file {path}: not valid YAML ({str(err).splitlines()[0]})") from None
    return parse_sweep(data, str(path), path.parent)


__all__ = [
    "Asha",
    "Evaluation",
    "Setting",
    "SweepError",
    "SweepSpec",
    "Trial",
    "load_sweep",
    "parse_seeds",
    "parse_sweep",
    "with_seeds",
]
