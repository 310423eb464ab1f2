"""Observation features for the radiolocation env, as TorchRL transforms selected by a config.

- ``BeliefMeanCovariance`` writes ``"belief_features"`` ``[*B, 11]``: the belief mean, spread and
  the mean's offset in the seeker's frame, all scaled to O(1) (see ``FEATURE_NAMES``).
- ``EgocentricBelief`` writes ``"belief_ego"`` ``[*B, m_obs, m_obs]``: the belief histogram
  resampled in the seeker's frame (row axis = forward, column axis = right, the seeker at the
  centre), so the same picture means the same manoeuvre wherever the seeker is.
- ``ParticleSubsample`` writes ``"particle_set"`` ``[*B, M, 4]``: M particles drawn from the
  belief by deterministic systematic resampling, each as its offset and velocity in the seeker's
  frame (forward, right), for set encoders (``ModelConfig.grid_encoder = "set"``).
- ``FilterParameters`` writes ``"filter_params"`` ``[*B, 3]``: what the filter of each env's
  episode assumes (its bearing noise, prior speed range and sensor), the input a policy needs to act
  across randomized worlds (``EnvConfig.randomize``).
- ``SensorType`` writes ``"sensor_type"`` ``[*B, 1]``: 1.0 where the episode's sensor is the
  boolean front/back one (``filter_params``'s last column alone), for policies trained on a
  sensor mix that should not read the noise and speed columns.
- ``GreedyScores`` writes ``"greedy_scores"`` ``[*B, A]``: the greedy planner's expected eq. 10
  reward of each of the ``A = n_headings + 1`` discrete actions (the mean over emitters), centred
  on their mean over actions and divided by ``GREEDY_SCORE_UNIT``: the one-step look-ahead as an
  input, so a learner starts from what greedy knows and learns what it does not.
- Frame stacking (``frame_stack = K > 1``) uses torchrl's ``CatFrames``: the grid becomes
  ``[*B, K, m_obs, m_obs]`` (oldest first) and vector keys ``[*B, K * D]``.

``make_observation_transform(features, env_config)`` builds the stack and
``observation_keys(features)`` says which keys a network reads. Angles follow docs/model.md,
section 1: headings east of north, positions (n, e).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.envs.transforms import CatFrames, Compose, Transform, UnsqueezeTransform

from bearingrl._compat import Unbounded
from bearingrl.config import OMIT_WHEN_FALSE, EnvConfig
from bearingrl.sim.emitters import to_rows
from bearingrl.sim.filter import systematic_indices
from bearingrl.sim.lookahead import OneStepLookahead
from bearingrl.sim.randomize import FILTER_PARAMETER_NAMES

MAX_PARTICLE_SET = 1024
GREEDY_SCORES_KEY = "greedy_scores"  # the observation key GreedyScores writes (a prior reads it too)
GREEDY_SCORE_UNIT = 0.01  # eq. 10 reward per step; the actions' scores spread by 0.002-0.05 (std)
GREEDY_SCORE_CLIP = 10.0  # |centred score / unit| at most this
FEATURE_NAMES = (
    "mean_n/L",
    "mean_e/L",
    "mean_vn/v",
    "mean_ve/v",
    "std_n/L",
    "std_e/L",
    "corr_ne",
    "std_vn/v",
    "std_ve/v",
    "offset_forward/L",
    "offset_right/L",
)


@dataclass
class FeaturesConfig:
    """Which observation features the agent sees (radiolocation tasks only).

    ``mean_cov`` adds ``"belief_features"``; ``egocentric`` makes the network read
    ``"belief_ego"`` instead of ``"belief"``; ``filter_params`` adds ``"filter_params"`` (the
    filter's assumed noise, speed range and sensor); ``sensor_type`` adds ``"sensor_type"``
    (the sensor alone); ``particle_set = M > 0`` makes the network read
    ``"particle_set"`` (M particles of the belief, ``ParticleSubsample``) in place of a grid;
    ``frame_stack`` stacks the last K observations; ``greedy_scores`` adds ``"greedy_scores"``
    (the greedy planner's expected reward of each discrete action, ``GreedyScores``), with
    ``greedy_scores_per_emitter`` each emitter's instead of their mean.
    """

    mean_cov: bool = False
    egocentric: bool = False
    frame_stack: int = 1
    filter_params: bool = False
    particle_set: int = 0  # M particles for a set encoder; 0 = off
    sensor_type: bool = False
    greedy_scores: bool = field(default=False, metadata=OMIT_WHEN_FALSE)  # left out of configs while off
    greedy_scores_per_emitter: bool = field(default=False, metadata=OMIT_WHEN_FALSE)

    def __post_init__(self) -> None:
        for name in (
            "mean_cov",
            "egocentric",
            "filter_params",
            "sensor_type",
            "greedy_scores",
            "greedy_scores_per_emitter",
        ):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"FeaturesConfig.{name} must be true or false, got {getattr(self, name)!r}")
        k = self.frame_stack
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= 16:
            raise ValueError(f"FeaturesConfig.frame_stack must be an integer in [1, 16], got {k!r}")
        m = self.particle_set
        if not isinstance(m, int) or isinstance(m, bool) or not 0 <= m <= MAX_PARTICLE_SET:
            raise ValueError(
                f"FeaturesConfig.particle_set must be 0 (off) or an integer in [1, {MAX_PARTICLE_SET}], got {m!r}"
            )
        if m and self.egocentric:
            raise ValueError(
                "FeaturesConfig.particle_set > 0 replaces the grid, so egocentric must be false; "
                f"got particle_set={m}, egocentric=true"
            )
        if m and k > 1:
            raise ValueError(f"FeaturesConfig.particle_set > 0 needs frame_stack = 1, got frame_stack={k}")
        if self.greedy_scores_per_emitter and not self.greedy_scores:
            raise ValueError(
                "FeaturesConfig.greedy_scores_per_emitter needs greedy_scores: true, got greedy_scores: false"
            )


def observation_keys(features: FeaturesConfig) -> tuple[str, list[str]]:
    """``(grid_key, vector_keys)`` a network reads for these features; the "grid" is the
    particle set ``"particle_set"`` ``[M, 4]`` when ``features.particle_set > 0``."""
    grid = "particle_set" if features.particle_set else "belief_ego" if features.egocentric else "belief"
    vectors = ["seeker"] + (["belief_features"] if features.mean_cov else [])
    vectors += ["filter_params"] if features.filter_params else []
    vectors += ["sensor_type"] if features.sensor_type else []
    vectors += [GREEDY_SCORES_KEY] if features.greedy_scores else []
    return grid, vectors


def seeker_frame(
    n: torch.Tensor, e: torch.Tensor, sin_h: torch.Tensor, cos_h: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """A (north, east) vector in the seeker's frame: ``(forward, right)`` for heading ``h``."""
    return n * cos_h + e * sin_h, -n * sin_h + e * cos_h


def mean_cov_features(
    particles: torch.Tensor,
    weights: torch.Tensor | None,
    seeker_obs: torch.Tensor,
    domain_size_m: float,
    speed_ref: float,
) -> torch.Tensor:
    """The 11 ``FEATURE_NAMES`` from particles ``[S, N, 4]`` (weights ``[S, N]`` or None) and the
    ``"seeker"`` observation ``[S, 4]`` = ``[n/L, e/L, sin h, cos h]``. Returns ``[S, 11]``."""
    n = particles.shape[-2]
    w = (
        torch.full(particles.shape[:-1], 1.0 / n, dtype=particles.dtype, device=particles.device)
        if weights is None
        else weights
    )
    mean = (particles * w.unsqueeze(-1)).sum(-2)  # [S, 4]
    centred = particles - mean.unsqueeze(-2)
    var = (centred.square() * w.unsqueeze(-1)).sum(-2)  # [S, 4]
    std = var.clamp_min(0.0).sqrt()
    cov_ne = (centred[..., 0] * centred[..., 1] * w).sum(-1)
    corr = cov_ne / (std[..., 0] * std[..., 1]).clamp_min(1e-6)
    size = domain_size_m
    rel_n = mean[..., 0] / size - seeker_obs[..., 0]
    rel_e = mean[..., 1] / size - seeker_obs[..., 1]
    forward, right = seeker_frame(rel_n, rel_e, seeker_obs[..., 2], seeker_obs[..., 3])
    return torch.stack(
        (
            mean[..., 0] / size,
            mean[..., 1] / size,
            mean[..., 2] / speed_ref,
            mean[..., 3] / speed_ref,
            std[..., 0] / size,
            std[..., 1] / size,
            corr.clamp(-1.0, 1.0),
            std[..., 2] / speed_ref,
            std[..., 3] / speed_ref,
            forward,
            right,
        ),
        dim=-1,
    )


def feature_scales(env_config: EnvConfig) -> tuple[float, float]:
    """``(L, v_ref)``: the domain size and the prior's speed range (at least 0.1 m/s) that
    positions and velocities of the belief features are divided by."""
    vmax = env_config.target_speed_max_mps or 1.25 * env_config.target_speed_mps
    return float(env_config.domain_size_m), max(float(vmax), 0.1)


class _VectorFeature(Transform):
    """A transform that adds one flat float vector ``[*B, width]`` next to ``"seeker"`` at every
    step and reset (``_call`` computes it)."""

    width: int

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        seeker = observation_spec["seeker"]
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*seeker.shape[:-1], self.width), dtype=torch.float32, device=seeker.device
        )
        return observation_spec


