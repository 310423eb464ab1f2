"""The fused greedy planner: ``GreedyPolicy(backend="fused")`` (``sim.lookahead``), one numba kernel per decision.

It computes what the eager ``OneStepLookahead._expected_rewards`` (``sim.lookahead``) computes -- the same predicted
belief, the same K hypothetical targets and bearings, the same posterior weights without
resampling and the same branch statistics -- from the same random numbers, which the policy
draws with its ``torch.Generator`` outside the kernel exactly as the eager path draws them.
So the two give the same per-action expected rewards to float rounding and the same decisions
(``tests/test_greedy_fused.py``).

Per env (a serial loop over ``B``; all scratch is ``O(N)`` and stays in L1/L2):

1. **predict** the particles with the given process noise (reflection at the walls as
   ``sim.world.reflect_in_domain``), centre the positions on their mean, take the K hypothetical
   targets (``ancestors``), and sort the particles by ``bins x bins`` histogram cell (a
   counting sort over the cells they occupy, at most ``min(N, bins^2)``). The branches share
   the particles, so this is done once per env, and every branch's histogram becomes a sum
   over contiguous runs instead of a scatter;
2. move one seeker per action (``kernels.world.world_step``, the env's seeker step, which reads
   a non-finite velocity as the null action) and measure the K hypothetical targets from it
   (``kernels.world.measure``);
3. per branch ``(a, k)``, five passes over the (sorted) particles: (i)a vectorised, the
   log-weights (``kernels.world.particle_loglik``, the simulator's own) and their maximum (an
   antenna sensor's expected value of each particle, which its gain table keeps from
   vectorising, is computed once per action, ``kernels.world.particle_expected``);
   (i)b vectorised, ``exp`` of the log-weights less the maximum (``kernels.fastmath.fast_exp``:
   the softmax) and the sums of the weights, of the weighted centred positions and of the
   weights inside ``d`` of the moved seeker (two passes, not one: one iteration of the fused
   loop is a dependency chain too long for the CPU to overlap iterations); (ii) the run sums
   (the weighted histogram) and ``sum p log p`` over the occupied cells (vectorised,
   ``kernels.fastmath.fast_log``); (iii) vectorised, the posterior expected distance from the posterior
   mean. The score is ``l1 H_n + l2 clamp(1 - err / (L sqrt 2), 0, 1) + l3 (1 - near)``,
   averaged over k.

The sums run in another order than torch's (and over the sorted particles), so the results
agree with the eager path to float32 rounding, not bit for bit.

Random numbers (``FusedPlanner(rng=...)``, ``GreedyPolicy(fused_rng=...)``): ``"torch"``, the
default, draws them as above, into preallocated tensors (``normal_``/``random_`` on a buffer
give the numbers ``torch.randn``/``torch.randint`` give). ``"counter"`` draws one key per
decision from the generator and the kernel draws the process noise, the ancestors (inverse CDF
of the prior weights, or uniform) and the bearing noise with the counter-based RNG of ``kernels.rng``
(``counter_draws`` materialises them: the eager planner fed those gives the same rewards,
tested). The same quantity, other draws; it saves ``torch.randn`` of ``4 x B x N`` normals
(about 60 us at N = 2000, B = 1), for about 17 us of in-kernel normals. The glue caches the
numpy views of the tensors it is given (by object; views only; a new tensor costs one
``.numpy()`` call, the permutation is numpy's), the kernel also writes the argmax, and
``GreedyPolicy.forward`` calls it without reshapes or ``no_grad``.

No libm ``exp``/``log``/``atan2`` in the particle loops (numba cannot vectorise those): the
polynomials of ``kernels.fastmath`` are imported, not copied. The kernel compiles on its
first call (some seconds) and is cached on disk by numba; it does not depend on B, N or K.
This module (and so numba) is imported only when a fused planner is built.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
import torch
from numba import njit

from bearingrl.kernels.fastmath import (
    FAST,
    INLINE,
    STRICT,
    TINY,
    ZERO,
    f32,
    fast_exp,
    fast_log,
    fmax,
)
from bearingrl.kernels.filter import EXP_CUT, LOG_WEIGHT_FLOOR
from bearingrl.kernels.params import (
    FP,
    IP,
    SENSOR_DIR_OMNI,
    SENSOR_FRONT_BACK,
    SENSOR_RSS,
    as_numpy,
    pack_params,
    sensor_code,
)
from bearingrl.kernels.rng import env_key, normal, normals, uniform
from bearingrl.kernels.world import fold, measure, particle_expected, particle_loglik, world_step
from bearingrl.sim.sensors import Sensor
from bearingrl.sim.types import SimParams

_W_FLOOR = f32(1e-38)  # the eager path's weights.clamp_min before the log
RNGS = ("torch", "counter")
_KEY_BLOCK = 64  # rng="counter": keys drawn from the generator 64 at a time


@njit(**INLINE)
def _predict_particle(prior, b, i, e0, e1, e2, e3, fp, q):
    """``sim.filter.predict`` of particle ``i`` of env ``b`` with standard normals ``e0..e3``,
    written to ``q[:, i]`` (reflecting at the walls like ``sim.world.reflect_in_domain``)."""
    dt, size, qp, qv = fp[FP.DT_S], fp[FP.DOMAIN_SIZE_M], fp[FP.POS_NOISE_M], fp[FP.VEL_NOISE_MPS]
    x0, x1, v0, v1 = prior[0, b, i], prior[1, b, i], prior[2, b, i], prior[3, b, i]
    xn = (x0 + dt * v0) + qp * e0
    xe = (x1 + dt * v1) + qp * e1
    vn = v0 + qv * e2
    ve = v1 + qv * e3
    out_n = (xn < ZERO) | (xn > size)
    out_e = (xe < ZERO) | (xe > size)
    q[0, i] = fold(xn, size) if out_n else xn
    q[1, i] = fold(xe, size) if out_e else xe
    q[2, i] = -vn if out_n else vn
    q[3, i] = -ve if out_e else ve


@njit(**FAST)
def _predict(b, prior, noise, fp, q):
    """``sim.filter.predict`` of env ``b``: ``prior``, ``noise [4, B, N]`` -> ``q [4, N]``.
    Returns the mean predicted position (for centring)."""
    n = q.shape[1]
    s0 = ZERO
    s1 = ZERO
    for i in range(n):
        _predict_particle(prior, b, i, noise[0, b, i], noise[1, b, i], noise[2, b, i], noise[3, b, i], fp, q)
        s0 += q[0, i]
        s1 += q[1, i]
    return s0 / f32(n), s1 / f32(n)


@njit(**FAST)
def predict_counter(b, prior, k0, k1, fp, q):
    """``_predict`` with the process noise of ``kernels.rng.normals(i, k0, k1)`` (the counter-based
    RNG, as ``kernels.step.materialise_noise`` materialises it) instead of a noise array."""
    n = q.shape[1]
    s0 = ZERO
    s1 = ZERO
    for i in range(n):
        e0, e1, e2, e3 = normals(i, k0, k1)
        _predict_particle(prior, b, i, e0, e1, e2, e3, fp, q)
        s0 += q[0, i]
        s1 += q[1, i]
    return s0 / f32(n), s1 / f32(n)


@njit(**FAST)
def centre_and_prior(b, q, m0, m1, weights, has_w, cen, lp):
    """Centred positions ``cen [2, N]``; the log prior weights ``lp`` (weighted rows only)."""
    n = q.shape[1]
    for i in range(n):
        cen[0, i] = q[0, i] - m0
        cen[1, i] = q[1, i] - m1
    if has_w:
        for i in range(n):
            lp[i] = fast_log(max(weights[b, i], _W_FLOOR))


@njit(**FAST)
def _cells(q, bins, scale, cell):
    """The ``sim.belief.bin_index`` cell ``row * bins + col`` of every predicted particle (vectorised)."""
    last = np.int32(bins - 1)
    zero = np.int32(0)
    for i in range(q.shape[1]):
        r = min(max(np.int32(q[0, i] * scale), zero), last)
        c = min(max(np.int32(q[1, i] * scale), zero), last)
        cell[i] = r * np.int32(bins) + c


@njit(**STRICT)
def _sort_by_cell(q, cen, lp, has_w, cell, cellslot, occupied, start, pos_s, cen_s, lp_s):
    """Counting sort of the particles by histogram cell: ``pos_s``, ``cen_s [2, N]`` and
    ``lp_s [N]`` are the positions, centred positions and log prior weights in cell order,
    so that every branch's histogram is a sum over contiguous runs (no scatter). Cells are
    numbered in order of first occurrence (``occupied`` holds them); run ``c`` is
    ``start[c]:start[c + 1]``. ``cellslot [bins^2]`` is -1 on entry and on exit; ``cell`` is
    overwritten with the slots. Returns the number of occupied cells."""
    n = q.shape[1]
    used = 0
    for i in range(n):
        s = cellslot[cell[i]]
        if s < 0:
            s = used
            cellslot[cell[i]] = s
            occupied[s] = cell[i]
            start[s] = 0
            used += 1
        start[s] += 1
        cell[i] = s
    acc = 0
    for c in range(used):
        count = start[c]
        start[c] = acc
        acc += count
        cellslot[occupied[c]] = -1
    start[used] = n
    for i in range(n):  # start[c] is the cursor of run c while filling ...
        c = cell[i]
        j = start[c]
        start[c] = j + 1
        pos_s[0, j] = q[0, i]
        pos_s[1, j] = q[1, i]
        cen_s[0, j] = cen[0, i]
        cen_s[1, j] = cen[1, i]
        if has_w:
            lp_s[j] = lp[i]
    for c in range(used - 1, 0, -1):  # ... and ends as the start of run c + 1
        start[c] = start[c - 1]
    start[0] = 0
    return used


@njit(**FAST)
def pass_expected(q, sensor, sn, se, h, mu, fp):
    """An antenna sensor's branches from one moved seeker: what the filter expects of every
    particle (``kernels.world.particle_expected``), into ``mu``, once for the K measurements."""
    ch, shh = np.cos(h), np.sin(h)
    for i in range(q.shape[1]):
        mu[i] = particle_expected(sensor, q[0, i] - sn, q[1, i] - se, ch, shh, fp)


@njit(**FAST)
def pass_loglik(q, lp, has_w, sensor, sn, se, h, z, c_a, c_b, lw, fp, antenna, mu):
    """Pass (i)a: the branch's log-weights ``lw`` (the sensor's log-likelihood plus the log
    prior weight); returns their maximum. With an ``antenna`` sensor the likelihood is
    ``particle_loglik``'s ``-c_a (z - mu)^2`` from ``pass_expected``'s ``mu``."""
    n = q.shape[1]
    absolute = z + h
    cz, sz = np.cos(absolute), np.sin(absolute)
    ch, shh = np.cos(h), np.sin(h)
    front_z = z > f32(0.5)
    best = LOG_WEIGHT_FLOOR
    for i in range(n):
        if antenna:
            r = z - mu[i]
            v = r * r * (-c_a)
        else:
            v = particle_loglik(sensor, q[0, i] - sn, q[1, i] - se, cz, sz, ch, shh, front_z, c_a, c_b, z, fp)
        if has_w:
            v = v + lp[i]
        v = max(v, LOG_WEIGHT_FLOOR)
        lw[i] = v
        best = fmax(best, v)
    return best


@njit(**FAST)
def pass_weights(lw, best, cen, q, sn, se, d2, w):
    """Pass (i)b: ``w = exp(lw - max lw)`` (0 below ``e^-40``: under float32 resolution of
    the sums they join), with ``(sum w, sum w cen_n, sum w cen_e, sum w [inside d])``."""
    n = w.shape[0]
    s = ZERO
    sm0 = ZERO
    sm1 = ZERO
    sin_ = ZERO
    for i in range(n):
        d = lw[i] - best
        x = fast_exp(d) if d > EXP_CUT else ZERO
        w[i] = x
        s += x
        sm0 += x * cen[0, i]
        sm1 += x * cen[1, i]
        dn = q[0, i] - sn
        de = q[1, i] - se
        sin_ += x if dn * dn + de * de < d2 else ZERO
    return s, sm0, sm1, sin_


@njit(**FAST)
def _run_sums(w, start, used, hist):
    """Pass (ii)a: the branch's histogram, ``hist[c] = sum w[start[c]:start[c + 1]]``."""
    for c in range(used):
        h = ZERO
        for i in range(start[c], start[c + 1]):
            h += w[i]
        hist[c] = h


