"""The one place where bearingrl's angle convention lives.

Frame: north-east. A position is ``[n, e]`` in metres, north first.
Angles are measured **east of north** (compass convention): a bearing of 0 points
north, pi/2 east, pi south, 3 pi/2 west. Inside the library every angle is in
radians; degrees appear only at the user-facing interface (configs, CLI, plots).

The true bearing from a seeker at ``x`` to a target at ``theta`` is
``beta = atan2(theta_e - x_e, theta_n - x_n)``. A direction ``h`` corresponds to
the unit vector ``[cos h, sin h]`` in ``(n, e)``.
"""

from __future__ import annotations

import math

import torch

TWO_PI = 2.0 * math.pi


def wrap_to_pi(angle: torch.Tensor) -> torch.Tensor:
    """Wrap angles (radians) to the half-open interval (-pi, pi].

    ``pi`` maps to ``pi`` and ``-pi`` maps to ``pi``, so the result is unique.
    """
    wrapped = torch.remainder(angle + math.pi, TWO_PI) - math.pi  # [-pi, pi)
    return torch.where(wrapped <= -math.pi, wrapped + TWO_PI, wrapped)


def wrap_to_2pi(angle: torch.Tensor) -> torch.Tensor:
    """Wrap angles (radians) to [0, 2 pi)."""
    wrapped = torch.remainder(angle, TWO_PI)
    # remainder can round up to exactly 2 pi for tiny negative inputs.
    return torch.where(wrapped >= TWO_PI, wrapped - TWO_PI, wrapped)


def bearing(from_n: torch.Tensor, from_e: torch.Tensor, to_n: torch.Tensor, to_e: torch.Tensor) -> torch.Tensor:
    """Absolute bearing east of north (radians, in (-pi, pi]) from one point to another.

    All arguments broadcast; north component first.
    """
    return torch.atan2(to_e - from_e, to_n - from_n)


def direction_to_ne(heading: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit vector ``(n, e)`` of a compass direction (radians east of north)."""
    return torch.cos(heading), torch.sin(heading)


def ne_to_direction(v_n: torch.Tensor, v_e: torch.Tensor) -> torch.Tensor:
    """Compass direction (radians east of north) of a vector ``(v_n, v_e)``."""
    return torch.atan2(v_e, v_n)


def deg2rad(x: float) -> float:
    """Degrees to radians for scalars from configs."""
    return x * math.pi / 180.0
