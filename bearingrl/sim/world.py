"""World dynamics: the seeker's first-order motion and the constant-velocity target.

Shapes: seeker ``[B, 3]`` = ``(n, e, h)`` with ``h`` in radians east of north;
target ``[B, 4]`` = ``(n, e, vn, ve)`` in metres and metres per second.
All functions are pure: random numbers are inputs.
"""

from __future__ import annotations

import math

import torch

from bearingrl.sim.geometry import TWO_PI, direction_to_ne, wrap_to_pi


def discrete_directions(n_headings: int) -> torch.Tensor:
    """Unit velocity table ``[n_headings + 1, 2]`` in (n, e): heading ``k * 360 / n`` degrees
    east of north for action ``k < n``, and the null action (zeros) last."""
    angles = torch.arange(n_headings, dtype=torch.float64) * (2.0 * math.pi / n_headings)
    table = torch.stack((torch.cos(angles), torch.sin(angles)), dim=-1)
    return torch.cat((table, torch.zeros(1, 2, dtype=torch.float64))).to(torch.float32)


def reflect_in_domain(pos: torch.Tensor, vel: torch.Tensor, domain_size_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Fold positions that left ``[0, L]`` back inside and flip their velocity component.

    Elementwise on any shape (``pos`` and ``vel`` of the same shape, one coordinate per
    element). A position beyond a wall by ``x`` ends ``x`` inside it and the normal velocity
    component changes sign: ``L - |L - |x||`` folds ``[-L, 2L]`` into ``[0, L]``; a clamp
    catches anything further out (impossible with sane step sizes). Returns new tensors.
    """
    # Decide "outside" on the unfolded position: in floating point L - (L - x) != x for most
    # interior x, so comparing the fold with the input would flip interior velocities.
    outside = (pos < 0.0) | (pos > domain_size_m)
    folded = pos.abs().sub_(domain_size_m).abs_().neg_().add_(domain_size_m).clamp_(0.0, domain_size_m)
    return torch.where(outside, folded, pos), torch.where(outside, vel.neg(), vel)


def target_step(target: torch.Tensor, dt_s: float, domain_size_m: float) -> torch.Tensor:
    """Constant-velocity step of the target, reflecting at the walls. ``[B, 4] -> [B, 4]``."""
    vel = target[:, 2:4]
    pos, vel = reflect_in_domain(torch.add(target[:, 0:2], vel, alpha=dt_s), vel, domain_size_m)
    return torch.cat((pos, vel), dim=-1)


def null_if_not_finite(velocity_ne: torch.Tensor) -> torch.Tensor:
    """``velocity_ne [B, 2]`` with every row that holds a NaN or an infinity replaced by the
    null action (zeros): the one rule for a velocity no action check has vetted (the env with
    ``validate_actions=False``), shared by the fused kernel. ``[B, 2] -> [B, 2]``."""
    return torch.where(torch.isfinite(velocity_ne).all(-1, keepdim=True), velocity_ne, 0.0)


def seeker_step(
    seeker: torch.Tensor,
    velocity_ne: torch.Tensor,
    dt_s: float,
    domain_size_m: float,
    max_turn_rad: float | None = None,
) -> torch.Tensor:
    """Move the seeker with commanded velocity ``[B, 2]`` (m/s, ``(n, e)``) for ``dt_s``.

    The heading follows the direction of travel and stays put when the commanded speed is
    zero (the null action). With ``max_turn_rad`` the heading turns at most that much per
    step and the seeker travels along the new heading at the commanded speed. The seeker
    stops at the walls (its position is clamped to the domain). ``[B, 3] -> [B, 3]``.
    Headings are returned in [0, 2 pi).
    """
    moving = velocity_ne.abs().amax(-1) > 0.0
    desired = torch.atan2(velocity_ne[:, 1], velocity_ne[:, 0])
    heading = seeker[:, 2]
    if max_turn_rad is None:
        new_heading = torch.where(moving, desired, heading)
        pos = torch.add(seeker[:, 0:2], velocity_ne, alpha=dt_s)
    else:
        turn = wrap_to_pi(desired - heading).clamp_(-max_turn_rad, max_turn_rad)
        new_heading = torch.where(moving, heading + turn, heading)
        speed = torch.linalg.vector_norm(velocity_ne, dim=-1, keepdim=True)
        direction = torch.stack(direction_to_ne(new_heading), dim=-1)
        pos = torch.addcmul(seeker[:, 0:2], direction, speed, value=dt_s)
    pos = pos.clamp_(0.0, domain_size_m)
    return torch.cat((pos, torch.remainder(new_heading, TWO_PI).unsqueeze(-1)), dim=-1)


def sample_target_start(
    batch: int,
    domain_size_m: float,
    speed_mps: float,
    generator: torch.Generator | None,
    device: torch.device | str = "cpu",
) -> torch.Tensor:
    """Default target start ``[B, 4]``: position uniform in ``[0.1 L, 0.9 L]^2``,
    direction uniform, speed ``speed_mps``."""
    u = torch.rand(batch, 3, generator=generator, device=device)
    n = domain_size_m * (0.1 + 0.8 * u[:, 0])
    e = domain_size_m * (0.1 + 0.8 * u[:, 1])
    direction = u[:, 2] * TWO_PI
    dn, de = direction_to_ne(direction)
    return torch.stack((n, e, speed_mps * dn, speed_mps * de), dim=-1)


def sample_seeker_start(
    batch: int, domain_size_m: float, generator: torch.Generator | None, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """Default seeker start ``[B, 3]``: the domain centre, heading uniform."""
    heading = torch.rand(batch, generator=generator, device=device) * TWO_PI
    centre = torch.full((batch,), domain_size_m / 2.0, device=device)
    return torch.stack((centre, centre, heading), dim=-1)


def heading_from_deg(h_deg: float) -> float:
    """Config degrees to the internal [0, 2 pi) radians."""
    return math.radians(h_deg) % TWO_PI