class BeliefMeanCovariance(_VectorFeature):
    """Adds ``"belief_features"`` ``[*B, 11]`` (``FEATURE_NAMES``) computed from the particles;
    with ``K = env_config.n_emitters`` emitters ``[*B, 11 K]``, emitter 0's eleven first.

    The particles come from ``("state", "particles")`` when the env emits them, otherwise from
    the base ``RadiolocationEnv``'s current ``sim_state``; the belief is not privileged (the
    true target is never read).
    """

    def __init__(self, env_config: EnvConfig, out_key: str = "belief_features"):
        super().__init__(in_keys=["seeker"], out_keys=[out_key])
        self.domain_size_m, self.speed_ref = feature_scales(env_config)
        self.k = env_config.n_emitters
        self.width = len(FEATURE_NAMES) * self.k

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        seeker = next_tensordict.get("seeker")
        particles, weights = belief_particles(self, next_tensordict)  # one row per emitter
        rows = to_rows(seeker.reshape(-1, 4), self.k)
        feats = mean_cov_features(particles, weights, rows, self.domain_size_m, self.speed_ref)
        next_tensordict.set(self.out_keys[0], feats.reshape(*seeker.shape[:-1], self.width))
        return next_tensordict


def belief_particles(transform: Transform, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The belief's particles ``[S, N, 4]`` and weights ``[S, N]`` (None = uniform): from
    ``("state", "particles")`` when ``td`` has them, otherwise from the base env's ``sim_state``."""
    if ("state", "particles") in td.keys(True):
        particles = td.get(("state", "particles"))
        weights = td.get(("state", "weights"), None)
        flat_w = None if weights is None else weights.reshape(-1, weights.shape[-1])
        return particles.reshape(-1, *particles.shape[-2:]), flat_w
    who = f"{type(transform).__name__} (without ('state', 'particles') keys)"
    state = base_radiolocation_env(transform, who).sim_state
    particles = state.particles.permute(1, 2, 0)  # [B, N, 4]
    weights = None if state.logw is None else torch.softmax(state.logw, -1)
    return particles, weights


def base_radiolocation_env(transform: Transform, who: str):
    """The ``RadiolocationEnv`` under ``transform``; a ``RuntimeError`` saying where the
    transform must go when there is none (over a ``SerialEnv``/``ParallelEnv`` of them, say)."""
    from bearingrl.envs.radiolocation import RadiolocationEnv

    parent = transform.parent
    base = getattr(parent, "base_env", parent)
    if isinstance(base, RadiolocationEnv):
        return base
    found = "nothing" if base is None else type(base).__name__
    raise RuntimeError(
        f"{who} reads the particles of the RadiolocationEnv right below it, and found {found}. Over a "
        "SerialEnv or ParallelEnv, put the transform inside each env: SerialEnv(n, lambda: "
        "TransformedEnv(RadiolocationEnv(config), transform)); or build the envs with emit_state=True, "
        "so that the particles travel in the TensorDict (('state', 'particles')) and the transform reads them there. "
        "One RadiolocationEnv(batch_size=[n]) is the batched env and needs neither."
    )


class FilterParameters(_VectorFeature):
    """Adds ``"filter_params"`` ``[*B, 3]``: the base env's ``filter_parameters`` (the filter's
    assumed bearing noise / 10 deg, prior speed range / 5 m/s and 1.0 where its sensor is the
    front/back one, for each env's episode). Not privileged: the filter's settings are the
    agent's own; the true noise is never read. ``columns`` keeps some of them
    (``SensorType``: the last alone)."""

    def __init__(self, out_key: str = "filter_params", columns: slice = slice(None)):
        super().__init__(in_keys=["seeker"], out_keys=[out_key])
        self.columns = columns
        self.width = len(FILTER_PARAMETER_NAMES[columns])

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        values = base_radiolocation_env(self, type(self).__name__).filter_parameters[..., self.columns]
        seeker = next_tensordict.get("seeker")
        next_tensordict.set(self.out_keys[0], values.reshape(*seeker.shape[:-1], self.width).to(seeker.dtype))
        return next_tensordict


class SensorType(FilterParameters):
    """Adds ``"sensor_type"`` ``[*B, 1]``: 1.0 where the base env's episode has the front/back
    sensor, 0.0 with the bearing one (the last column of ``filter_parameters``)."""

    def __init__(self, out_key: str = "sensor_type"):
        super().__init__(out_key, columns=slice(-1, None))


class GreedyScores(_VectorFeature):
    """Adds ``"greedy_scores"`` ``[*B, A]``: the greedy planner's expected eq. 10 reward of each
    of its ``A`` discrete actions (``sim.lookahead.OneStepLookahead``, the mean over emitters), minus their mean
    over actions, divided by ``GREEDY_SCORE_UNIT`` and clipped to ``GREEDY_SCORE_CLIP``. With
    ``per_emitter`` and ``K`` emitters: ``[*B, K A]``, each emitter's expected reward (emitter 0's
    ``A`` first), each centred over the actions, so a policy can weigh the emitters itself.

    Not privileged: greedy reads the belief and the seeker only. Its Monte Carlo draws come from
    its own generator, seeded with ``seed`` before every call, so the feature is a function of
    the belief and the batch (the env's noise stream is never touched, an episode's features do
    not depend on what came before, and a resumed run sees the same numbers). The particles come
    from ``("state", ...)`` when the env emits them, otherwise from the base env's ``sim_state``.
    """

    def __init__(
        self,
        env_config: EnvConfig,
        samples: int = 4,
        seed: int = 0,
        per_emitter: bool = False,
        out_key: str = GREEDY_SCORES_KEY,
    ):
        super().__init__(in_keys=["seeker"], out_keys=[out_key])
        self.k = env_config.n_emitters
        self.seed = int(seed)
        self.lookahead = OneStepLookahead(env_config, samples=samples, seed=self.seed)
        self.per_emitter = bool(per_emitter)
        self.width = self.lookahead.n_actions * (self.k if self.per_emitter else 1)

    def _rows(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The belief as planner rows: ``particles [R, N, 4]``, ``weights [R, N]``, ``seeker [R, 3]``
        with ``R = B K`` (row ``b K + k`` is emitter ``k`` of env ``b``)."""
        if ("state", "particles") in td.keys(True):
            particles, weights = td.get(("state", "particles")), td.get(("state", "weights"))
            n = weights.shape[-1]
            return (
                particles.reshape(-1, n, 4),
                weights.reshape(-1, n),
                to_rows(td.get(("state", "seeker")).reshape(-1, 3), self.k),
            )
        state = base_radiolocation_env(self, f"{type(self).__name__} (without ('state', 'particles') keys)").sim_state
        n = state.particles.shape[-1]
        weights = torch.full_like(state.particles[0], 1.0 / n) if state.logw is None else torch.softmax(state.logw, -1)
        return state.particles.permute(1, 2, 0), weights, state.seeker

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        seeker = next_tensordict.get("seeker")
        self.lookahead.set_seed(self.seed)
        with torch.no_grad():
            rows = self.lookahead.expected_rewards(*self._rows(next_tensordict))
        scores = rows.view(-1, self.k, self.lookahead.n_actions)  # [B, K, A]
        if not self.per_emitter:
            scores = scores.mean(1, keepdim=True)
        scores = (
            (scores - scores.mean(-1, keepdim=True))
            .div_(GREEDY_SCORE_UNIT)
            .clamp_(-GREEDY_SCORE_CLIP, GREEDY_SCORE_CLIP)
        )
        next_tensordict.set(self.out_keys[0], scores.reshape(*seeker.shape[:-1], self.width).to(seeker.dtype))
        return next_tensordict


def systematic_subsample(weights: torch.Tensor | None, n_particles: int, m: int, batch: int) -> torch.Tensor:
    """Indices ``[S, m]`` of ``m`` particles drawn by systematic resampling with the fixed
    offset 0.5 (deterministic: no random numbers; ``sim.filter.systematic_indices`` in float64).
    Uniform weights (``None``) give evenly strided indices."""
    if weights is None:
        u = (torch.arange(m, dtype=torch.float64) + 0.5) / m
        return (u * n_particles).to(torch.int64).clamp_(max=n_particles - 1).expand(batch, m)
    half = torch.full((weights.shape[0],), 0.5, dtype=torch.float64, device=weights.device)
    return systematic_indices(weights.to(torch.float64), m, half)


def particle_set_features(
    particles: torch.Tensor, seeker_obs: torch.Tensor, domain_size_m: float, speed_ref: float
) -> torch.Tensor:
    """Particles ``[S, M, 4]`` (n, e, vn, ve) in the seeker's frame: ``[S, M, 4]`` =
    (forward offset / L, right offset / L, forward velocity / v, right velocity / v), with
    ``seeker_obs [S, 4] = [n/L, e/L, sin h, cos h]``."""
    sin_h, cos_h = seeker_obs[:, 2:3], seeker_obs[:, 3:4]
    rel_n = particles[..., 0] / domain_size_m - seeker_obs[:, 0:1]
    rel_e = particles[..., 1] / domain_size_m - seeker_obs[:, 1:2]
    vn, ve = particles[..., 2] / speed_ref, particles[..., 3] / speed_ref
    return torch.stack((*seeker_frame(rel_n, rel_e, sin_h, cos_h), *seeker_frame(vn, ve, sin_h, cos_h)), dim=-1)


class ParticleSubsample(Transform):
    """Adds ``"particle_set"`` ``[*B, M, 4]``: ``M`` particles of the belief (systematic
    resampling with fixed offsets, so the same belief gives the same set) in the seeker's
    frame (``particle_set_features``). Not privileged: the filter's particles only."""

    def __init__(self, m: int, env_config: EnvConfig, out_key: str = "particle_set"):
        super().__init__(in_keys=["seeker"], out_keys=[out_key])
        self.m = int(m)
        self.domain_size_m, self.speed_ref = feature_scales(env_config)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        seeker = next_tensordict.get("seeker")
        particles, weights = belief_particles(self, next_tensordict)
        s, n = particles.shape[0], particles.shape[1]
        idx = systematic_subsample(weights, n, self.m, s).to(particles.device)
        chosen = particles.gather(1, idx.unsqueeze(-1).expand(s, self.m, 4))
        feats = particle_set_features(chosen, seeker.reshape(-1, 4), self.domain_size_m, self.speed_ref)
        next_tensordict.set(self.out_keys[0], feats.reshape(*seeker.shape[:-1], self.m, 4).to(seeker.dtype))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        seeker = observation_spec["seeker"]
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*seeker.shape[:-1], self.m, 4), dtype=torch.float32, device=seeker.device
        )
        return observation_spec


