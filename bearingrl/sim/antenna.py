"""Antenna sensors: a directional antenna's gain pattern and the two measurements built on it.

Angles are relative to the seeker's heading (``a = beta - h``, radians inside, degrees in the
pattern files); strengths are in dB. docs/model.md, section 3, has the model and its defaults.

- ``GainPattern``: gain (dBi) against relative angle, a table read from a CSV file
  (``angle_deg,gain_dbi``), interpolated linearly and periodically. ``load_pattern`` takes a
  shipped pattern's name (``bearingrl/data/antennas/NAME.csv``) or a file's path.
- ``DirOmniSensor`` (``sensor: dir_omni``), the pseudo-bearing: the directional minus the
  omnidirectional strength, ``z = G_dir(a) - G_omni + e``, ``e ~ N(0, noise_db^2)``. The path
  loss cancels: ``z`` carries the angle alone, and is ambiguous wherever the pattern repeats a
  value (a symmetric pattern cannot tell left from right).
- ``RssSensor`` (``sensor: rss``): the directional antenna's received strength,
  ``z = P_tx - PL(d0) - 10 n log10(max(d, d0) / d0) + G_dir(a) + X``, ``X ~ N(0, s_sh^2)``
  (log-distance path loss with shadowing, dBm): angle and range together.

The shipped pattern ``endfire2`` is the two-element end-fire array of isotropic elements a
quarter wavelength apart, fed 90 degrees out of phase (Balanis, *Antenna Theory*, 4th ed., 2016,
section 6.2): ``|AF(a)| = |cos((pi / 4) (cos a - 1))|``, a cardioid with its null behind,
``G(a) = 10 log10(2) + 20 log10 |AF(a)|`` dBi (its directivity is 2), floored 30 dB below the peak.
``endfire_rows`` regenerates the file; a test checks the shipped file against it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from bearingrl.config import EnvConfig, sensor_parameters
from bearingrl.sim.geometry import bearing

ANTENNA_DIR = Path(__file__).resolve().parents[1] / "data" / "antennas"  # the shipped patterns
GAIN_RANGE_DBI = (-100.0, 60.0)
FLOOR_BELOW_PEAK_DB = 30.0


@dataclass(frozen=True)
class GainPattern:
    """A directional antenna's gain (dBi) at ``angles_deg`` (strictly increasing, in [0, 360)),
    linear in between and periodic (the last point joins the first across 360)."""

    angles_deg: tuple[float, ...]
    gains_dbi: tuple[float, ...]
    name: str = "pattern"

    def __post_init__(self) -> None:
        a, g = self.angles_deg, self.gains_dbi
        if len(a) < 3 or len(a) != len(g):
            raise ValueError(f"{self.name}: a gain pattern needs at least 3 (angle, gain) rows, got {len(a)}")
        if not all(0.0 <= x < 360.0 and math.isfinite(x) for x in a):
            raise ValueError(f"{self.name}: angle_deg must be in [0, 360), got {min(a)} .. {max(a)}")
        if any(y <= x for x, y in zip(a, a[1:], strict=False)):
            raise ValueError(f"{self.name}: angle_deg must be strictly increasing")
        low, high = GAIN_RANGE_DBI
        if not all(math.isfinite(x) and low <= x <= high for x in g):
            raise ValueError(f"{self.name}: gain_dbi must be finite numbers in [{low:g}, {high:g}]")

    def gain_dbi(self, angle_rad: torch.Tensor) -> torch.Tensor:
        """The gain at relative angles ``angle_rad`` (any shape, any real values)."""
        knots, gains, slopes = self._table(angle_rad.device)
        first = self.angles_deg[0]
        deg = torch.remainder(torch.rad2deg(angle_rad.to(torch.float64)) - first, 360.0) + first
        i = (torch.searchsorted(knots, deg.contiguous(), right=True) - 1).clamp_(0, len(self.angles_deg) - 1)
        return torch.addcmul(gains[i], deg - knots[i], slopes[i]).to(angle_rad.dtype)

    def _table(self, device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The knots (the first again at +360), their gains and each segment's slope, float64 on
        ``device``: built once per device, not at every step."""
        device = torch.device(device)
        cache = self.__dict__.setdefault("_tables", {})  # not a field: a frozen dataclass's own cache
        if device not in cache:
            knots = torch.tensor([*self.angles_deg, self.angles_deg[0] + 360.0], dtype=torch.float64, device=device)
            gains = torch.tensor([*self.gains_dbi, self.gains_dbi[0]], dtype=torch.float64, device=device)
            cache[device] = (knots, gains, torch.diff(gains) / torch.diff(knots))
        return cache[device]

    @staticmethod
    def from_csv(path: str | Path) -> GainPattern:
        """A pattern from a CSV file with the columns ``angle_deg`` and ``gain_dbi`` (lines that
        start with ``#`` are comments); ``ValueError`` naming the file and the line."""
        path = Path(path)
        angles, gains = [], []
        with open(path, newline="", encoding="utf-8") as fh:
            lines = [(n, line) for n, line in enumerate(fh, start=1) if line.strip() and not line.startswith("#")]
        if not lines:
            raise ValueError(f"{path}: no rows (a header angle_deg,gain_dbi and one row per angle)")
        reader = csv.DictReader(line for _, line in lines)
        if reader.fieldnames is None or not {"angle_deg", "gain_dbi"} <= set(reader.fieldnames):
            raise ValueError(f"{path}, line {lines[0][0]}: the header must name angle_deg and gain_dbi")
        for (number, _), row in zip(lines[1:], reader, strict=True):
            try:
                angles.append(float(row["angle_deg"]))
                gains.append(float(row["gain_dbi"]))
            except (TypeError, ValueError):
                raise ValueError(f"{path}, line {number}: angle_deg and gain_dbi must be numbers, got {row}") from None
        return GainPattern(tuple(angles), tuple(gains), name=str(path))


