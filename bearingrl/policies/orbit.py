"""A privileged reference: orbit the true target at a stand-off radius. **Not a baseline.**

``OrbitReference`` reads the true target (``("state", "target")``, from an env built with
``emit_state=True``), so no belief-based policy can run it. It exists to say how much room a
world leaves above greedy: the headroom row of the evaluation tables is greedy's paired
difference from it (docs/evaluation.md, "Headroom").

Why an orbit: a bearing's Fisher information about the target position is rank one,
perpendicular to the line of sight, and scales as ``1 / r^2``; successive bearings from
positions around the target make it full rank. Circling the target at the smallest radius
that keeps clear of the safe distance ``d`` therefore gives large, well-conditioned
information at every step while never coming within ``d``. For the front/back sensor the
seeker's heading on the orbit is tangential, so the line that splits "front" from "back"
passes through the target: the bit then cuts the belief through the target at every step, and
the cut turns with the seeker.

Each step the policy predicts the target one step ahead (constant velocity, as it moves), takes
the point of the circle of radius ``radius_m`` around it one step of arc ahead of the seeker's
current angle (counter-clockwise as seen from above: north then east), and flies there: the
discrete action whose moved seeker lands closest to that point (the null action included), or
the continuous action towards it (full speed, shorter when the point is nearer).

With ``offset_deg = b > 0`` it flies a zig-zag about that circle instead, for the front/back
sensor: the heading is the tangent turned by ``b`` towards the target while the seeker is outside
the circle and away from it while inside. The target is then in front by ``r sin b`` on the way
in and behind by as much on the way out, so the bit is right with the sensor's probability and
each cut passes at a known margin on alternating sides of the target, instead of through it.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bearingrl.config import EnvConfig
from bearingrl.envs.radiolocation import discrete_directions
from bearingrl.sim.world import seeker_step, target_step

STATE_KEYS = (("state", "target"), ("state", "seeker"))
EMITTER_ERRORS = ("info", "tracking_error_emitters")


class OrbitReference(TensorDictModuleBase):
    """Fly a circle of ``radius_m`` around the true target (privileged; module docstring).

    Args:
        config: the env's config (speeds, ``dt_s``, the domain, the action space).
        radius_m: the orbit's radius in metres; default ``1.5 * safe_distance_m``. Must exceed
            ``safe_distance_m``.
        offset_deg: 0 (the circle) or the zig-zag's angle to the tangent, in (0, 90) degrees.
        seed: unused (the policy is deterministic); accepted like every planner's.

    Reads ``("state", "target") [*B, 4]`` and ``("state", "seeker") [*B, 3]``; writes
    ``"action"``. With several emitters (``config.n_emitters > 1``) it circles, at each step, the
    emitter with the largest current tracking error (``("info", "tracking_error_emitters")``).
    """

    privileged = True  # reads the true target: reported as a reference, never as a baseline

    def __init__(
        self,
        config: EnvConfig | None = None,
        radius_m: float | None = None,
        offset_deg: float = 0.0,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ):
        super().__init__()
        self.config = config if config is not None else EnvConfig()
        cfg = self.config
        radius = 1.5 * cfg.safe_distance_m if radius_m is None else radius_m
        ok = isinstance(radius, (int, float)) and not isinstance(radius, bool)
        if not ok or not cfg.safe_distance_m < radius < cfg.domain_size_m:
            raise ValueError(
                f"orbit.radius_m must be in (safe_distance_m={cfg.safe_distance_m}, "
                f"domain_size_m={cfg.domain_size_m}), got {radius_m!r}"
            )
        self.radius_m = float(radius)
        ok = isinstance(offset_deg, (int, float)) and not isinstance(offset_deg, bool)
        if not ok or not 0.0 <= offset_deg < 90.0:
            raise ValueError(f"orbit.offset_deg must be in [0, 90), got {offset_deg!r}")
        self.offset_rad = math.radians(offset_deg)
        self.in_keys = list(STATE_KEYS) + ([EMITTER_ERRORS] if cfg.n_emitters > 1 else [])
        self.out_keys = ["action"]
        self.device = torch.device(device)
        self.unit_directions = discrete_directions(cfg.n_headings).to(self.device)  # [A, 2], null last
        self.max_turn = None if cfg.max_turn_deg is None else math.radians(cfg.max_turn_deg)

    def waypoint(self, target: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
        """The point on the orbit the seeker flies to next: ``[B, 4], [B, 3] -> [B, 2]``."""
        cfg = self.config
        ahead = target_step(target, cfg.dt_s, cfg.domain_size_m)[:, 0:2]
        offset = seeker[:, 0:2] - ahead
        angle = torch.atan2(offset[:, 1], offset[:, 0])
        step_arc = cfg.seeker_speed_mps * cfg.dt_s / self.radius_m
        angle = angle + step_arc
        circle = torch.stack((torch.cos(angle), torch.sin(angle)), -1) * self.radius_m
        return ahead + circle

    def zigzag_point(self, target: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
        """One step of the zig-zag (``offset_deg > 0``): ``[B, 4], [B, 3] -> [B, 2]``."""
        cfg = self.config
        los = target[:, 0:2] - seeker[:, 0:2]
        r = los.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        u = los / r
        tangent = torch.stack((u[:, 1], -u[:, 0]), -1)  # counter-clockwise about the target
        side = torch.where(r > self.radius_m, 1.0, -1.0)  # towards the target outside, away inside
        heading = tangent * math.cos(self.offset_rad) + u * (side * math.sin(self.offset_rad))
        return seeker[:, 0:2] + heading * (cfg.seeker_speed_mps * cfg.dt_s)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        target = tensordict.get(STATE_KEYS[0], None)
        seeker = tensordict.get(STATE_KEYS[1], None)
        if target is None or seeker is None:
            raise KeyError(
                "OrbitReference reads the true target: build the env with RadiolocationEnv(..., emit_state=True) "
                f"so the TensorDict holds {list(STATE_KEYS)}"
            )
        batch_shape = seeker.shape[:-1]
        if self.config.n_emitters > 1:  # circle the emitter the belief tracks worst now
            target = self.worst_tracked(target.reshape(-1, self.config.n_emitters, 4), tensordict)
        target, seeker = target.reshape(-1, 4), seeker.reshape(-1, 3)
        cfg = self.config
        goal = self.waypoint(target, seeker) if self.offset_rad == 0.0 else self.zigzag_point(target, seeker)
        if cfg.action_space == "discrete":
            b, a = seeker.shape[0], self.unit_directions.shape[0]
            velocities = (self.unit_directions * cfg.seeker_speed_mps).repeat(b, 1)
            moved = seeker_step(seeker.repeat_interleave(a, 0), velocities, cfg.dt_s, cfg.domain_size_m, self.max_turn)
            miss = (moved[:, 0:2].view(b, a, 2) - goal[:, None]).square().sum(-1)
            action = miss.argmin(-1).reshape(batch_shape)
        else:
            step = (goal - seeker[:, 0:2]) / (cfg.seeker_speed_mps * cfg.dt_s)
            action = (step / step.norm(dim=-1, keepdim=True).clamp_min(1.0)).reshape(*batch_shape, 2)
        tensordict.set("action", action)
        return tensordict

    def worst_tracked(self, targets: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        """With several emitters: the true target ``[B, 4]`` of each env's emitter whose current
        tracking error (``("info", "tracking_error_emitters")``, privileged) is the largest, of
        ``targets [B, K, 4]``."""
        errors = tensordict.get(EMITTER_ERRORS, None)
        if errors is None:
            raise KeyError(f"OrbitReference with several emitters reads {EMITTER_ERRORS} (the env writes it)")
        worst = errors.reshape(-1, targets.shape[1]).argmax(-1)
        return targets[torch.arange(targets.shape[0], device=targets.device), worst]

    def __repr__(self) -> str:
        offset = f", offset_deg={math.degrees(self.offset_rad):g}" if self.offset_rad else ""
        return f"OrbitReference(radius_m={self.radius_m:g}{offset}, privileged)"


__all__ = ["OrbitReference"]
