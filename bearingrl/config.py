"""Typed configuration: ``EnvConfig`` and the YAML / dotted-override machinery.

Every config is a dataclass. ``from_dict`` builds one (recursively for nested dataclasses)
and rejects unknown keys with the list of valid ones; ``validate()`` raises ``ValueError``
naming the field and its allowed range. Both happen before any tensor is allocated.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from bearingrl.compose import COMMAND_LINE, Layer, file_layers, merge, resolve
from bearingrl.files import atomic_write_text
from bearingrl.validation import check, check_choice, check_int, fail, is_number
from bearingrl.yamlio import load_yaml

T = TypeVar("T")

LAMBDA_MAX = 1e6  # |lambda_*|: the reward (a weighted sum of three terms in [0, 1]) stays far from float32's 3.4e38


# The backends of the simulator and of the greedy planner (the one list; ``bearingrl.sim`` re-exports it).
BACKENDS = ("eager", "compiled", "fused")
# What ``EnvConfig.randomize`` may draw per episode, and the range each value may take.
RANDOMIZE_RANGES = {
    "sigma_deg": (1e-3, 90.0),  # the true bearing noise
    "target_speed_mps": (0.0, 1e4),  # the true target speed (the filter's prior range follows it)
    "filter_sigma_ratio": (0.05, 20.0),  # the filter's assumed bearing noise / the true one
    # the probability that an episode uses the boolean front/back sensor (p_correct) instead of
    # the bearing sensor: drawn from [low, high], then the sensor by that probability; [p, p] is a
    # fixed share p of the episodes
    "front_back_prob": (0.0, 1.0),
}


@dataclass(frozen=True)
class SensorParameter:
    """One key of ``EnvConfig.sensor_params``: its default, what it may be (for the error) and
    the check."""

    default: Any
    allowed: str
    ok: Callable[[Any], bool]


def _in(low: float, high: float) -> SensorParameter:
    return SensorParameter(None, f"a number in [{low:g}, {high:g}]", lambda v: is_number(v) and low <= v <= high)


def _pattern(default: str | None) -> SensorParameter:
    return SensorParameter(
        default, "a shipped antenna pattern's name or a CSV file's path", lambda v: isinstance(v, str) and v != ""
    )


def _param(default: Any, spec: SensorParameter) -> SensorParameter:
    return dataclasses.replace(spec, default=default)


def _optional(spec: SensorParameter) -> SensorParameter:
    return SensorParameter(None, f"null or {spec.allowed}", lambda v: v is None or spec.ok(v))


# The sensors ``EnvConfig.sensor`` names and the ``sensor_params`` keys each takes (docs/model.md,
# section 3). The bearing and front/back sensors read the flat fields (``sigma_deg``, ...). Each
# sensor is a class of ``bearingrl.sim.sensors.SENSORS``; ``register_sensor`` there adds a new one
# to both tables. A ``filter_*`` key left null means the filter assumes the true value.
_ANTENNA = {
    "pattern": _pattern("endfire2"),  # the directional antenna's gain against relative angle
    "filter_pattern": _optional(_pattern(None)),  # the filter's (a mismatched table is a world to study)
    "omni_gain_dbi": _param(0.0, _in(-30.0, 30.0)),  # the omnidirectional antenna's gain
}
SENSOR_PARAMETERS: dict[str, dict[str, SensorParameter]] = {
    "bearing": {},
    "front_back": {},
    "dir_omni": {  # the pseudo-bearing: directional minus omnidirectional strength (dB)
        **_ANTENNA,
        "noise_db": _param(2.0, _in(0.01, 30.0)),
        "filter_noise_db": _optional(_in(0.01, 30.0)),
    },
    "rss": {  # the directional antenna's received strength (dBm), log-distance path loss
        **_ANTENNA,
        "tx_power_dbm": _param(20.0, _in(-50.0, 60.0)),
        "ref_loss_db": _param(40.05, _in(0.0, 150.0)),  # PL(d0): free space at 2.4 GHz, 1 m
        "ref_distance_m": _param(1.0, _in(0.01, 100.0)),
        "path_loss_exponent": _param(2.0, _in(1.0, 6.0)),
        "shadowing_db": _param(4.0, _in(0.01, 30.0)),
        "filter_shadowing_db": _optional(_in(0.01, 30.0)),
        "filter_path_loss_exponent": _optional(_in(1.0, 6.0)),
    },
}


def sensor_parameters(sensor: str, params: dict[str, Any] | None) -> dict[str, Any]:
    """The ``sensor_params`` of ``sensor`` with every key's default filled in."""
    spec = SENSOR_PARAMETERS[sensor]
    return {key: (params or {}).get(key, p.default) for key, p in spec.items()}


