"""A safety shield for any policy: never fly into the belief's mass near the target.

``SafetyShield`` is a TorchRL ``Transform`` put over a ``RadiolocationEnv(emit_state=True)``
(or any stack of transforms above one). Before every env step (its inverse pass) it computes,
for the policy's action and for every candidate action, the **predicted collision mass**: the
belief's probability that the target lies within ``d`` of the seeker's next position,

    m(a) = sum_i w_i [ |x_i + v_i dt - s'(a)| < d ],

with the particles moved by the filter's motion model without process noise (reflected at the
walls as the filter does) and ``s'(a)`` the seeker after the action (``sim.world.seeker_step``).
Before the next bearing arrives this is the posterior mass's expectation (by the tower rule the
posterior probability of a region, averaged over the predictive distribution of the next
bearing, is its predicted probability), up to the filter's process noise, which the shield
leaves out so that its check is deterministic. It reads the particles only, never the true
target.

An action with ``m(a) > threshold`` is replaced by the best safe action:

- discrete: the highest-scoring safe action when the policy wrote scores (``score_key``,
  default ``"action_value"``: a DQN's Q-values, the tree planner's root values; non-finite
  scores, such as unvisited tree actions, do not count), else the safe heading closest to the
  chosen one (the null action last, and a null action chosen counts as
  the seeker's current heading);
- continuous: the safe heading (at full speed) closest to the action's heading, from the
  ``n_headings`` headings of the discrete table and the null action;
- when no candidate is safe: the null action or the move straight away from the belief mean,
  whichever has the smaller predicted mass.

With ``mask_key`` set (e.g. ``"action_mask"``) the shield also writes the safe candidates
``bool [*B, n_headings + 1]`` (the headings at full speed, then the null action; the fallback
alone when none is safe) into every observation: in a discrete env they are its actions, for
TorchRL's ``ActionMask`` transform and ``QValueModule(action_mask_key=...)``, so a DQN explores
and acts with the shield on during training; in a continuous env they are what
``safe_projection`` reads to project a velocity onto the safe set.

This module is the shield's one home: the rule (``SafetyShield``; its numba backend is
``kernels.shield``), its settings (``ShieldConfig``, the ``task.shield`` section of a training
config, validated by ``check_shield`` alone), its construction (``make_shield``), its place in a
transform stack (``shield_stack``) and its TorchRL wiring for collection (``ShieldActions``,
``ShieldedEnv``, ``shielded_collection_policy``). With a learner:

- ``"mask"`` mode (discrete learners): the shield writes ``MASK_KEY`` into every observation,
  torchrl's ``ActionMask`` puts it on the action spec (the warm-up random actions are drawn from
  the safe ones) and the learner's ``QValueModule`` / actor read it, so every collected action is
  one the mask allows;
- ``"replace"`` mode (any learner): ``ShieldActions`` runs the rule after the policy and its
  exploration, and ``ShieldedEnv.rand_action`` after the warm-up random actions, so the replay
  buffer holds the action the env executed (the env's own shield then finds nothing to replace);
- ``"project"`` mode (continuous learners that learn through the shield, ``csac``): replace mode
  at collection and evaluation, and the safe candidates in every observation (and so in the
  replay buffer), through which the learner's critics read every action (``safe_projection``,
  straight through), so the actor's loss and the targets value only actions the shield lets run,
  the ones the critics have data for (``algorithms.csac``).

The shield's distance is ``distance_m`` (``ShieldConfig.distance_m``, ``SafetyShield(...,
distance_m=)``), its own ``d``, apart from the world's ``safe_distance_m`` that the reward and the
near-collision metric use; configs and policy files that name it ``safe_distance_m`` still load.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.envs import Compose, Transform, TransformedEnv

from bearingrl._compat import Binary, Composite
from bearingrl.config import EnvConfig
from bearingrl.envs.radiolocation import discrete_directions
from bearingrl.sim.belief import inside_distance
from bearingrl.sim.emitters import state_batch_shape
from bearingrl.sim.world import reflect_in_domain, seeker_step
from bearingrl.validation import check, check_bool, check_choice, is_number

STATE_KEYS = (("state", "particles"), ("state", "weights"), ("state", "seeker"))
SHIELD_MODES = ("mask", "replace", "project")
MASK_KEY = "action_mask"  # where the mask mode's safe-action mask is, bool [*B, A]


def check_shield(threshold: Any, distance_m: Any, domain_size_m: float | None = None, where: str = "ShieldConfig"):
    """The shield's values, checked in one place: ``threshold`` in [0, 1), ``distance_m`` null or
    a number > 0 (below ``domain_size_m`` when the world is known). ``ValueError`` naming
    ``<where>.threshold`` / ``<where>.distance_m`` and the allowed range."""
    check(is_number(threshold) and 0 <= threshold < 1, f"{where}.threshold", "in [0, 1)", threshold)
    if domain_size_m is None:
        ok = distance_m is None or (is_number(distance_m) and distance_m > 0)
        check(ok, f"{where}.distance_m", "null or a number > 0", distance_m)
    else:
        ok = distance_m is None or (is_number(distance_m) and 0 < distance_m < domain_size_m)
        check(ok, f"{where}.distance_m", f"null or in (0, domain_size_m={domain_size_m:g})", distance_m)


@dataclass
class ShieldConfig:
    """The safety shield during training and evaluation (``task.shield``; docs/training.md,
    "Training with the shield").

    ``mode``: ``"mask"`` (discrete learners only: the env writes the safe-action mask
    ``MASK_KEY`` and the greedy action, the exploration and the warm-up random actions all keep
    to it), ``"replace"`` (any learner: the shield replaces an unsafe action after the policy
    and its exploration; the replay buffer holds the executed action) or ``"project"`` (a
    continuous learner that learns through the shield, ``csac``: replace, plus the safe
    candidates in the observation, through which its critics read every action; module
    docstring). ``threshold``: the largest predicted collision mass an action may have;
    ``distance_m``: the shield's ``d`` (null: the world's ``env.safe_distance_m``;
    ``safe_distance_m``, its older name, still loads).
    """

    enabled: bool = False
    mode: str = "replace"
    threshold: float = 0.05
    distance_m: float | None = None
    # older name -> field, read by ``config.from_dict`` (configs and policy files saved before)
    RENAMED_FIELDS: ClassVar[dict[str, str]] = {"safe_distance_m": "distance_m"}

    def __post_init__(self) -> None:
        check_bool("ShieldConfig.enabled", self.enabled)
        check_choice("ShieldConfig.mode", self.mode, SHIELD_MODES)
        check_shield(self.threshold, self.distance_m)

    @property
    def mask_key(self) -> str | None:
        """``MASK_KEY`` when the shield is on in mask or project mode (it writes the mask), else ``None``."""
        return MASK_KEY if self.enabled and self.mode in ("mask", "project") else None


def _fused_kernels() -> bool:
    """Whether numba imports (the fused kernels run); cached after the first call."""
    global _FUSED_OK
    if _FUSED_OK is None:
        try:
            import bearingrl.kernels.shield  # noqa: F401
        except ImportError:
            _FUSED_OK = False
        else:
            _FUSED_OK = True
    return _FUSED_OK


_FUSED_OK: bool | None = None


def predicted_collision_mass(
    particles: torch.Tensor,
    weights: torch.Tensor,
    seeker: torch.Tensor,
    velocities: torch.Tensor,
    config: EnvConfig,
) -> torch.Tensor:
    """Predicted mass within ``d`` of the moved seeker, per candidate velocity.

    ``particles [B, N, 4]``, ``weights [B, N]`` (sum to one), ``seeker [B, 3]``, commanded
    ``velocities [B, C, 2]`` (m/s, (n, e)) -> ``[B, C]``. In a world with ``backend="fused"``
    (on the CPU, numba importable) one numba kernel computes it (``kernels.shield``: the same
    quantity to float32 rounding, skipping the particles no candidate can reach).
    """
    batch, c, _ = velocities.shape
    size = config.domain_size_m
    pos, _ = reflect_in_domain(
        particles[..., 0:2] + particles[..., 2:4] * config.dt_s, particles[..., 2:4], size
    )  # [B, N, 2]
    max_turn = None if config.max_turn_deg is None else math.radians(config.max_turn_deg)
    moved = seeker_step(seeker.repeat_interleave(c, 0), velocities.reshape(-1, 2), config.dt_s, size, max_turn)
    moved = moved.view(batch, c, 3)
    if config.backend == "fused" and particles.device.type == "cpu" and _fused_kernels():
        from bearingrl.kernels.shield import collision_mass

        return collision_mass(particles, weights, seeker, moved, config.dt_s, size, config.safe_distance_m)
    # squared distances [B, C, N] from the two coordinates separately: the same floats as the
    # sum over a size-2 axis, with no [B, C, N, 2] temporary (faster: docs/performance.md)
    inside = inside_distance(pos[:, None, :, 0] - moved[:, :, None, 0], pos[:, None, :, 1] - moved[:, :, None, 1],
                             config.safe_distance_m)  # fmt: skip
    return inside.mul_(weights[:, None, :]).sum(-1)


def _angle_gap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a - b + math.pi, 2.0 * math.pi).sub_(math.pi).abs_()


def closest_safe(
    headings: torch.Tensor, own_heading: torch.Tensor, safe: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The shield's replacement among the candidates: ``(index of the safe candidate closest in
    heading to ``own_heading [*B]`` (the null action last, after every heading) ``[*B]``, the
    heading gaps ``[*B, n]``)``, for ``headings [n]`` and ``safe bool [*B, n + 1]``."""
    gap = _angle_gap(headings, own_heading[..., None])  # [*B, n]
    ranked = torch.cat((gap, torch.full_like(gap[..., :1], 4.0)), -1)  # 4 rad: beyond any gap
    return torch.where(safe, -ranked, -math.inf).argmax(-1), gap