def load_pattern(name_or_path: str | Path) -> GainPattern:
    """A shipped pattern by name (``endfire2``) or a CSV file by path."""
    shipped = ANTENNA_DIR / f"{name_or_path}.csv"
    if isinstance(name_or_path, str) and "/" not in name_or_path and shipped.is_file():
        return GainPattern.from_csv(shipped)
    path = Path(name_or_path)
    if not path.is_file():
        names = sorted(p.stem for p in ANTENNA_DIR.glob("*.csv"))
        raise ValueError(f"antenna pattern must be a shipped pattern {names} or a CSV file, got {str(name_or_path)!r}")
    return GainPattern.from_csv(path)


def endfire_rows(step_deg: float = 1.0) -> list[tuple[float, float]]:
    """``(angle_deg, gain_dbi)`` of the shipped ``endfire2`` pattern (the module docstring)."""
    peak = 10.0 * math.log10(2.0)
    rows = []
    for k in range(round(360.0 / step_deg)):
        a = math.radians(k * step_deg)
        af = abs(math.cos(math.pi / 4.0 * (math.cos(a) - 1.0)))
        gain = peak + 20.0 * math.log10(max(af, 10.0 ** (-FLOOR_BELOW_PEAK_DB / 20.0)))
        rows.append((round(k * step_deg, 6), round(gain, 4)))
    return rows


def _patterns(params: dict[str, Any]) -> tuple[GainPattern, GainPattern]:
    """The true and the filter's pattern of an antenna sensor's resolved ``sensor_params``."""
    true_pattern = load_pattern(params["pattern"])
    return true_pattern, (load_pattern(params["filter_pattern"]) if params["filter_pattern"] else true_pattern)