# Fields ``to_dict`` leaves out while they hold their default (None, or the ``omit_when`` value),
# so configs, checkpoints and sweep identities written before the field existed stay what they were.
OMIT_WHEN_NONE = {"omit_when_none": True}
OMIT_WHEN_ONE = {"omit_when": 1}
OMIT_WHEN_FALSE = {"omit_when": False}
MAX_EMITTERS = 4


@dataclass
class EnvConfig:
    """Parameters of the radiolocation world, sensor, filter and reward (docs/model.md, sections 2-5;
    every field in section 8).

    Units are in the names; angles are in degrees here (radians inside the simulator).
    """

    # World
    domain_size_m: float = 200.0  # L: the domain is [0, L] x [0, L]
    dt_s: float = 1.0  # one environment step
    horizon: int = 100  # steps per episode (truncation)
    seeker_speed_mps: float = 5.0
    max_turn_deg: float | None = None  # per step; None = unlimited
    target_speed_mps: float = 1.7
    seeker_start: list[float] | None = None  # [n, e, h_deg]; None = centre, heading uniform
    target_start: list[float] | None = None  # [n, e, vn, ve]; None = uniform in [0.1L, 0.9L]^2
    # K emitters, each on its own channel (one belief each; docs/model.md, section 9)
    n_emitters: int = field(default=1, metadata=OMIT_WHEN_ONE)
    # Sensor
    sensor: str = "bearing"  # "bearing" | "front_back" | "dir_omni" | "rss" (SENSOR_PARAMETERS)
    sigma_deg: float = 5.0  # true bearing noise
    filter_sigma_deg: float | None = None  # filter's assumed noise; None = sigma_deg
    p_correct: float = 0.9  # front_back sensor: probability the boolean is right
    filter_p_correct: float | None = None  # filter's assumed p_correct; None = p_correct
    # the antenna sensors' parameters (SENSOR_PARAMETERS[sensor]: each key's default where left out)
    sensor_params: dict[str, Any] | None = field(default=None, metadata=OMIT_WHEN_NONE)
    # Particle filter
    n_particles: int = 2000
    target_speed_max_mps: float | None = None  # prior speed range; None = 1.25 * target_speed_mps
    pos_noise_m: float = 1.0  # process noise std per step on position
    vel_noise_mps: float = 0.05  # process noise std per step on velocity
    ess_fraction: float | None = None  # resample only when ESS < fraction * N; None = every step
    inject_fraction: float = 0.0  # share of particles redrawn from the prior after each update
    bins: int = 50  # m: the entropy histogram is m x m
    obs_bins: int = 25  # m_obs: the "belief" observation is m_obs x m_obs
    # Reward
    safe_distance_m: float = 15.0  # d
    lambda_entropy: float = 1.0  # l1
    lambda_tracking: float = 1.0  # l2
    lambda_collision: float = 1.0  # l3
    # Actions
    action_space: str = "discrete"  # "discrete" | "continuous"
    n_headings: int = 24  # discrete: n_headings headings + the null action
    # Implementation
    backend: str = "eager"  # "eager" (reference) | "compiled" (torch.compile; compiles once per batch shape)
    # | "fused" (numba kernel, CPU; falls back to "compiled" where it cannot run)
    # Domain randomization: {name: [low, high]} for names in RANDOMIZE_RANGES; every episode of
    # every env draws each uniformly (None: the fixed values above). docs/model.md, section 8.
    randomize: dict[str, list[float]] | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid field and its allowed range."""
        c = "EnvConfig"

        def positive(name: str, upper: float) -> None:
            v = getattr(self, name)
            check(is_number(v) and 0 < v <= upper, f"{c}.{name}", f"in (0, {upper}]", v)

        def between(name: str, low: float, high: float) -> None:
            v = getattr(self, name)
            check(is_number(v) and low <= v <= high, f"{c}.{name}", f"in [{low:g}, {high:g}]", v)

        def integer(name: str, low: int, high: int) -> None:
            check_int(f"{c}.{name}", getattr(self, name), low, high)

        def non_negative(name: str, upper: float) -> None:
            v = getattr(self, name)
            check(is_number(v) and 0 <= v <= upper, f"{c}.{name}", f"in [0, {upper}]", v)

        # The lower bounds keep every derived float32 constant finite and non-zero (bins / L,
        # 1 / (2 sigma^2) times delta^2, dt * speed); the upper ones keep the world's sums finite.
        between("domain_size_m", 1.0, 1e6)
        between("dt_s", 1e-3, 100.0)
        integer("horizon", 1, 1_000_000)
        between("seeker_speed_mps", 1e-3, 1e4)
        if self.max_turn_deg is not None:
            between("max_turn_deg", 1e-3, 180.0)
        non_negative("target_speed_mps", 1e4)
        integer("n_emitters", 1, MAX_EMITTERS)
        check_choice(f"{c}.sensor", self.sensor, tuple(SENSOR_PARAMETERS))
        self._validate_sensor_params()
        between("sigma_deg", 1e-3, 90.0)
        if self.filter_sigma_deg is not None:
            between("filter_sigma_deg", 1e-3, 90.0)
        check(is_number(self.p_correct) and 0.5 < self.p_correct < 1.0, f"{c}.p_correct", "in (0.5, 1)", self.p_correct)
        if self.filter_p_correct is not None:
            v = self.filter_p_correct
            check(is_number(v) and 0.5 < v < 1.0, f"{c}.filter_p_correct", "None or in (0.5, 1)", v)
        integer("n_particles", 1, 10_000_000)
        if self.target_speed_max_mps is not None:
            v = self.target_speed_max_mps
            ok = is_number(v) and self.target_speed_mps <= v <= 1e4
            check(ok, f"{c}.target_speed_max_mps", f"in [target_speed_mps={self.target_speed_mps}, 1e4]", v)
        non_negative("pos_noise_m", self.domain_size_m)
        non_negative("vel_noise_mps", 1e4)
        if self.ess_fraction is not None:
            positive("ess_fraction", 1.0)
        v = self.inject_fraction
        check(is_number(v) and 0 <= v < 1, f"{c}.inject_fraction", "in [0, 1)", v)
        integer("bins", 2, 1000)
        integer("obs_bins", 2, 256)
        if self.obs_bins > self.bins:
            fail(f"{c}.obs_bins", f"an integer in [2, bins={self.bins}]", self.obs_bins)
        v = self.safe_distance_m
        check(
            is_number(v) and 0 < v < self.domain_size_m,
            f"{c}.safe_distance_m",
            f"in (0, domain_size_m={self.domain_size_m})",
            v,
        )
        for name in ("lambda_entropy", "lambda_tracking", "lambda_collision"):
            between(name, -LAMBDA_MAX, LAMBDA_MAX)  # each reward term is in [0, 1]
        check_choice(f"{c}.action_space", self.action_space, ("discrete", "continuous"))
        integer("n_headings", 1, 3600)
        check_choice(f"{c}.backend", self.backend, BACKENDS)
        self._validate_starts()
        self._validate_randomize()
        if self.n_emitters > 1:
            check(self.target_start is None, f"{c}.target_start", "None with n_emitters > 1", self.target_start)
            check(self.randomize is None, f"{c}.randomize", "None with n_emitters > 1", self.randomize)

    def _validate_sensor_params(self) -> None:
        params, where = self.sensor_params, "EnvConfig.sensor_params"
        if params is None:
            return
        spec = SENSOR_PARAMETERS[self.sensor]
        if not spec:
            fail(where, f"null with sensor {self.sensor!r} (its parameters are the flat fields)", params)
        check(isinstance(params, dict), where, f"null or a mapping of {list(spec)}", params)
        unknown = sorted(set(params) - set(spec))
        if unknown:
            fail(f"{where}.{unknown[0]}", f"one of {list(spec)} (sensor {self.sensor!r})", unknown[0])
        for key, value in params.items():
            check(spec[key].ok(value), f"{where}.{key}", spec[key].allowed, value)

    def _validate_starts(self) -> None:
        size = self.domain_size_m
        for name, length in (("seeker_start", 3), ("target_start", 4)):
            v = getattr(self, name)
            if v is None:
                continue
            where = f"EnvConfig.{name}"
            ok = isinstance(v, (list, tuple)) and len(v) == length and all(is_number(x) for x in v)
            check(ok, where, f"None or a list of {length} finite numbers", v)
            check(0 <= v[0] <= size and 0 <= v[1] <= size, where, f"a position inside [0, {size}]^2", v)
            if name == "seeker_start":
                check(abs(v[2]) <= 1e6, where, "a heading h_deg in [-1e6, 1e6]", v)
            else:
                check(abs(v[2]) <= 1e4 and abs(v[3]) <= 1e4, where, "velocity components in [-1e4, 1e4] m/s", v)

    def _validate_randomize(self) -> None:
        r, where = self.randomize, "EnvConfig.randomize"
        if r is None:
            return
        allowed = f"null or a mapping of {list(RANDOMIZE_RANGES)} to [low, high]"
        check(isinstance(r, dict) and len(r) > 0 and set(r) <= set(RANDOMIZE_RANGES), where, allowed, r)
        for name, value in r.items():
            lo, hi = RANDOMIZE_RANGES[name]
            ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(is_number(x) for x in value)
            ok = ok and lo <= value[0] <= value[1] <= hi
            check(ok, f"{where}.{name}", f"[low, high] with {lo:g} <= low <= high <= {hi:g}", value)
        if self.sensor != "bearing" and {"sigma_deg", "filter_sigma_ratio", "front_back_prob"} & set(r):
            fail(f"{where}", "no bearing-noise or sensor-mix key with sensor 'front_back'", r)
        ok = self.backend == "eager"
        check(
            ok, "EnvConfig.backend", "'eager' with randomize (the other backends run one world per batch)", self.backend
        )
        if "filter_sigma_ratio" in r:
            check(
                self.filter_sigma_deg is None,
                "EnvConfig.filter_sigma_deg",
                "None with randomize.filter_sigma_ratio",
                self.filter_sigma_deg,
            )
            sigma_high = r.get("sigma_deg", [self.sigma_deg] * 2)[1]
            high = sigma_high * r["filter_sigma_ratio"][1]
            check(
                high <= 90.0,
                f"{where}.filter_sigma_ratio",
                f"at most {90.0 / sigma_high:g} (the filter's noise <= 90 deg)",
                r["filter_sigma_ratio"],
            )
        if "target_speed_mps" in r:
            check(
                self.target_start is None,
                "EnvConfig.target_start",
                "None with randomize.target_speed_mps",
                self.target_start,
            )
            v = self.target_speed_max_mps
            ok = v is None or v >= r["target_speed_mps"][1]
            check(ok, "EnvConfig.target_speed_max_mps", "None or at least randomize.target_speed_mps's high", v)

    @property
    def n_actions(self) -> int:
        """Discrete actions: ``n_headings`` headings plus the null action."""
        return self.n_headings + 1


# --------------------------------------------------------------------------- dict / YAML


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _dataclass_of(tp: Any) -> type | None:
    if dataclasses.is_dataclass(tp):
        return tp
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        for arg in typing.get_args(tp):
            if dataclasses.is_dataclass(arg):
                return arg
    return None


def _coerce(tp: Any, value: Any, where: str) -> Any:
    """Light type coercion for values from YAML: ints for float fields, lists for tuples."""
    if value is None:
        return None
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if (isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union) and float in typing.get_args(tp):
        if isinstance(value, int) and not isinstance(value, bool):
            return float(value)
    return value


def renamed_fields(cls: type, data: dict[str, Any], where: str = "", nested: bool = True) -> dict[str, Any]:
    """``data`` (a nested dict for dataclass ``cls``) with the older field names of ``cls`` and
    (``nested``) of its nested dataclasses (a class's ``RENAMED_FIELDS``, old -> new) under their
    new names, so files written before a rename still load; ``ValueError`` naming both when a
    mapping gives the old and the new name. Other keys are left as they are (``from_dict`` checks
    them, renaming each level as it builds it)."""
    prefix = where or cls.__name__
    out = dict(data)
    for old, new in getattr(cls, "RENAMED_FIELDS", {}).items():
        if old in out:
            if new in out:
                raise ValueError(f"{prefix}: give {new} only ({old} is its older name), not both")
            out[new] = out.pop(old)
    if not nested:
        return out
    hints = _field_types(cls)
    for name, value in out.items():
        sub = _dataclass_of(hints[name]) if name in hints else None
        if sub is not None and isinstance(value, dict):
            out[name] = renamed_fields(sub, value, f"{prefix}.{name}")
    return out


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "") -> T:
    """Build dataclass ``cls`` from a (nested) dict; unknown keys raise ``ValueError``; a field's
    older name (``renamed_fields``) is read as the field."""
    prefix = where or cls.__name__
    if data is not None and not isinstance(data, dict):
        raise ValueError(f"{prefix} must be a mapping, got {data!r}")
    data = renamed_fields(cls, dict(data or {}), prefix, nested=False)  # the nested levels: their own from_dict
    hints = _field_types(cls)
    valid = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(data) - set(valid))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {prefix}; valid keys: {valid}")
    kwargs = {}
    for name, value in data.items():
        sub = _dataclass_of(hints[name])
        if sub is not None and isinstance(value, dict):
            kwargs[name] = from_dict(sub, value, f"{prefix}.{name}")
        elif sub is not None and value is not None and not isinstance(value, sub):
            raise ValueError(f"{prefix}.{name} must be a mapping of {sub.__name__} fields, got {value!r}")
        else:
            kwargs[name] = _coerce(hints[name], value, f"{prefix}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as err:  # e.g. a missing required field
        raise ValueError(f"{prefix}: {err}") from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of a dataclass config (YAML-safe); a field marked ``OMIT_WHEN_NONE``
    is left out while it is None, one marked ``OMIT_WHEN_ONE`` while it is 1, ``OMIT_WHEN_FALSE``
    while it is false."""
    out = dataclasses.asdict(cfg)
    _omit_defaults(cfg, out)
    return out


def _omit_defaults(cfg: Any, out: dict[str, Any]) -> None:
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if f.metadata.get("omit_when_none") and value is None:
            out.pop(f.name, None)
        elif "omit_when" in f.metadata and (type(value), value) == (type(omit := f.metadata["omit_when"]), omit):
            out.pop(f.name, None)
        elif dataclasses.is_dataclass(value) and isinstance(out.get(f.name), dict):
            _omit_defaults(value, out[f.name])


def parse_overrides(overrides: list[str] | None) -> dict[str, Any]:
    """``["env.sigma_deg=3", "seed=1"]`` -> nested dict with YAML-parsed values."""
    out: dict[str, Any] = {}
    for item in overrides or []:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like key.sub=value")
        key, raw = item.split("=", 1)
        try:
            value = load_yaml(raw) if raw != "" else None
        except yaml.YAMLError as err:
            mark = getattr(err, "problem", None) or type(err).__name__
            raise ValueError(f"override {item!r}: the value {raw!r} is not valid YAML ({mark})") from None
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"override {item!r} conflicts with another override")
        node[parts[-1]] = value
    return out