def egocentric_grid(seeker_obs: torch.Tensor, out_bins: int, extent: float) -> torch.Tensor:
    """Sampling grid ``[S, m, m, 2]`` for ``grid_sample`` (x = east, y = north, in [-1, 1]).

    Output row ``i`` is the forward offset, column ``j`` the rightward offset, both spanning
    ``[-extent, extent] * L`` around the seeker (``extent = 1`` shows the whole domain from
    anywhere). ``seeker_obs [S, 4]`` is ``[n/L, e/L, sin h, cos h]``.
    """
    steps = (torch.arange(out_bins, dtype=seeker_obs.dtype, device=seeker_obs.device) + 0.5) / out_bins
    offsets = (2.0 * steps - 1.0) * extent  # in units of L
    fwd = offsets.view(1, -1, 1)  # rows
    right = offsets.view(1, 1, -1)  # columns
    n0, e0 = seeker_obs[:, 0].view(-1, 1, 1), seeker_obs[:, 1].view(-1, 1, 1)
    sin_h, cos_h = seeker_obs[:, 2].view(-1, 1, 1), seeker_obs[:, 3].view(-1, 1, 1)
    # forward unit = (cos h, sin h) in (n, e); right unit = (-sin h, cos h)
    north = n0 + fwd * cos_h - right * sin_h
    east = e0 + fwd * sin_h + right * cos_h
    return torch.stack((2.0 * east - 1.0, 2.0 * north - 1.0), dim=-1)


