"""One batched simulator step: seeker and target move, the sensor measures, the filter
updates, and the belief is summarised into reward terms and metrics.

``sim_step`` is the pure reference: all randomness comes in through ``StepNoise``.
``Simulator`` owns the parameters and draws the noise from a ``torch.Generator``.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import replace

import torch

from bearingrl.config import BACKENDS  # the one list, next to the config field that picks one
from bearingrl.sim import belief as B
from bearingrl.sim.emitters import to_rows
from bearingrl.sim.filter import draw_filter_noise, filter_update, predict, sample_prior
from bearingrl.sim.sensors import Sensor
from bearingrl.sim.types import BeliefSummary, SimParams, SimState, StepNoise
from bearingrl.sim.world import (
    null_if_not_finite,
    sample_seeker_start,
    sample_target_start,
    seeker_step,
    target_step,
)


def step_table(state: SimState, summary: BeliefSummary, params: SimParams) -> torch.Tensor:
    """``[B, 10]`` float32, the ``TABLE_COLUMNS`` of ``state`` and its ``summary``.

    The fused backend writes the same table inside its kernel (``summary.table``); this is the
    torch version (eager, compiled, and the summaries of ``reset``)."""
    entropy, tracking, collision = summary.reward_terms(params.domain_size_m)
    l1, l2, l3 = params.reward_weights
    reward = entropy if l1 == 1.0 else entropy * l1
    reward = torch.add(torch.add(reward, tracking, alpha=l2), collision, alpha=l3)
    seeker = state.seeker
    position = seeker[:, :2] * (1.0 / params.domain_size_m)
    h = seeker[:, 2]
    columns = (entropy, tracking, collision, summary.tracking_error_m, entropy, reward)
    return torch.cat((torch.stack(columns, -1), position, torch.stack((torch.sin(h), torch.cos(h)), -1)), -1)


def summarise(state: SimState, params: SimParams) -> BeliefSummary:
    """Belief summaries and metrics of a state (weighted when log-weights are carried)."""
    w = None if state.logw is None else B.normalised_weights(state.logw)
    particles, seeker = state.particles, state.seeker
    hist = B.histogram(particles, params.domain_size_m, params.bins, w)
    if params.bins % params.obs_bins == 0:
        obs = B.pool_histogram(hist, params.obs_bins)
    else:
        obs = B.histogram(particles, params.domain_size_m, params.obs_bins, w)
    mean = B.belief_mean(particles, w)
    err = torch.linalg.vector_norm(mean[:, :2] - state.target[:, :2], dim=-1)
    true_d2 = (state.target[:, :2] - seeker[:, :2]).square_().sum(-1)
    return BeliefSummary(
        entropy_norm=B.entropy_norm(hist),
        tracking_error_m=err,
        collision_fraction=B.collision_fraction(particles, seeker, params.safe_distance_m, w),
        near_collision=true_d2 < params.safe_distance_m**2,
        mean=mean,
        belief=obs,
    )


def sim_step(
    state: SimState, velocity_ne: torch.Tensor, noise: StepNoise, params: SimParams, sensor: Sensor
) -> tuple[SimState, torch.Tensor]:
    """Advance every environment by one ``dt``. Returns the new state and the measurement ``z [B]``.

    Order: the seeker moves with ``velocity_ne [B, 2]`` (m/s), the target moves, the sensor
    measures from the new seeker to the new target, the filter predicts, weights, resamples.
    A velocity row with a NaN or an infinity is the null action (``sim.world.null_if_not_finite``).
    """
    velocity_ne = null_if_not_finite(velocity_ne)
    seeker = seeker_step(state.seeker, velocity_ne, params.dt_s, params.domain_size_m, params.max_turn_rad)
    target = target_step(state.target, params.dt_s, params.domain_size_m)
    z = sensor.measure(seeker, target, noise.observation)
    predicted = predict(state.particles, noise.filter.process, params.filter)
    loglik = sensor.log_likelihood(z, seeker, predicted)
    particles, logw = filter_update(predicted, state.logw, loglik, noise.filter, params.filter)
    return SimState(seeker, target, particles, logw), z


def step_and_summarise(
    state: SimState, velocity_ne: torch.Tensor, noise: StepNoise, params: SimParams, sensor: Sensor
) -> tuple[SimState, torch.Tensor, BeliefSummary]:
    """``sim_step`` followed by ``summarise`` of the new state (the env's whole step)."""
    new_state, z = sim_step(state, velocity_ne, noise, params, sensor)
    return new_state, z, summarise(new_state, params)


def _step_summarise_table(
    state: SimState, velocity_ne: torch.Tensor, noise: StepNoise, params: SimParams, sensor: Sensor
) -> tuple[SimState, torch.Tensor, BeliefSummary]:
    """``step_and_summarise`` with ``summary.table`` filled (what ``backend="compiled"`` compiles)."""
    new_state, z, summary = step_and_summarise(state, velocity_ne, noise, params, sensor)
    summary.table = step_table(new_state, summary, params)
    return new_state, z, summary


# What ``backend="fused"`` runs where the numba kernels cannot (both the simulator and the planner).
FUSED_FALLBACK = "compiled"


def fused_unavailable(params: SimParams, sensor: Sensor, device) -> str | None:
    """Why the fused kernels cannot run ``params`` and ``sensor`` on ``device`` (``None`` where
    they can): a device other than the CPU, numba not importable, a sensor the kernels do not
    know, too many particles. numba is imported here, and only where the device is the CPU."""
    if torch.device(device).type != "cpu":
        return f"the fused kernels are CPU-only (numba), got device {torch.device(device)}"
    try:
        import bearingrl.kernels.params as kernel_params
    except ImportError as err:
        return f"numba is not importable ({err})"
    return kernel_params.unsupported_reason(params, sensor)


def warn_fused_fallback(owner: str, reason: str, stacklevel: int = 1) -> None:
    """The one warning of a ``backend="fused"`` that runs ``FUSED_FALLBACK`` instead
    (``RuntimeWarning``; ``stacklevel`` counts from the caller)."""
    message = f"{owner}(backend='fused') falls back to {FUSED_FALLBACK!r}: {reason}"
    warnings.warn(message, RuntimeWarning, stacklevel=stacklevel + 1)


class Simulator:
    """Batched simulator with its parameters and sensor; draws noise from a generator.

    ``backend="eager"`` (the default and the reference) runs the pure functions as they are.
    ``backend="compiled"`` runs the same functions through ``torch.compile`` (one graph for
    the step and the summary; random numbers are drawn outside the graph, where torch's
    generator is several times faster on CPU). It compiles once per batch shape on first use
    (seconds; inductor caches the result on disk for later processes).
    ``backend="fused"`` runs one numba kernel per step (``bearingrl.kernels.step``; CPU only,
    random numbers from a counter-based generator keyed by one draw from ``generator``).
    Where it cannot run (numba missing, a CUDA device, a sensor it does not know) it warns
    once and runs ``FUSED_FALLBACK`` (``"compiled"``) instead, as ``GreedyPolicy`` does.
    ``step`` and ``step_and_summarise`` both run on the configured backend.
    """

    def __init__(self, params: SimParams, sensor: Sensor, backend: str = "eager"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
        self.params = params
        self.sensor = sensor
        self.backend = backend
        self._compiled = None
        self._fused = None  # FusedStep, or the reason it cannot run on the CPU (str)
        self._fused_warned = False

    def draw_noise(self, batch: int, generator: torch.Generator | None, device) -> StepNoise:
        obs = self.sensor.draw_noise((batch,), generator, device)
        return StepNoise(obs, draw_filter_noise(batch, self.params.filter, generator, device))

    def initial_state(self, batch: int, generator: torch.Generator | None, device) -> SimState:
        """A fresh batch of ``batch`` envs: seeker and target starts (fixed or random) and prior
        particles; with ``K = params.n_emitters`` emitters, ``batch * K`` rows (``sim.emitters``:
        one seeker drawn per env, a target and a prior per emitter)."""
        p = self.params
        if p.seeker_start is None:
            seeker = sample_seeker_start(batch, p.domain_size_m, generator, device)
        else:
            seeker = torch.tensor(p.seeker_start, dtype=torch.float32, device=device).expand(batch, 3).clone()
        seeker, rows = to_rows(seeker, p.n_emitters), batch * p.n_emitters
        if p.target_start is None:
            target = sample_target_start(rows, p.domain_size_m, p.target_speed_mps, generator, device)
        else:
            target = torch.tensor(p.target_start, dtype=torch.float32, device=device).expand(rows, 4).clone()
        particles = sample_prior(rows, p.filter, generator, device)
        logw = None if p.filter.ess_fraction is None else torch.zeros(rows, p.filter.n_particles, device=device)
        return SimState(seeker, target, particles, logw)

    def step(
        self, state: SimState, velocity_ne: torch.Tensor, generator: torch.Generator | None
    ) -> tuple[SimState, torch.Tensor]:
        """One step of every env on the configured backend: the new state and the measurements
        ``z [B]``. ``eager`` runs ``sim_step`` alone; ``compiled`` and ``fused`` compute the
        summary in the same graph or kernel, so they run ``step_and_summarise`` and drop it (the
        same state and draws as ``step_and_summarise`` from the same generator state)."""
        if self.backend == "eager":
            noise = self.draw_noise(state.seeker.shape[0], generator, state.seeker.device)
            return sim_step(state, velocity_ne, noise, self.params, self.sensor)
        new_state, z, _ = self.step_and_summarise(state, velocity_ne, generator)
        return new_state, z

    def step_and_summarise(
        self, state: SimState, velocity_ne: torch.Tensor, generator: torch.Generator | None
    ) -> tuple[SimState, torch.Tensor, BeliefSummary]:
        """One step and the summary of the new state, on the configured backend."""
        if self.backend == "fused":
            fused = self._fused_step(state.particles.device)
            if fused is not None:
                return fused(state, velocity_ne, generator)
        noise = self.draw_noise(state.seeker.shape[0], generator, state.seeker.device)
        runs = FUSED_FALLBACK if self.backend == "fused" else self.backend
        if runs == "eager":
            return step_and_summarise(state, velocity_ne, noise, self.params, self.sensor)
        if self._compiled is None:
            self._compiled = torch.compile(
                functools.partial(_step_summarise_table, params=self.params, sensor=self.sensor),
                fullgraph=True,
                dynamic=False,
            )
        return self._compiled(state, velocity_ne, noise)

    def _fused_step(self, device):
        """The fused kernel, or ``None`` (warning once) where it cannot run on ``device``."""
        if torch.device(device).type != "cpu":
            reason = fused_unavailable(self.params, self.sensor, device)
        else:
            if self._fused is None:
                reason = fused_unavailable(self.params, self.sensor, "cpu")
                if reason is None:
                    import bearingrl.kernels.step as kernel_step

                    self._fused = kernel_step.FusedStep(self.params, self.sensor)
                else:
                    self._fused = reason
            reason = self._fused if isinstance(self._fused, str) else None
        if reason is None:
            return self._fused
        if not self._fused_warned:
            warn_fused_fallback("Simulator", reason, stacklevel=3)
            self._fused_warned = True
        return None

    def summarise(self, state: SimState) -> BeliefSummary:
        """Belief summaries and metrics of ``state``."""
        return summarise(state, self.params)

    def with_params(self, **changes) -> Simulator:
        return Simulator(replace(self.params, **changes), self.sensor, self.backend)
