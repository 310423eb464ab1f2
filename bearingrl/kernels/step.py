"""The "fused" CPU backend of the simulator: one numba kernel per step, the same model as the
eager reference (``Simulator(backend="fused")`` runs ``FusedStep``).

Per environment (a serial loop over ``B``, so all scratch stays in L1/L2) the kernel runs

1. the world step: seeker, target, measurement (scalar code, ``kernels.world``);
2. the filter passes of ``kernels.filter``: predict and weight (pass A, vectorised), ``exp``
   again with the true maximum where it is far below the bound (pass B), the cumulative sum
   (pass C), stratified resampling as a branch-free merge and prior injection (pass D);
3. the summaries of ``kernels.summary``: mean, collision count and histogram cells
   (vectorised), integer counts, the entropy and the belief observation, and the env's row of
   ``sim.simulator.step_table`` (``BeliefSummary.table``).

With ``ess_fraction`` the rows whose ESS stays above the threshold keep their predicted
particles and weights and get weighted statistics instead (scalar code).

Random numbers come from the counter-based generator of ``kernels.rng``, keyed per env by
one 63-bit step key drawn from the env's ``torch.Generator`` per step (``draw_step_key``), so
``set_seed`` reproduces runs exactly. ``materialise_noise`` writes out the very normals and
uniforms the kernel uses as a ``StepNoise``, so the eager ``sim_step`` can be fed them (that
is how agreement is tested). They are the same in distribution as torch's, not the same
numbers: a fused run and an eager run with the same seed differ.

``Simulator`` imports this module when ``backend="fused"`` is first stepped, and the kernels
compile on their first call (about 15 s, then cached on disk by numba next to these files:
under a second in later processes). Nothing compiles at import. Supported: the bearing,
front_back, dir_omni and rss sensors (gain patterns on a 0.1 degree grid), ``ess_fraction``,
``inject_fraction``, ``max_turn_deg``, any ``bins``/``obs_bins``, float32 on CPU. Elsewhere
``Simulator`` warns and falls back (``sim.simulator.FUSED_FALLBACK``).
"""

from __future__ import annotations

import math
import weakref

import numpy as np
import torch
from numba import njit

from bearingrl.kernels.fastmath import FAST, STRICT, f32
from bearingrl.kernels.filter import (
    keep_predicted,
    pass_ancestors,
    pass_cumsum,
    pass_exp,
    pass_gather,
    pass_inject,
    pass_predict_weight,
)
from bearingrl.kernels.params import FP, IP, SENSOR_FRONT_BACK, as_numpy, pack_params, sensor_code
from bearingrl.kernels.rng import OBS_INDEX, env_key, normals, obs_normal, uniform
from bearingrl.kernels.summary import (
    belief_from_counts,
    count_cells,
    entropy_counts,
    entropy_weighted,
    pass_stats,
    summarise_weighted,
    table_row,
    weighted_stats,
)
from bearingrl.kernels.world import measure, world_step
from bearingrl.sim.filter import FilterNoise
from bearingrl.sim.sensors import Sensor
from bearingrl.sim.types import TABLE_COLUMNS, BeliefSummary, SimParams, SimState, StepNoise

_RESHIFT = f32(-5.0)  # below this maximum log-weight, exp is redone with the shift