class EgocentricBelief(Transform):
    """Adds ``"belief_ego"``: ``"belief"`` resampled (bilinear) in the seeker's frame and
    renormalised to sum to one; cells outside the domain are empty."""

    def __init__(self, out_bins: int, extent: float = 1.0, out_key: str = "belief_ego"):
        super().__init__(in_keys=["belief", "seeker"], out_keys=[out_key])
        self.out_bins = int(out_bins)
        self.extent = float(extent)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        belief = next_tensordict.get("belief")
        seeker = next_tensordict.get("seeker")
        lead = belief.shape[:-2]
        grid = egocentric_grid(seeker.reshape(-1, 4), self.out_bins, self.extent)
        img = belief.reshape(-1, 1, *belief.shape[-2:])
        ego = F.grid_sample(img, grid, mode="bilinear", padding_mode="zeros", align_corners=False).squeeze(1)
        mass = ego.sum((-2, -1), keepdim=True)
        ego = torch.where(mass > 0, ego / mass.clamp_min(1e-12), ego)
        next_tensordict.set(self.out_keys[0], ego.reshape(*lead, self.out_bins, self.out_bins))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        belief = observation_spec["belief"]
        observation_spec[self.out_keys[0]] = belief.__class__(
            low=0.0,
            high=1.0,
            shape=(*belief.shape[:-2], self.out_bins, self.out_bins),
            dtype=belief.dtype,
            device=belief.device,
        )
        return observation_spec