@njit(**FAST)
def sum_plogp(hist, used, inv_s):
    """Pass (ii)b: ``sum p log max(p, tiny)`` of the normalised histogram (vectorised)."""
    acc = ZERO
    for c in range(used):
        p = hist[c] * inv_s
        acc += p * fast_log(max(p, TINY))
    return acc


@njit(**FAST)
def all_uniform(weights):
    """``bool((weights == weights[:, :1]).all())`` for ``[B, N]`` (the eager path's test)."""
    same = True
    for b in range(weights.shape[0]):
        first = weights[b, 0]
        for i in range(weights.shape[1]):
            same &= weights[b, i] == first
    return same


@njit(**FAST)
def pass_error(cen, w, m0, m1):
    """Pass (iii): ``sum w |cen - m|`` (unnormalised weights)."""
    acc = ZERO
    for i in range(w.shape[0]):
        dn = cen[0, i] - m0
        de = cen[1, i] - m1
        acc += w[i] * np.sqrt(dn * dn + de * de)
    return acc


# Counter streams of the planner's own key (particle index i, stream s; ``kernels.rng``): 0-3 the
# process normals of particle i (``normals``), 4 the ancestor of sample i, 5-6 its bearing noise
# (Box-Muller), 7 its front_back flip uniform.
@njit(**STRICT)
def _counter_draws_env(b, k0, k1, weights, has_w, sensor, cdf, anc, obs):
    """``rng="counter"``: the K ancestors ``anc[b]`` (uniform over the particles, or by
    ``weights[b]`` when ``has_w``: inverse CDF, float32 cumulative sums) and the K bearing noises
    ``obs[b]`` (standard normal; a uniform for front_back) of env ``b``."""
    n = cdf.shape[0]
    k_n = anc.shape[1]
    if has_w:
        acc = ZERO
        for i in range(n):
            acc += weights[b, i]
            cdf[i] = acc
    for k in range(k_n):
        u = uniform(k, 4, k0, k1)
        if has_w:
            target = u * cdf[n - 1]
            lo, hi = 0, n - 1  # the first i with cdf[i] > target (never a zero-weight particle)
            while lo < hi:
                mid = (lo + hi) // 2
                if cdf[mid] > target:
                    hi = mid
                else:
                    lo = mid + 1
            anc[b, k] = lo
        else:
            anc[b, k] = min(np.int64(u * f32(n)), n - 1)
        if sensor != SENSOR_FRONT_BACK:  # a normal, as every sensor but front_back draws
            obs[b, k] = normal(k, 5, k0, k1)
        else:
            obs[b, k] = uniform(k, 7, k0, k1)