class SafetyShield(Transform):
    """Replace an action whose predicted collision mass exceeds ``threshold`` (module docstring).

    Args:
        config: the env's config (``action_space``, ``n_headings``, speeds, ``dt_s``, ``d``).
        threshold: the largest predicted collision mass an action may have, in [0, 1).
        distance_m: the shield's ``d``; default: the config's ``safe_distance_m``
            (``safe_distance_m=``, its older name, is accepted with a ``DeprecationWarning``).
        score_key: where a discrete policy's per-action scores ``[*B, A]`` are (used if present).
        mask_key: if set, write the safe candidates (``n_headings`` headings, then the null
            action) there in every observation.

    Reads ``("state", "particles")``, ``("state", "weights")``, ``("state", "seeker")`` and
    ``"action"``; counts ``decisions`` and ``interventions`` (replaced actions) since creation,
    and keeps which actions its last call replaced (``last_replaced``, bool, flat).
    ``SafetyShield.from_config(env_config, shield_config)`` builds the one a ``ShieldConfig``
    describes.
    """

    def __init__(
        self,
        config: EnvConfig,
        threshold: float = 0.05,
        distance_m: float | None = None,
        score_key: str = "action_value",
        mask_key: str | None = None,
        *,
        safe_distance_m: float | None = None,
    ):
        if safe_distance_m is not None:
            if distance_m is not None:
                raise ValueError(
                    "SafetyShield: give distance_m, not both distance_m and safe_distance_m (its old name)"
                )
            warnings.warn("SafetyShield(safe_distance_m=) is now distance_m=", DeprecationWarning, stacklevel=2)
            distance_m = safe_distance_m
        check_shield(threshold, distance_m, config.domain_size_m, "SafetyShield")
        if distance_m is not None:
            config = dataclasses.replace(config, safe_distance_m=float(distance_m))
        super().__init__(in_keys=[], out_keys=[] if mask_key is None else [mask_key])
        self.config = config
        self.threshold = float(threshold)
        self.score_key = score_key
        self.mask_key = mask_key
        self.unit_directions = discrete_directions(config.n_headings)  # [A, 2], null last
        self.headings = torch.arange(config.n_headings, dtype=torch.float32) * (2.0 * math.pi / config.n_headings)
        self.decisions = 0
        self.interventions = 0
        self.last_replaced: torch.Tensor | None = None  # bool [B]: which actions the last call replaced

    @classmethod
    def from_config(cls, env_config: EnvConfig, shield: ShieldConfig) -> SafetyShield:
        """The shield ``shield`` describes in the world ``env_config`` (on or off alike; see
        ``make_shield`` for ``None`` when it is off); in mask mode it also writes ``MASK_KEY``."""
        mask = MASK_KEY if shield.mode in ("mask", "project") else None
        return cls(env_config, threshold=shield.threshold, distance_m=shield.distance_m, mask_key=mask)

    # ------------------------------------------------------------------ the rule

    def candidate_masses(self, particles, weights, seeker) -> torch.Tensor:
        """Predicted collision mass of every discrete candidate (headings at full speed, then
        the null action): ``[B, N, 4], [B, N], [B, 3] -> [B, A]``."""
        velocities = (self.unit_directions * self.config.seeker_speed_mps).to(particles.device)
        return predicted_collision_mass(
            particles, weights, seeker, velocities.expand(seeker.shape[0], -1, -1), self.config
        )

    def _fallback(self, particles, weights, seeker, masses) -> tuple[torch.Tensor, torch.Tensor]:
        """The null action or the move away from the belief mean, whichever is predicted safer:
        ``(heading index [B] with n_headings = null, unit velocity [B, 2])``."""
        mean = (particles[..., 0:2] * weights[..., None]).sum(1)  # [B, 2]
        if self.config.n_emitters > 1:  # the emitters' set: its weights sum to K
            mean = mean / self.config.n_emitters
        away = seeker[:, 0:2] - mean
        away = away / away.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        away_mass = predicted_collision_mass(
            particles, weights, seeker, (away * self.config.seeker_speed_mps)[:, None], self.config
        )[:, 0]
        n = self.config.n_headings
        away_index = _angle_gap(self.headings.to(seeker.device)[None], torch.atan2(away[:, 1], away[:, 0])[:, None])
        away_index = away_index.argmin(-1)
        use_null = masses[:, n] <= away_mass
        index = torch.where(use_null, torch.full_like(away_index, n), away_index)
        velocity = torch.where(use_null[:, None], torch.zeros_like(away), away)
        return index, velocity

    def safe_mask(self, particles, weights, seeker) -> torch.Tensor:
        """Discrete safe actions ``bool [B, A]``; where none is safe, the fallback alone."""
        masses = self.candidate_masses(particles, weights, seeker)
        safe = masses <= self.threshold
        index, _ = self._fallback(particles, weights, seeker, masses)
        none = ~safe.any(-1)
        return torch.where(none[:, None], torch.nn.functional.one_hot(index, safe.shape[-1]).bool(), safe)

    def shield(
        self,
        particles: torch.Tensor,
        weights: torch.Tensor,
        seeker: torch.Tensor,
        action: torch.Tensor,
        scores: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The shielded actions and which were replaced, for flat batches: ``particles [B, N, 4]``,
        ``weights [B, N]``, ``seeker [B, 3]``, ``action`` (``int64 [B]`` or ``[B, 2]``),
        ``scores [B, A]`` or None -> ``(action, replaced bool [B])``."""
        cfg = self.config
        n = cfg.n_headings
        masses = self.candidate_masses(particles, weights, seeker)  # [B, A]
        safe = masses <= self.threshold
        any_safe = safe.any(-1)
        headings = self.headings.to(seeker.device)
        fallback_index, fallback_velocity = self._fallback(particles, weights, seeker, masses)
        if cfg.action_space == "discrete":
            action = action.reshape(-1).long()
            own_mass = masses.gather(1, action[:, None])[:, 0]
            own_heading = torch.where(action < n, headings[action.clamp(max=n - 1)], seeker[:, 2])
            replacement, _ = closest_safe(headings, own_heading, safe)
            if scores is not None:  # the best safe score; by heading where no safe action has a finite one
                scored = torch.where(safe & torch.isfinite(scores), scores.float(), -math.inf)
                has_score = torch.isfinite(scored).any(-1)
                replacement = torch.where(has_score, scored.argmax(-1), replacement)
            replacement = torch.where(any_safe, replacement, fallback_index)
            replaced = own_mass > self.threshold
            return torch.where(replaced, replacement, action), replaced
        velocity = action * (cfg.seeker_speed_mps / action.norm(dim=-1, keepdim=True).clamp_min(1.0))
        own_mass = predicted_collision_mass(particles, weights, seeker, velocity[:, None], cfg)[:, 0]
        moving = action.abs().amax(-1) > 0
        own_heading = torch.where(moving, torch.atan2(action[:, 1], action[:, 0]), seeker[:, 2])
        choice, _ = closest_safe(headings, own_heading, safe)
        replacement = torch.where(
            any_safe[:, None], self.unit_directions.to(action.device)[choice], fallback_velocity
        ).to(action.dtype)
        replaced = own_mass > self.threshold
        return torch.where(replaced[:, None], replacement, action), replaced

    # ------------------------------------------------------------------ transform plumbing

    def _state(self, tensordict: TensorDictBase):
        values = [tensordict.get(key, None) for key in STATE_KEYS]
        if any(v is None for v in values):
            raise KeyError(
                "SafetyShield reads the particles: build the env with RadiolocationEnv(..., emit_state=True) "
                f"so the TensorDict holds {list(STATE_KEYS)}"
            )
        particles, weights, seeker = values
        k = self.config.n_emitters
        batch_shape = state_batch_shape(weights, k)
        # K emitters: their particles as one set of K * N whose weights sum to K, so a candidate's
        # mass is the expected number of emitters within d (a bound on the chance of any).
        n = weights.shape[-1] * k
        return particles.reshape(-1, n, 4), weights.reshape(-1, n), seeker.reshape(-1, 3), batch_shape

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.apply(tensordict)

    def apply(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Shield ``tensordict["action"]`` in place (a TensorDict holding the state keys, as an
        env with ``emit_state=True`` writes them); returns ``tensordict``. The transform's
        inverse pass is this rule on the env's copy; a module after a policy may call it so
        that the recorded action is the executed one."""
        action = tensordict.get("action", None)
        if action is None:
            return tensordict
        particles, weights, seeker, batch_shape = self._state(tensordict)
        scores = tensordict.get(self.score_key, None) if self.config.action_space == "discrete" else None
        if scores is not None:
            scores = scores.reshape(-1, scores.shape[-1])
            if scores.shape[-1] != self.config.n_actions:
                scores = None
        flat = action.reshape(-1) if self.config.action_space == "discrete" else action.reshape(-1, 2)
        shielded, replaced = self.shield(particles, weights, seeker, flat, scores)
        self.decisions += replaced.numel()
        self.interventions += int(replaced.sum())
        self.last_replaced = replaced
        tensordict.set("action", shielded.reshape(action.shape).to(action.dtype))
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.mask_key is not None:
            particles, weights, seeker, batch_shape = self._state(next_tensordict)
            mask = self.safe_mask(particles, weights, seeker).reshape(*batch_shape, -1)
            next_tensordict.set(self.mask_key, mask)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.mask_key is not None:
            shape = (*observation_spec.shape, self.config.n_actions)
            observation_spec[self.mask_key] = Binary(
                n=self.config.n_actions, shape=shape, dtype=torch.bool, device=observation_spec.device
            )
        return observation_spec

    def __repr__(self) -> str:
        return f"SafetyShield(threshold={self.threshold}, d={self.config.safe_distance_m}, mask_key={self.mask_key!r})"


def safe_projection(action: torch.Tensor, safe: torch.Tensor) -> torch.Tensor:
    """The continuous shield's replacement rule read from a stored mask of safe candidates: an
    action ``[*B, 2]`` whose nearest heading (the null action for a zero action) is safe in
    ``safe`` (``bool [*B, n_headings + 1]``, as the shield writes it) is kept; any other becomes
    the unit velocity of the safe candidate closest in heading (the null action last), as
    ``SafetyShield.shield`` replaces it. The mask is the shield's verdict at full speed per
    heading, so this is the rule to the resolution of the headings (the env's shield decides on
    the action's own velocity). Differentiable nowhere it matters: callers detach it."""
    n = safe.shape[-1] - 1
    headings = torch.arange(n, dtype=action.dtype, device=action.device) * (2.0 * math.pi / n)
    units = discrete_directions(n).to(device=action.device, dtype=action.dtype)  # [n + 1, 2]
    moving = action.abs().amax(-1) > 0
    choice, gap = closest_safe(headings, torch.atan2(action[..., 1], action[..., 0]), safe)
    nearest = torch.where(moving, gap.argmin(-1), torch.full_like(choice, n))
    keep = safe.gather(-1, nearest[..., None])[..., 0]
    return torch.where(keep[..., None], action, units[choice])


# ---------------------------------------------------------------------- construction and wiring


def make_shield(env_config: EnvConfig, shield: ShieldConfig) -> SafetyShield | None:
    """The ``SafetyShield`` a ``ShieldConfig`` describes, ``None`` when it is off."""
    return SafetyShield.from_config(env_config, shield) if shield.enabled else None


def shield_stack(below: Transform | list | None, shield: SafetyShield, action_mask: bool = False) -> list[Transform]:
    """The one way a shield enters a transform stack: the transforms ``below`` (a transform, a
    ``Compose`` or a list, flattened: a transform that reads the env under it, as the sensor
    features do, cannot find it from inside a nested ``Compose`` that comes first), then the
    shield, then (``action_mask``, mask mode) TorchRL's ``ActionMask`` on its mask. A list, for
    the caller's ``Compose``."""
    parts: list[Transform] = []
    for part in below if isinstance(below, list) else ([] if below is None else [below]):
        parts.extend(part.transforms if isinstance(part, Compose) else [part])
    parts.append(shield)
    if action_mask and shield.mask_key is not None and shield.config.action_space == "discrete":
        from torchrl.envs import ActionMask

        parts.append(ActionMask(mask_key=shield.mask_key))
    return parts


class ShieldActions(TensorDictModuleBase):
    """The shield's rule as a module after a policy: replaces ``"action"`` in place where it is
    unsafe (``SafetyShield.apply``), so a collector records the action the env executes. Reads
    the state keys of an env built with ``emit_state=True``."""

    def __init__(self, shield: SafetyShield):
        super().__init__()
        self.shield = shield
        self.in_keys = [*STATE_KEYS, "action"]
        self.out_keys = ["action"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.shield.apply(tensordict)


def shielded_collection_policy(policy: TensorDictModuleBase, env_config: EnvConfig, shield: ShieldConfig) -> Any:
    """``policy`` followed by ``ShieldActions`` in replace and project mode; ``policy`` unchanged
    otherwise (off, or mask mode, where the policy keeps to the mask itself)."""
    if not shield.enabled or shield.mode == "mask":
        return policy
    return TensorDictSequential(policy, ShieldActions(SafetyShield.from_config(env_config, shield)))


class ShieldedEnv(TransformedEnv):
    """A ``TransformedEnv`` whose ``rand_action`` (the collector's warm-up frames) passes the
    random action through the ``SafetyShield`` in its transforms, so the recorded random action
    is the executed one. With ``ActionMask`` in the stack the random action is already drawn
    from the safe ones and the shield leaves it as it is."""

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        out = super().rand_action(tensordict)
        parts = getattr(self.transform, "transforms", [self.transform])
        shields = [t for t in parts if isinstance(t, SafetyShield)]
        return shields[0].apply(out) if shields else out


__all__ = [
    "MASK_KEY",
    "SHIELD_MODES",
    "STATE_KEYS",
    "SafetyShield",
    "ShieldActions",
    "ShieldConfig",
    "ShieldedEnv",
    "check_shield",
    "make_shield",
    "predicted_collision_mass",
    "safe_projection",
    "shield_stack",
    "shielded_collection_policy",
]