def frame_stack_transforms(grid_key: str | None, vector_keys: list[str], k: int) -> list:
    """``CatFrames`` stacking the last ``k`` observations (the grid gets a channel dim first)."""
    if k <= 1:
        return []
    out = []
    if grid_key is not None:
        out += [UnsqueezeTransform(-3, in_keys=[grid_key]), CatFrames(N=k, dim=-3, in_keys=[grid_key])]
    if vector_keys:
        out.append(CatFrames(N=k, dim=-1, in_keys=list(vector_keys)))
    return out


def observation_transforms(features: FeaturesConfig, env_config: EnvConfig) -> list:
    """The observation-feature transforms, in order (empty when no feature is on). With several
    emitters (``env_config.n_emitters > 1``) the belief grids stack as channels and the belief
    features per emitter; ``egocentric``, ``particle_set`` and ``frame_stack`` read one belief
    and raise ``ValueError``."""
    if env_config.n_emitters > 1:
        for name, off in (("egocentric", False), ("particle_set", 0), ("frame_stack", 1)):
            if getattr(features, name) != off:
                raise ValueError(
                    f"FeaturesConfig.{name} must be {off!r} with n_emitters={env_config.n_emitters} "
                    f"(it reads one belief), got {getattr(features, name)!r}"
                )
    parts = []
    if features.mean_cov:
        parts.append(BeliefMeanCovariance(env_config))
    if features.egocentric:
        parts.append(EgocentricBelief(env_config.obs_bins))
    if features.filter_params:
        parts.append(FilterParameters())
    if features.sensor_type:
        parts.append(SensorType())
    if features.particle_set:
        parts.append(ParticleSubsample(features.particle_set, env_config))
    if features.greedy_scores:
        parts.append(GreedyScores(env_config, per_emitter=features.greedy_scores_per_emitter))
    grid, vectors = observation_keys(features)
    parts += frame_stack_transforms(grid, vectors, features.frame_stack)
    return parts


def make_observation_transform(features: FeaturesConfig, env_config: EnvConfig) -> Compose:
    """``observation_transforms`` as one ``Compose`` (empty when no feature is on)."""
    return Compose(*observation_transforms(features, env_config))


__all__ = [
    "FEATURE_NAMES",
    "BeliefMeanCovariance",
    "EgocentricBelief",
    "FeaturesConfig",
    "FilterParameters",
    "GREEDY_SCORES_KEY",
    "GREEDY_SCORE_CLIP",
    "GREEDY_SCORE_UNIT",
    "GreedyScores",
    "MAX_PARTICLE_SET",
    "ParticleSubsample",
    "SensorType",
    "belief_particles",
    "egocentric_grid",
    "feature_scales",
    "frame_stack_transforms",
    "make_observation_transform",
    "mean_cov_features",
    "observation_keys",
    "observation_transforms",
    "particle_set_features",
    "seeker_frame",
    "systematic_subsample",
]