@njit(**STRICT)
def counter_draws(key, weights, sensor, noise, anc, obs, cdf):
    """Materialise what ``rng="counter"`` draws with ``key``: ``noise [4, B, N]``, ``anc [B, K]``,
    ``obs [B, K]`` (``weights [B, N]``; ``cdf [N]`` scratch). Returns whether the weights were used
    (not all uniform), i.e. whether the eager planner is to be fed them."""
    has_w = not all_uniform(weights)
    key = np.uint64(key)
    for b in range(noise.shape[1]):
        k0, k1 = env_key(key, b)
        for i in range(noise.shape[2]):
            e0, e1, e2, e3 = normals(i, k0, k1)
            noise[0, b, i], noise[1, b, i], noise[2, b, i], noise[3, b, i] = e0, e1, e2, e3
        _counter_draws_env(b, k0, k1, weights, has_w, sensor, cdf, anc, obs)
    return has_w


@njit(**STRICT)
def particle_scratch(n):
    """``greedy_kernel``'s scratch for ``n`` particles: ``(q [4, N], cen [2, N], lp [N], w [3, N]
    (weights, log-weights, an antenna's expected values), srt [5, N], islot [3, N + 1] int32,
    hist [N])`` (its docstring says what each holds); callable from Python and from a kernel."""
    return (
        np.empty((4, n), dtype=np.float32),
        np.empty((2, n), dtype=np.float32),
        np.empty(n, dtype=np.float32),
        np.empty((3, n), dtype=np.float32),
        np.empty((5, n), dtype=np.float32),
        np.empty((3, n + 1), dtype=np.int32),
        np.empty(n, dtype=np.float32),
    )