def _relative_angle(seeker: torch.Tensor, n: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    return bearing(seeker[..., 0], seeker[..., 1], n, e) - seeker[..., 2]


class DirOmniSensor:
    """The pseudo-bearing ``z = G_dir(a) - G_omni + e`` (dB; the module docstring). The
    likelihood is the Gaussian of ``z`` about each particle's expected ratio, with the filter's
    pattern and noise (``filter_pattern``, ``filter_noise_db``: model mismatch)."""

    name = "dir_omni"

    def __init__(
        self,
        pattern: GainPattern,
        noise_db: float,
        omni_gain_dbi: float = 0.0,
        filter_pattern: GainPattern | None = None,
        filter_noise_db: float | None = None,
    ):
        self.pattern, self.noise_db, self.omni_gain_dbi = pattern, float(noise_db), float(omni_gain_dbi)
        self.filter_pattern = filter_pattern or pattern
        self.filter_noise_db = float(filter_noise_db if filter_noise_db is not None else noise_db)

    @classmethod
    def from_config(cls, cfg: EnvConfig, model: bool = False) -> DirOmniSensor:
        """The world's sensor (``model=False``), or the filter's model of it taken as the truth
        (what a planner imagines)."""
        p = sensor_parameters(cls.name, cfg.sensor_params)
        true_pattern, filter_pattern = _patterns(p)
        filter_noise = p["filter_noise_db"] if p["filter_noise_db"] is not None else p["noise_db"]
        if model:
            return cls(filter_pattern, filter_noise, p["omni_gain_dbi"])
        return cls(true_pattern, p["noise_db"], p["omni_gain_dbi"], filter_pattern, filter_noise)

    def draw_noise(self, shape, generator, device="cpu") -> torch.Tensor:
        return torch.randn(shape, generator=generator, device=device)

    def measure(self, seeker, target, noise) -> torch.Tensor:
        a = _relative_angle(seeker, target[..., 0], target[..., 1])
        return self.pattern.gain_dbi(a) - self.omni_gain_dbi + self.noise_db * noise

    def sample(self, seeker, target, generator) -> torch.Tensor:
        return self.measure(seeker, target, self.draw_noise(seeker.shape[:-1], generator, seeker.device))

    def log_likelihood(self, z, seeker, particles) -> torch.Tensor:
        a = _relative_angle(seeker[..., None, :], particles[0], particles[1])
        expected = self.filter_pattern.gain_dbi(a) - self.omni_gain_dbi
        return ((z[..., None] - expected) / self.filter_noise_db).square().mul(-0.5).to(particles.dtype)


class RssSensor:
    """The directional antenna's received strength (dBm; the module docstring). The likelihood
    is the Gaussian of ``z`` about each particle's expected strength, with the filter's pattern,
    path-loss exponent and shadowing (each ``filter_*`` parameter, or the true one)."""

    name = "rss"

    def __init__(self, pattern: GainPattern, params: dict[str, Any], filter_pattern: GainPattern | None = None):
        self.pattern, self.filter_pattern = pattern, filter_pattern or pattern
        self.params = dict(params)
        p = self.params
        shadowing = p["filter_shadowing_db"]
        self.filter_shadowing_db = shadowing if shadowing is not None else p["shadowing_db"]
        n = p["filter_path_loss_exponent"]
        self.filter_exponent = n if n is not None else p["path_loss_exponent"]

    @classmethod
    def from_config(cls, cfg: EnvConfig, model: bool = False) -> RssSensor:
        """The world's sensor (``model=False``), or the filter's model of it taken as the truth."""
        p = sensor_parameters(cls.name, cfg.sensor_params)
        true_pattern, filter_pattern = _patterns(p)
        if not model:
            return cls(true_pattern, p, filter_pattern)
        world = cls(true_pattern, p, filter_pattern)
        assumed = {"shadowing_db": world.filter_shadowing_db, "path_loss_exponent": world.filter_exponent}
        return cls(filter_pattern, {**p, **assumed, "filter_shadowing_db": None, "filter_path_loss_exponent": None})

    def _strength(self, seeker, n, e, pattern: GainPattern, exponent: float) -> torch.Tensor:
        p = self.params
        d0 = p["ref_distance_m"]
        distance = torch.hypot(n - seeker[..., 0], e - seeker[..., 1]).clamp_min(d0)
        loss = p["ref_loss_db"] + 10.0 * exponent * torch.log10(distance / d0)
        return p["tx_power_dbm"] - loss + pattern.gain_dbi(_relative_angle(seeker, n, e))

    def draw_noise(self, shape, generator, device="cpu") -> torch.Tensor:
        return torch.randn(shape, generator=generator, device=device)

    def measure(self, seeker, target, noise) -> torch.Tensor:
        exponent = self.params["path_loss_exponent"]
        strength = self._strength(seeker, target[..., 0], target[..., 1], self.pattern, exponent)
        return strength + self.params["shadowing_db"] * noise

    def sample(self, seeker, target, generator) -> torch.Tensor:
        return self.measure(seeker, target, self.draw_noise(seeker.shape[:-1], generator, seeker.device))

    def log_likelihood(self, z, seeker, particles) -> torch.Tensor:
        expected = self._strength(seeker[..., None, :], particles[0], particles[1], self.filter_pattern,
                                  self.filter_exponent)  # fmt: skip
        return ((z[..., None] - expected) / self.filter_shadowing_db).square().mul(-0.5).to(particles.dtype)
