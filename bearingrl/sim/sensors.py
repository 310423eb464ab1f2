"""Sensors: what the seeker measures, and the likelihood the filter uses.

A sensor has ``draw_noise(shape, generator)``, ``measure(seeker, target, noise)``,
``sample(seeker, target, generator)`` and ``log_likelihood(z, seeker, particles)``.
Shapes broadcast over any leading dims ``S``: ``z [*S]``, ``seeker [*S, 3]``,
``target [*S, 4]`` (or at least ``[*S, 2]``), ``particles [4, *S, N]`` (structure of
arrays: n, e, vn, ve). ``log_likelihood`` returns ``[*S, N]`` up to an additive constant
per row (the filter normalises). Adding a sensor touches neither the filter nor the env.

``SENSORS`` is the registry ``EnvConfig.sensor`` names: each entry a class with
``from_config(cfg, model=False)`` (``model=True``: the filter's assumptions taken as the truth,
what a planner imagines). ``register_sensor`` adds one (and its ``sensor_params`` keys to
``bearingrl.config.SENSOR_PARAMETERS``); ``sensor_from_config`` builds the one a config names.
The antenna sensors are in ``bearingrl.sim.antenna``.
"""

from __future__ import annotations

import math
from typing import Protocol

import torch

from bearingrl.config import SENSOR_PARAMETERS, EnvConfig, SensorParameter
from bearingrl.sim.antenna import DirOmniSensor, RssSensor
from bearingrl.sim.geometry import bearing, wrap_to_2pi