@njit(**STRICT)
def _step_kernel(
    particles,
    logw_in,
    carry,
    seeker,
    target,
    vel,
    key_arr,
    fp,
    ip,
    fscratch,
    iscratch,
    cells,
    counts,
    ocounts,
    hist,
    out,
    logw_out,
    seeker_out,
    target_out,
    z_out,
    ecm,
    mean,
    near,
    belief,
    table,
):
    """The whole step for every env.

    Scratch (kept zero where stated, reused across calls): ``fscratch [6, N]`` (predicted
    particles, log-weights, weights/CDF), ``iscratch [3, N + 1]`` int32 (below; two rows of
    counts, zero), ``cells [2, N]``, ``counts [bins^2]`` and ``ocounts [obins^2]`` (zero),
    ``hist [2, bins^2]`` (zero). Outputs: ``ecm [3, B]`` = entropy_norm, tracking error,
    collision fraction; ``mean [B, 4]``; ``logw_out`` only when ``ip[IP.ESS]`` (ESS) is set;
    ``table [B, 10]``, ``sim.simulator.step_table`` of the new state (``table_row``).

    Safe whatever its inputs: a velocity row with a NaN or an infinity is the null action
    (``world_step``) and every index is clamped into its array (``pass_ancestors``), so even
    a NaN state gives NaN numbers, never an out-of-bounds read or write.
    """
    n_env = particles.shape[1]
    n = particles.shape[2]
    bins, obins, separate = ip[IP.BINS], ip[IP.OBS_BINS], ip[IP.SEPARATE_OBS]
    sensor, ess, inject = ip[IP.SENSOR], ip[IP.ESS], ip[IP.INJECT]
    key = np.uint64(key_arr[0])
    q = fscratch[0:4]
    lw = fscratch[4]
    w = fscratch[5]
    below = iscratch[0]
    cnt = iscratch[1:3]
    inv_n = 1.0 / n
    log_n = math.log(n)
    inv_log_m = fp[FP.INV_LOG_CELLS]
    for b in range(n_env):
        k0, k1 = env_key(key, b)
        world_step(b, seeker, target, vel, fp, seeker_out, target_out)
        sn, se, h = seeker_out[b, 0], seeker_out[b, 1], seeker_out[b, 2]
        tn, te = target_out[b, 0], target_out[b, 1]
        noise = uniform(OBS_INDEX, 4, k0, k1) if sensor == SENSOR_FRONT_BACK else obs_normal(k0, k1)
        z = measure(sensor, sn, se, h, tn, te, noise, fp)
        z_out[b] = z
        dtn, dte = tn - sn, te - se
        near[b] = dtn * dtn + dte * dte < fp[FP.SAFE_DISTANCE_SQ]
        best, s1, s2 = pass_predict_weight(b, particles, logw_in, carry, k0, k1, fp, sensor, sn, se, h, z, q, lw, w)
        shift = fp[FP.LOGLIK_BOUND]
        if best < shift + _RESHIFT:
            s1, s2 = pass_exp(lw, best, w)
            shift = best
        if not ess or s1 * s1 / s2 < fp[FP.ESS_THRESHOLD]:  # ESS = (sum w)^2 / sum w^2
            pass_cumsum(w)
            pass_ancestors(w, k0, k1, below, cnt)
            pass_gather(b, cnt, q, out)
            if inject:
                pass_inject(b, k0, k1, fp, out)
            m0, m1, m2, m3, hits = pass_stats(b, out, sn, se, fp, ip, cells)
            count_cells(cells, counts, ocounts)
            acc = entropy_counts(counts)
            belief_from_counts(ocounts, f32(inv_n), belief, b)
            ecm[0, b] = min(max(1.0 - (log_n - acc * inv_n) * inv_log_m, 0.0), 1.0)
            ecm[2, b] = hits * inv_n
            m0, m1, m2, m3 = m0 * inv_n, m1 * inv_n, m2 * inv_n, m3 * inv_n
            if ess:
                logw_out[b, :] = 0.0
        else:
            keep_predicted(b, q, lw, best, shift, w, s1, inject, k0, k1, fp, out, logw_out)
            m0, m1, m2, m3, coll = weighted_stats(b, out, w, sn, se, fp, ip, hist)
            plogp = entropy_weighted(hist[0], bins * bins)
            ecm[0, b] = min(max(1.0 + plogp * inv_log_m, 0.0), 1.0)
            ecm[2, b] = coll
            summarise_weighted(hist, separate, bins, obins, belief, b)
        mean[b, 0], mean[b, 1], mean[b, 2], mean[b, 3] = m0, m1, m2, m3
        en = mean[b, 0] - tn
        ee = mean[b, 1] - te
        ecm[1, b] = np.sqrt(en * en + ee * ee)
        table_row(b, ecm, seeker_out, fp, table)


@njit(**FAST)
def _noise_kernel(key, n, sensor, process, resample, inject, obs):
    """Materialise the kernel's random numbers (``process [4, B, N]``, ``resample [B, N]``,
    ``inject [5, B, N]`` or a dummy, ``obs [B]``)."""
    with_inject = inject.shape[1] == process.shape[1]
    for b in range(process.shape[1]):
        k0, k1 = env_key(key, b)
        obs[b] = uniform(OBS_INDEX, 4, k0, k1) if sensor == SENSOR_FRONT_BACK else obs_normal(k0, k1)
        for i in range(n):
            e0, e1, e2, e3 = normals(i, k0, k1)
            process[0, b, i] = e0
            process[1, b, i] = e1
            process[2, b, i] = e2
            process[3, b, i] = e3
            resample[b, i] = uniform(i, 4, k0, k1)
        if with_inject:
            for s in range(5):
                for i in range(n):
                    inject[s, b, i] = uniform(i, 5 + s, k0, k1)


def draw_step_key(generator: torch.Generator | None) -> int:
    """One 63-bit step key from ``generator``, drawn as ``FusedStep`` draws it."""
    return int(torch.empty(1, dtype=torch.int64).random_(generator=generator).item())


def materialise_noise(key: int, batch: int, params, sensor) -> StepNoise:
    """The random inputs the fused step uses with ``key``, as the eager ``StepNoise``."""
    n = params.filter.n_particles
    code = sensor_code(sensor)
    process = torch.empty(4, batch, n)
    resample = torch.empty(batch, n)
    with_inject = params.filter.inject_fraction > 0.0
    inject = torch.empty(5, batch, n) if with_inject else torch.empty(5, 1, 1)
    obs = torch.empty(batch)
    _noise_kernel(np.uint64(key), n, code, process.numpy(), resample.numpy(), inject.numpy(), obs.numpy())
    return StepNoise(obs, FilterNoise(process, resample, inject if with_inject else None))