def apply_overrides(data: dict[str, Any], overrides: list[str] | None) -> dict[str, Any]:
    """``data`` with dotted ``key=value`` overrides merged in (the overrides win)."""
    return merge(data, parse_overrides(overrides))


def config_layers(
    path: str | Path | None = None,
    overrides: list[str] | None = None,
    find_base: Callable[[str, Path], Path] | None = None,
    label: Callable[[Path], str] = lambda p: p.as_posix(),
) -> list[Layer]:
    """The layers of a config: a YAML file's (its ``base:`` files first, see ``bearingrl.compose``)
    and the command line's overrides, in the order they merge."""
    layers = file_layers(path, find_base, label) if path is not None else []
    if overrides:
        layers.append(Layer(COMMAND_LINE, parse_overrides(overrides)))
    return layers


def read_config_data(path: str | Path | None = None, overrides: list[str] | None = None) -> dict[str, Any]:
    """The nested dict of a YAML file (optional; its top level must be a mapping; its ``base:``
    files merged under it) with dotted ``key=value`` overrides merged in. Nothing is validated
    yet: ``from_dict`` does that."""
    return resolve(config_layers(path, overrides))


def load_config(cls: type[T], path: str | Path | None = None, overrides: list[str] | None = None) -> T:
    """Load a dataclass config from YAML (optional) with dotted ``key=value`` overrides."""
    return from_dict(cls, read_config_data(path, overrides))


def save_config(cfg: Any, path: str | Path) -> None:
    """Write a config as YAML (atomically)."""
    atomic_write_text(path, yaml.safe_dump(to_dict(cfg), sort_keys=False))


__all__ = [
    "EnvConfig",
    "apply_overrides",
    "read_config_data",
    "from_dict",
    "to_dict",
    "load_config",
    "save_config",
    "parse_overrides",
    "config_layers",
    "field",
]