class Sensor(Protocol):
    """The interface every sensor implements."""

    def draw_noise(self, shape: tuple[int, ...], generator: torch.Generator | None, device) -> torch.Tensor: ...

    def measure(self, seeker: torch.Tensor, target: torch.Tensor, noise: torch.Tensor) -> torch.Tensor: ...

    def sample(self, seeker: torch.Tensor, target: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor: ...

    def log_likelihood(self, z: torch.Tensor, seeker: torch.Tensor, particles: torch.Tensor) -> torch.Tensor: ...


class BearingSensor:
    """Relative bearing ``z ~ N(beta - h, sigma^2)`` wrapped to [0, 2 pi) (radians).

    The likelihood is the Gaussian of the wrapped difference ``wrap(z - (beta_i - h))``
    with ``filter_sigma_rad`` (which may differ from the true sigma, for model mismatch
    studies). For sigma up to 90 degrees the neglected wrap-around terms of the wrapped
    normal are below exp(-2 pi^2 / sigma^2) ~ 3e-4 relative, so one term is kept.
    """

    name = "bearing"

    def __init__(self, sigma_rad: float | torch.Tensor, filter_sigma_rad: float | torch.Tensor | None = None):
        # Tensors ``[B]`` give every env of a batch its own noise (domain randomization); the
        # likelihood's factor is then ``[B, 1]``, one per row of particles.
        def value(x):
            return x if isinstance(x, torch.Tensor) else float(x)

        self.sigma_rad = value(sigma_rad)
        self.filter_sigma_rad = value(filter_sigma_rad if filter_sigma_rad is not None else sigma_rad)
        half_inv_var = 0.5 / self.filter_sigma_rad**2
        self._half_inv_var = half_inv_var[:, None] if isinstance(half_inv_var, torch.Tensor) else half_inv_var

    @classmethod
    def from_config(cls, cfg: EnvConfig, model: bool = False) -> BearingSensor:
        """The world's sensor (true ``sigma_deg``, the filter's ``filter_sigma_deg``), or with
        ``model`` the filter's noise as the truth too."""
        sigma = math.radians(cfg.sigma_deg)
        filter_sigma = math.radians(cfg.filter_sigma_deg) if cfg.filter_sigma_deg is not None else sigma
        return cls(filter_sigma, filter_sigma) if model else cls(sigma, filter_sigma)

    @property
    def half_inv_var(self) -> float:
        """``1 / (2 filter_sigma_rad^2)``: ``log_likelihood`` is ``-half_inv_var * delta^2`` with
        ``delta`` the wrapped difference of the bearings (what the fused kernels are given)."""
        return self._half_inv_var

    def draw_noise(self, shape, generator, device="cpu") -> torch.Tensor:
        return torch.randn(shape, generator=generator, device=device)

    def measure(self, seeker: torch.Tensor, target: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        beta = bearing(seeker[..., 0], seeker[..., 1], target[..., 0], target[..., 1])
        return wrap_to_2pi(beta - seeker[..., 2] + self.sigma_rad * noise)

    def sample(self, seeker, target, generator) -> torch.Tensor:
        return self.measure(seeker, target, self.draw_noise(seeker.shape[:-1], generator, seeker.device))

    def log_likelihood(self, z: torch.Tensor, seeker: torch.Tensor, particles: torch.Tensor) -> torch.Tensor:
        # The wrapped difference between the measured absolute bearing z + h and each
        # particle's bearing is atan2 of the cross and dot products of their directions:
        # one atan2, no explicit wrap.
        absolute = z + seeker[..., 2]
        cz = torch.cos(absolute)[..., None]
        sz = torch.sin(absolute)[..., None]
        dn = particles[0] - seeker[..., 0, None]
        de = particles[1] - seeker[..., 1, None]
        cross = de * cz
        cross.addcmul_(dn, sz, value=-1.0)
        dot = dn.mul_(cz).addcmul_(de, sz)
        return torch.atan2(cross, dot).square_().mul_(-self._half_inv_var)


class FrontBackSensor:
    """A noisy boolean: 1.0 when the target is in the front half-plane of the heading.

    Correct with probability ``p_correct``. The front half-plane is
    ``cos(beta - h) > 0``, i.e. the target's offset has a positive component along the
    heading. ``z`` is returned as a float tensor of 0.0 / 1.0.
    """

    name = "front_back"

    @classmethod
    def from_config(cls, cfg: EnvConfig, model: bool = False) -> FrontBackSensor:
        """The world's sensor, or with ``model`` the filter's ``filter_p_correct`` as the truth too."""
        p = cfg.filter_p_correct if cfg.filter_p_correct is not None else cfg.p_correct
        return cls(p, p) if model else cls(cfg.p_correct, p)

    def __init__(self, p_correct: float, filter_p_correct: float | None = None):
        self.p_correct = float(p_correct)
        p = float(filter_p_correct if filter_p_correct is not None else p_correct)
        self._log_right = math.log(p)
        self._log_wrong = math.log1p(-p) if p < 1.0 else -1e30

    @property
    def log_right(self) -> float:
        """``log filter_p_correct``: the log-likelihood of a particle on the measured side."""
        return self._log_right

    @property
    def log_wrong(self) -> float:
        """``log(1 - filter_p_correct)`` (-1e30 for 1): that of a particle on the other side."""
        return self._log_wrong

    @staticmethod
    def _in_front(seeker_n, seeker_e, seeker_h, n, e) -> torch.Tensor:
        return ((n - seeker_n) * torch.cos(seeker_h) + (e - seeker_e) * torch.sin(seeker_h)) > 0.0

    def draw_noise(self, shape, generator, device="cpu") -> torch.Tensor:
        return torch.rand(shape, generator=generator, device=device)

    def measure(self, seeker, target, noise) -> torch.Tensor:
        front = self._in_front(seeker[..., 0], seeker[..., 1], seeker[..., 2], target[..., 0], target[..., 1])
        flip = noise >= self.p_correct
        return (front ^ flip).to(seeker.dtype)

    def sample(self, seeker, target, generator) -> torch.Tensor:
        return self.measure(seeker, target, self.draw_noise(seeker.shape[:-1], generator, seeker.device))

    def log_likelihood(self, z, seeker, particles) -> torch.Tensor:
        front = self._in_front(
            seeker[..., 0, None], seeker[..., 1, None], seeker[..., 2, None], particles[0], particles[1]
        )
        agree = front == (z[..., None] > 0.5)
        return torch.where(agree, self._log_right, self._log_wrong).to(particles.dtype)


class MixedSensor:
    """One sensor per env of a batch: the front/back sensor where ``front_back [B]`` is true,
    the bearing sensor elsewhere (domain randomization over the sensor type).

    The noise is one standard normal per env: the bearing rows use it as it is, the front/back
    rows through the normal CDF (a uniform, as ``FrontBackSensor`` draws). ``z`` is a bearing
    in radians or a 0.0 / 1.0, per row; the likelihood is each row's own sensor's.
    """

    def __init__(self, bearing_sensor: BearingSensor, front_back_sensor: FrontBackSensor, front_back: torch.Tensor):
        self.bearing = bearing_sensor
        self.front_back_sensor = front_back_sensor
        self.front_back = front_back.to(torch.bool)

    def draw_noise(self, shape, generator, device="cpu") -> torch.Tensor:
        return torch.randn(shape, generator=generator, device=device)

    def measure(self, seeker, target, noise) -> torch.Tensor:
        uniform = 0.5 * (1.0 + torch.erf(noise / math.sqrt(2.0)))
        z_bearing = self.bearing.measure(seeker, target, noise)
        z_front = self.front_back_sensor.measure(seeker, target, uniform)
        return torch.where(self.front_back, z_front, z_bearing)

    def sample(self, seeker, target, generator) -> torch.Tensor:
        return self.measure(seeker, target, self.draw_noise(seeker.shape[:-1], generator, seeker.device))

    def log_likelihood(self, z, seeker, particles) -> torch.Tensor:
        ll_bearing = self.bearing.log_likelihood(z, seeker, particles)
        ll_front = self.front_back_sensor.log_likelihood(z, seeker, particles)
        return torch.where(self.front_back[:, None], ll_front, ll_bearing)


SENSORS: dict[str, type] = {cls.name: cls for cls in (BearingSensor, FrontBackSensor, DirOmniSensor, RssSensor)}


def register_sensor(cls: type, parameters: dict[str, SensorParameter] | None = None) -> type:
    """Add the sensor class ``cls`` (``name``, ``from_config(cfg, model=False)`` and the
    ``Sensor`` methods) under ``cls.name``, with the ``EnvConfig.sensor_params`` keys it takes;
    ``ValueError`` for a name already taken. Returns ``cls`` (usable as a decorator)."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a sensor class needs a name that is an identifier, got {name!r}")
    if name in SENSORS or name in SENSOR_PARAMETERS:
        raise ValueError(f"sensor {name!r} is registered already")
    SENSOR_PARAMETERS[name] = dict(parameters or {})
    SENSORS[name] = cls
    return cls


def sensor_from_config(cfg: EnvConfig, model: bool = False) -> Sensor:
    """The sensor ``cfg.sensor`` names, from the config's parameters (``model``: the filter's
    model of it, taken as the truth)."""
    if cfg.sensor not in SENSORS:
        raise ValueError(f"EnvConfig.sensor must be one of {list(SENSORS)}, got {cfg.sensor!r}")
    return SENSORS[cfg.sensor].from_config(cfg, model=model)


def make_sensor(
    name: str,
    sigma_rad: float,
    filter_sigma_rad: float | None,
    p_correct: float,
    filter_p_correct: float | None = None,
) -> Sensor:
    """The bearing or front/back sensor by name from its parameters (``sensor_from_config``
    builds any registered sensor from a config)."""
    if name == "bearing":
        return BearingSensor(sigma_rad, filter_sigma_rad)
    if name == "front_back":
        return FrontBackSensor(p_correct, filter_p_correct)
    raise ValueError(f"make_sensor builds 'bearing' or 'front_back', got {name!r}: use sensor_from_config")