class FusedStep:
    """The fused ``step_and_summarise`` for one ``SimParams`` and sensor (CPU, float32).

    ``__call__(state, velocity_ne, generator)`` draws one step key from ``generator`` and
    returns ``(SimState, z, BeliefSummary)``, equal (to float tolerance) to the eager
    ``step_and_summarise`` fed ``materialise_noise(key, ...)``. ``step_with_key`` takes the
    key directly. Owns scratch buffers: one instance serves one thread at a time.
    """

    def __init__(self, params: SimParams, sensor: Sensor):
        self.fp, self.ip = pack_params(params, sensor)  # ValueError where the kernel cannot run
        filt = params.filter
        n, bins, obins = filt.n_particles, params.bins, params.obs_bins
        self.params = params
        self.n = n
        self.ess = filt.ess_fraction is not None
        self._fscratch = np.empty((6, n), dtype=np.float32)
        self._iscratch = np.zeros((3, n + 1), dtype=np.int32)
        self._cells = np.empty((2, n), dtype=np.int32)
        self._counts = np.zeros(bins * bins, dtype=np.int32)
        self._ocounts = np.zeros(obins * obins, dtype=np.int32)
        self._hist = np.zeros((2, max(bins * bins, obins * obins) if self.ess else 1), dtype=np.float64)
        self._dummy = np.zeros((1, 1), dtype=np.float32)
        self._key = torch.empty(1, dtype=torch.int64)
        self._key_np = self._key.numpy()
        # The numpy arrays behind the state tensors of the last step, by tensor id (checked
        # with a weak reference): ``.numpy()`` costs several microseconds per call on this
        # torch build, a fifth of the whole step at B = 1.
        self._views: dict[int, tuple[weakref.ref, np.ndarray]] = {}

    def __call__(self, state, velocity_ne: torch.Tensor, generator: torch.Generator | None):
        self._key.random_(generator=generator)
        return self._run(state, velocity_ne, self._key_np)

    def step_with_key(self, state, velocity_ne: torch.Tensor, key: int):
        """The step with an explicit key (as ``materialise_noise`` takes it)."""
        return self._run(state, velocity_ne, np.array([key], dtype=np.int64))

    def _numpy(self, t: torch.Tensor) -> np.ndarray:
        entry = self._views.get(id(t))
        if entry is not None and entry[0]() is t:
            return entry[1]
        return as_numpy(t)

    def _state_tensor(self, a: np.ndarray, views: dict) -> torch.Tensor:
        t = torch.from_numpy(a)
        views[id(t)] = (weakref.ref(t), a)
        return t

    def _run(self, state, velocity_ne, key_np):
        particles = self._numpy(state.particles)
        batch, n = particles.shape[1], particles.shape[2]
        if n != self.n:
            raise ValueError(f"FusedStep was built for {self.n} particles, got {n}")
        obins = self.params.obs_bins
        out = np.empty((4, batch, n), dtype=np.float32)
        seeker = np.empty((batch, 3), dtype=np.float32)
        target = np.empty((batch, 4), dtype=np.float32)
        z = np.empty(batch, dtype=np.float32)
        ecm = np.empty((3, batch), dtype=np.float32)
        mean = np.empty((batch, 4), dtype=np.float32)
        near = np.empty(batch, dtype=np.bool_)
        belief = np.empty((batch, obins, obins), dtype=np.float32)
        table = np.empty((batch, len(TABLE_COLUMNS)), dtype=np.float32)
        carry = state.logw is not None
        logw = np.empty((batch, n), dtype=np.float32) if self.ess else self._dummy
        _step_kernel(
            particles,
            self._numpy(state.logw) if carry else self._dummy,
            carry,
            self._numpy(state.seeker),
            self._numpy(state.target),
            as_numpy(velocity_ne),
            key_np,
            self.fp,
            self.ip,
            self._fscratch,
            self._iscratch,
            self._cells,
            self._counts,
            self._ocounts,
            self._hist,
            out,
            logw,
            seeker,
            target,
            z,
            ecm,
            mean,
            near,
            belief,
            table,
        )
        tensor = torch.from_numpy
        summary = BeliefSummary(
            entropy_norm=tensor(ecm[0]),
            tracking_error_m=tensor(ecm[1]),
            collision_fraction=tensor(ecm[2]),
            near_collision=tensor(near),
            mean=tensor(mean),
            belief=tensor(belief),
            table=tensor(table),
        )
        views: dict = {}
        new_state = SimState(
            self._state_tensor(seeker, views),
            self._state_tensor(target, views),
            self._state_tensor(out, views),
            self._state_tensor(logw, views) if self.ess else None,
        )
        self._views = views
        return new_state, tensor(z), summary