@njit(**STRICT)
def greedy_kernel(
    prior,
    weights,
    has_w,
    seeker,
    noise,
    key_arr,
    counter,
    ancestors,
    obs_noise,
    velocities,
    fp,
    ip,
    lam,
    q,
    cen,
    lp,
    w,
    srt,
    islot,
    hist,
    cellslot,
    targets,
    seek_in,
    seek_out,
    tgt_in,
    tgt_out,
    out,
    best_out,
):
    """Expected reward ``out [B, A]`` of every action for every env (see the module docstring),
    and its argmax ``best_out [B]`` int64 (the first on ties, as ``torch.argmax``).

    ``prior [4, B, N]``, ``weights [B, N]`` (read only when ``has_w``), ``seeker [B, 3]``,
    ``noise [4, B, N]``, ``ancestors [B, K]`` int64, ``obs_noise [B, K]``, ``velocities [A, 2]``;
    with ``counter`` nothing is read from ``noise``, ``ancestors`` and ``obs_noise``: the kernel
    draws them (into ``ancestors``/``obs_noise``, and ``has_w`` is ``not all_uniform(weights)``)
    with the counter-based RNG keyed by ``key_arr[0]`` (``kernels.rng.env_key(key, b)``; as
    ``counter_draws`` materialises them); ``fp``/``ip`` from ``kernels.params.pack_params``; ``lam``
    the lambdas.
    Scratch: ``q [4, N]``, ``cen [2, N]``,
    ``lp [N]``, ``w [3, N]``, ``srt [5, N]`` (the sorted particles), ``islot [3, N + 1]`` int32,
    ``hist [N]``, ``cellslot [bins^2]`` int32 (-1), ``targets [K, 2]``, ``seek_in``/``seek_out
    [A, 3]``, ``tgt_in``/``tgt_out [A, 4]``.
    """
    n_env = prior.shape[1]
    a_n = velocities.shape[0]
    k_n = ancestors.shape[1]
    bins, sensor = ip[IP.BINS], ip[IP.SENSOR]
    antenna = sensor == SENSOR_DIR_OMNI or sensor == SENSOR_RSS
    size, c_a, c_b = fp[FP.DOMAIN_SIZE_M], fp[FP.LOGLIK_A], fp[FP.LOGLIK_B]
    bscale, d2, inv_log_m = fp[FP.BIN_SCALE], fp[FP.SAFE_DISTANCE_SQ], fp[FP.INV_LOG_CELLS]
    inv_diag = 1.0 / (size * math.sqrt(2.0))
    l1, l2, l3 = lam[0], lam[1], lam[2]
    cell, occupied, start = islot[0], islot[1], islot[2]
    pos_s, cen_s, lp_s = srt[0:2], srt[2:4], srt[4]
    key = np.uint64(key_arr[0])
    if counter:
        has_w = not all_uniform(weights)
    for b in range(n_env):
        if counter:
            k0, k1 = env_key(key, b)
            m0, m1 = predict_counter(b, prior, k0, k1, fp, q)
            _counter_draws_env(b, k0, k1, weights, has_w, sensor, hist, ancestors, obs_noise)
        else:
            m0, m1 = _predict(b, prior, noise, fp, q)
        centre_and_prior(b, q, m0, m1, weights, has_w, cen, lp)
        for k in range(k_n):  # the hypothetical targets, before the particles are reordered
            j = ancestors[b, k]
            targets[k, 0], targets[k, 1] = q[0, j], q[1, j]
        _cells(q, bins, bscale, cell)
        used = _sort_by_cell(q, cen, lp, has_w, cell, cellslot, occupied, start, pos_s, cen_s, lp_s)
        for a in range(a_n):
            seek_in[a, 0], seek_in[a, 1], seek_in[a, 2] = seeker[b, 0], seeker[b, 1], seeker[b, 2]
            world_step(a, seek_in, tgt_in, velocities, fp, seek_out, tgt_out)
        for a in range(a_n):
            sn, se, h = seek_out[a, 0], seek_out[a, 1], seek_out[a, 2]
            total = 0.0
            if antenna:
                pass_expected(pos_s, sensor, sn, se, h, w[2], fp)
            for k in range(k_n):
                z = measure(sensor, sn, se, h, targets[k, 0], targets[k, 1], obs_noise[b, k], fp)
                best = pass_loglik(pos_s, lp_s, has_w, sensor, sn, se, h, z, c_a, c_b, w[1], fp, antenna, w[2])
                s, sm0, sm1, sin_ = pass_weights(w[1], best, cen_s, pos_s, sn, se, d2, w[0])
                inv_s = f32(1.0) / s
                _run_sums(w[0], start, used, hist)
                plogp = sum_plogp(hist, used, inv_s)
                entropy = min(max(1.0 + plogp * inv_log_m, 0.0), 1.0)
                err = pass_error(cen_s, w[0], sm0 * inv_s, sm1 * inv_s) * inv_s
                tracking = min(max(1.0 - err * inv_diag, 0.0), 1.0)
                near = sin_ * inv_s
                total += l1 * entropy + l2 * tracking + l3 * (1.0 - near)
            out[b, a] = total / k_n
        top = 0
        for a in range(1, a_n):
            if out[b, a] > out[b, top]:
                top = a
        best_out[b] = top


class FusedPlanner:
    """The kernel's torch glue for one ``GreedyPolicy`` (its params, sensor, velocities, lambdas).

    ``__call__(particles [B, N, 4], weights [B, N] or None, seeker [B, 3], process_noise
    [4, B, N], ancestors [B, K], obs_noise [B, 1, K]) -> [B, A]`` float32, the eager
    ``_expected_rewards`` of the same inputs. ``expected_rewards(particles, weights, seeker,
    generator, samples)`` draws the random numbers too (into preallocated buffers) and
    ``decide`` returns the argmax as well. Owns scratch: one thread at a time.

    ``rng="torch"`` (the default) draws every random number from the policy's
    ``torch.Generator`` exactly as the eager planner does (the same decisions one for one);
    ``rng="counter"`` draws one 63-bit key per decision instead (``torch.randn`` of the ``4 x B x N``
    process normals alone is some 60 us at N = 2000) and the kernel draws the process noise, the
    ancestors and the bearing noise with the counter-based RNG of ``kernels.rng``; ``counter_draws(key,
    weights, K)`` materialises them, so the eager planner fed them gives the same rewards (tested).
    The keys are drawn from the generator in blocks of 64 (``random_`` of int64, in order; one
    torch call costs several microseconds here); ``reset_keys()`` (which
    ``GreedyPolicy.set_seed`` calls) drops the rest of a block, so a reseeded policy repeats its
    decisions. ``last_key`` is the key of the last decision.
    """

    def __init__(self, params: SimParams, sensor: Sensor, velocities: torch.Tensor, lambdas, rng: str = "torch"):
        # The fused step's parameter vectors, so the world and sensor helpers are shared.
        self.fp, self.ip = pack_params(params, sensor)  # ValueError where the kernel cannot run
        if rng not in RNGS:
            raise ValueError(f"fused planner rng must be one of {list(RNGS)}, got {rng!r}")
        self.rng = rng
        self.code = sensor_code(sensor)
        self.params = params
        self.sensor = sensor
        self.bins = params.bins
        self.velocities = as_numpy(velocities)
        self.lam = np.asarray(lambdas, dtype=np.float32)
        a = self.velocities.shape[0]
        self._seek = np.empty((2, a, 3), dtype=np.float32)
        self._tgt = np.zeros((2, a, 4), dtype=np.float32)
        self._cellslot = np.full(params.bins * params.bins, -1, dtype=np.int32)
        self._dummy_w = np.zeros((1, 1), dtype=np.float32)
        self._dummy_noise = np.zeros((4, 1, 1), dtype=np.float32)
        self._keys = torch.zeros(_KEY_BLOCK, dtype=torch.int64)
        self._keys_np = self._keys.numpy()
        self._key_np = np.zeros(1, dtype=np.int64)
        self._next_key = _KEY_BLOCK  # empty: the first decision draws a block
        self._objs: dict = {}
        self._n = -1
        self._draw_shape = None

    def _scratch(self, n: int) -> None:
        if n != self._n:
            self._q, self._cen, self._lp, self._w, self._srt, self._islot, self._hist = particle_scratch(n)
            self._n = n

    def _targets(self, k: int) -> np.ndarray:
        if getattr(self, "_tg", None) is None or self._tg.shape[0] != k:
            self._tg = np.empty((k, 2), dtype=np.float32)
        return self._tg

    def _draw_buffers(self, batch: int, n: int, k: int) -> None:
        """Preallocated tensors (and their numpy views) for the random draws and the rewards."""
        if self._draw_shape != (batch, n, k):
            self._noise = torch.empty((4, batch, n)) if self.rng == "torch" else None
            self._noise_np = self._noise.numpy() if self._noise is not None else self._dummy_noise
            self._anc = torch.empty((batch, k), dtype=torch.int64)
            self._anc_np = self._anc.numpy()
            self._obs = torch.empty((batch, k))
            self._obs_np = self._obs.numpy()
            self._out = np.empty((batch, self.velocities.shape[0]), dtype=np.float32)
            self._draw_shape = (batch, n, k)

    def uniform(self, weights: torch.Tensor) -> bool:
        """Whether every row of ``weights [B, N]`` is constant (the eager test, without torch ops)."""
        return bool(all_uniform(as_numpy(weights)))

    def counter_draws(self, key: int, weights: torch.Tensor, samples: int):
        """What ``rng="counter"`` draws with ``key`` for ``weights [B, N]``, in the form of the
        eager ``_expected_rewards`` arguments: ``(weights or None, process_noise [4, B, N],
        ancestors [B, K], obs_noise [B, 1, K])``."""
        batch, n = weights.shape
        noise = torch.empty(4, batch, n)
        anc = torch.empty(batch, samples, dtype=torch.int64)
        obs = torch.empty(batch, samples)
        cdf = np.empty(n, dtype=np.float32)
        w = as_numpy(weights)
        has_w = counter_draws(np.int64(key), w, self.code, noise.numpy(), anc.numpy(), obs.numpy(), cdf)
        return (weights if has_w else None), noise, anc, obs.view(batch, 1, samples)

    @staticmethod
    def _view(t: torch.Tensor, permute: bool) -> tuple[np.ndarray, bool]:
        """``(numpy array, whether it is a view of t)``: ``t.permute(2, 0, 1)`` (with ``permute``)
        or ``t`` as a C-contiguous float32 array. The permutation is done by numpy on the view
        (one torch call, ``.numpy()``, instead of ``permute``/``detach``/``numpy``: each torch call
        costs several microseconds here, more inside a rollout where the env step has just run)."""
        if t.dtype != torch.float32 or t.requires_grad:
            return as_numpy(t.permute(2, 0, 1) if permute else t), False
        a = t.numpy()
        if permute:
            a = a.transpose(2, 0, 1)
        if a.flags.c_contiguous:
            return a, True
        return np.ascontiguousarray(a), False

    def reset_keys(self) -> None:
        """Drop the rest of the block of ``rng="counter"`` keys (after a reseed of the generator)."""
        self._next_key = _KEY_BLOCK

    @property
    def last_key(self) -> int:
        """The ``rng="counter"`` key of the last decision."""
        return int(self._key_np[0])

    def _np_obj(self, t: torch.Tensor, permute: bool) -> np.ndarray:
        """``_view(t, permute)``, cached by the tensor object (checked by a weak reference, as
        ``kernels.step.FusedStep`` does): planning again on the same TensorDict costs no torch call.
        Only views (no copies) are cached, so in-place changes are seen."""
        entry = self._objs.get(id(t))
        if entry is not None and entry[0]() is t:
            return entry[1]
        a, view = self._view(t, permute)
        if view:
            if len(self._objs) >= 8:
                self._objs.clear()
            self._objs[id(t)] = (weakref.ref(t), a)
        return a

    def _draw(self, weights_np, weights, generator, samples):
        """The random numbers, in the eager planner's order: ``(has_w, ancestors)``; the process
        noise into ``self._noise`` and the bearing noise into ``self._obs`` (``rng="torch"``),
        or only the next key into ``self._key_np`` (``rng="counter"``: the kernel draws the rest)."""
        if self.rng == "counter":
            if self._next_key >= _KEY_BLOCK:
                self._keys.random_(generator=generator)
                self._next_key = 0
            self._key_np[0] = self._keys_np[self._next_key]
            self._next_key += 1
            return False, self._anc_np
        uniform = bool(all_uniform(weights_np))
        self._noise.normal_(generator=generator)  # = torch.randn(shape, generator=...)
        if uniform:
            anc = self._anc_np
            self._anc.random_(0, weights_np.shape[1], generator=generator)  # = torch.randint
        else:
            anc = np.ascontiguousarray(
                torch.multinomial(weights, samples, replacement=True, generator=generator).numpy(), dtype=np.int64
            )
        if self.code != SENSOR_FRONT_BACK:
            self._obs.normal_(generator=generator)  # = BearingSensor.draw_noise (and the antenna sensors')
        else:
            self._obs.uniform_(generator=generator)  # = FrontBackSensor.draw_noise
        return not uniform, anc

    def _run(self, particles, weights, seeker, generator, samples, best: np.ndarray) -> np.ndarray:
        """The kernel on the policy's draws: the rewards (scratch, ``[B, A]``) and the argmax
        into ``best [B]`` int64."""
        batch, n, _ = particles.shape
        self._scratch(n)
        self._draw_buffers(batch, n, samples)
        weights_np = self._np_obj(weights, False)
        has_w, anc = self._draw(weights_np, weights, generator, samples)
        counter = self.rng == "counter"
        greedy_kernel(
            self._np_obj(particles, True),
            weights_np if has_w or counter else self._dummy_w,
            has_w,
            self._np_obj(seeker, False),
            self._noise_np,
            self._key_np,
            counter,
            anc,
            self._obs_np,
            self.velocities,
            self.fp,
            self.ip,
            self.lam,
            self._q,
            self._cen,
            self._lp,
            self._w,
            self._srt,
            self._islot,
            self._hist,
            self._cellslot,
            self._targets(samples),
            self._seek[0],
            self._seek[1],
            self._tgt[0],
            self._tgt[1],
            self._out,
            best,
        )
        return self._out

    def expected_rewards(self, particles, weights, seeker, generator, samples: int) -> torch.Tensor:
        """``GreedyPolicy.expected_rewards``: the draws and the kernel, ``[B, A]`` (a new tensor)."""
        best = np.empty(particles.shape[0], dtype=np.int64)
        return torch.from_numpy(self._run(particles, weights, seeker, generator, samples, best).copy())

    def decide(self, particles, weights, seeker, generator, samples: int) -> torch.Tensor:
        """The argmax action ``int64 [B]`` (the first on ties, as ``torch.argmax``)."""
        best = np.empty(particles.shape[0], dtype=np.int64)
        self._run(particles, weights, seeker, generator, samples, best)
        return torch.from_numpy(best)

    def __call__(self, particles, weights, seeker, process_noise, ancestors, obs_noise) -> torch.Tensor:
        """The kernel on explicit random numbers (as the eager ``_expected_rewards``)."""
        batch, n, _ = particles.shape
        self._scratch(n)
        # The env's particles are a [B, N, 4] view of [4, B, N] storage: permuted back, no copy.
        prior = particles.permute(2, 0, 1)
        out = np.empty((batch, self.velocities.shape[0]), dtype=np.float32)
        anc = ancestors.numpy()
        if anc.dtype != np.int64 or not anc.flags.c_contiguous:
            anc = np.ascontiguousarray(anc, dtype=np.int64)
        greedy_kernel(
            as_numpy(prior),
            self._dummy_w if weights is None else as_numpy(weights),
            weights is not None,
            as_numpy(seeker),
            as_numpy(process_noise),
            self._key_np,
            False,
            anc,
            as_numpy(obs_noise.reshape(batch, -1)),
            self.velocities,
            self.fp,
            self.ip,
            self.lam,
            self._q,
            self._cen,
            self._lp,
            self._w,
            self._srt,
            self._islot,
            self._hist,
            self._cellslot,
            self._targets(ancestors.shape[1]),
            self._seek[0],
            self._seek[1],
            self._tgt[0],
            self._tgt[1],
            out,
            np.empty(batch, dtype=np.int64),
        )
        return torch.from_numpy(out)
