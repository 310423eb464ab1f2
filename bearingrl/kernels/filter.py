"""The particle passes of one fused filter step (``kernels.step`` runs them per env).

1. **pass A** (``pass_predict_weight``), vectorised (AVX2, 8 particles per instruction):
   counter-based random numbers, Box-Muller normals, prediction with reflection, the
   log-likelihood, carried log-weights, the running maximum and ``exp`` of the log-weights
   shifted by the sensor's largest log-likelihood, with the sums the ESS needs; **pass B**
   (``pass_exp``), a second ``exp`` pass with the true maximum, runs only when that maximum is
   far below the bound;
2. **pass C** (``pass_cumsum``): the cumulative sum, accumulated in float64 as torch's CPU
   cumsum does;
3. **pass D** (``pass_ancestors``, ``pass_gather``): stratified resampling without binary
   search. The stratified points are sorted, so the ancestors are a merge of the points
   against the CDF; it is done branch-free: the number of points below every particle's CDF
   value (vectorised, the same comparisons as ``sim.filter.stratified_resample_indices``),
   its histogram, and a running sum fused with the gather. Then prior injection
   (``pass_inject``); the summaries of the new particles are ``kernels.summary``'s.

With ``ess_fraction`` the rows whose ESS stays above the threshold keep their predicted
particles and weights instead (``keep_predicted``, scalar code).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bearingrl.kernels.fastmath import FAST, HALF, STRICT, ZERO, f32, fast_exp, fast_sincos_2pi, fmax
from bearingrl.kernels.params import FP
from bearingrl.kernels.rng import normals, uniform
from bearingrl.kernels.world import fold, particle_loglik

LOG_WEIGHT_FLOOR = f32(-1e30)  # = sim.filter.LOG_WEIGHT_FLOOR
EXP_CUT = f32(-40.0)  # weights below e^-40 relative to the largest are set to 0 (no denormals)


@njit(**FAST)
def pass_predict_weight(b, particles, logw_in, carry, k0, k1, fp, sensor, sn, se, h, z, q, lw, wts):
    """Pass A: predict into ``q [4, N]``, log-weights into ``lw`` and ``exp(lw - bound)`` into
    ``wts``, where ``bound = fp[FP.LOGLIK_BOUND]`` is the sensor's largest log-likelihood (0 for the
    bearing, ``log p_correct`` for front_back; carried log-weights are stabilised to at most
    0). So no second pass is needed for the shift unless the maximum is far below the bound,
    where the caller redoes the exponentials with it (``pass_exp``).
    Returns ``(max lw, sum wts, sum wts^2)``.
    """
    dt, size, qp, qv = fp[FP.DT_S], fp[FP.DOMAIN_SIZE_M], fp[FP.POS_NOISE_M], fp[FP.VEL_NOISE_MPS]
    c_a, c_b, bound = fp[FP.LOGLIK_A], fp[FP.LOGLIK_B], fp[FP.LOGLIK_BOUND]
    n = q.shape[1]
    p0, p1, p2, p3 = particles[0, b], particles[1, b], particles[2, b], particles[3, b]
    absolute = z + h
    cz, sz = np.cos(absolute), np.sin(absolute)
    ch, shh = np.cos(h), np.sin(h)
    front_z = z > HALF
    best = LOG_WEIGHT_FLOOR
    s1 = ZERO
    s2 = ZERO
    for i in range(n):
        e0, e1, e2, e3 = normals(i, k0, k1)
        xn = (p0[i] + dt * p2[i]) + qp * e0
        xe = (p1[i] + dt * p3[i]) + qp * e1
        vn = p2[i] + qv * e2
        ve = p3[i] + qv * e3
        out_n = (xn < ZERO) | (xn > size)
        out_e = (xe < ZERO) | (xe > size)
        fn = fold(xn, size) if out_n else xn
        fe = fold(xe, size) if out_e else xe
        vn = -vn if out_n else vn
        ve = -ve if out_e else ve
        q[0, i] = fn
        q[1, i] = fe
        q[2, i] = vn
        q[3, i] = ve
        w = particle_loglik(sensor, fn - sn, fe - se, cz, sz, ch, shh, front_z, c_a, c_b, z, fp)
        if carry:
            w = logw_in[b, i] + w
        w = max(w, LOG_WEIGHT_FLOOR)
        lw[i] = w
        best = fmax(best, w)
        d = w - bound
        x = fast_exp(d) if d > EXP_CUT else ZERO
        wts[i] = x
        s1 += x
        s2 += x * x
    return best, s1, s2


@njit(**FAST)
def pass_exp(lw, best, w):
    """Pass B (only when ``max lw`` is far below 0): ``w = exp(lw - best)``; returns
    ``(sum w, sum w^2)``."""
    s1 = ZERO
    s2 = ZERO
    for i in range(lw.shape[0]):
        d = lw[i] - best
        # Below e^-40 a weight is under float32 resolution of any CDF it joins; cutting it
        # there keeps x * x out of the denormals (which cost ~100 cycles each on x86).
        x = fast_exp(d) if d > EXP_CUT else ZERO
        w[i] = x
        s1 += x
        s2 += x * x
    return s1, s2


@njit(**STRICT)
def pass_cumsum(w):
    """Pass C: in-place cumulative sum, accumulated in float64 (like torch's CPU cumsum)."""
    acc = 0.0
    for i in range(w.shape[0]):
        acc += w[i]
        w[i] = acc


@njit(**STRICT)
def pass_ancestors(cdf, k0, k1, below, cnt):
    """Pass D1: stratified resampling without binary search (``sim.filter.stratified_resample_indices``).

    Point ``j`` sits at ``(j + u_j) / N`` of the normalised CDF. ``below[k]`` counts the points
    below particle ``k``'s scaled CDF ``s_k``: ``floor(s_k) + [u_floor(s_k) < s_k - floor(s_k)]``
    (vectorised: the uniform is hashed, not gathered; strict arithmetic, so the comparisons
    are the eager ones). The ancestor of point ``j`` is the number of particles with at most
    ``j`` points below them: here the histogram ``cnt [2, N + 1]`` of ``below`` (two
    interleaved copies, so that long runs of one value do not chain every increment through
    one memory word); ``pass_gather`` takes its running sum.
    """
    n = cdf.shape[0]
    factor = f32(n) / cdf[n - 1]
    last = np.int32(n - 1)
    zero = np.int32(0)
    for k in range(n):
        scaled = cdf[k] * factor
        # The clamp from below only matters for a NaN CDF (its int32 is INT_MIN): no index
        # may leave [0, N] whatever the weights, so a corrupt state cannot write out of bounds.
        floor_k = min(max(np.int32(scaled), zero), last)
        below[k] = floor_k + np.int32(uniform(floor_k, 4, k0, k1) < scaled - f32(floor_k))
    half = n // 2
    for k in range(half):
        cnt[0, below[2 * k]] += 1
        cnt[1, below[2 * k + 1]] += 1
    if n % 2:
        cnt[0, below[n - 1]] += 1


@njit(**STRICT)
def pass_gather(b, cnt, q, out):
    """Pass D2: ancestors as the running sum of ``cnt`` (clamped to ``N - 1``), gathered:
    ``out[:, b, j] = q[:, ancestor_j]``. Zeroes ``cnt``."""
    n = out.shape[2]
    last = n - 1
    acc = 0
    for j in range(n):
        acc += cnt[0, j] + cnt[1, j]
        cnt[0, j] = 0
        cnt[1, j] = 0
        k = min(acc, last)
        out[0, b, j] = q[0, k]
        out[1, b, j] = q[1, k]
        out[2, b, j] = q[2, k]
        out[3, b, j] = q[3, k]
    cnt[0, n] = 0
    cnt[1, n] = 0


@njit(**STRICT)
def _inject(i, k0, k1, fp, out, b, j):
    """Overwrite ``out[:, b, j]`` with a prior draw if particle ``i`` is selected for injection."""
    if uniform(i, 5, k0, k1) < fp[FP.INJECT_FRACTION]:
        size = fp[FP.DOMAIN_SIZE_M]
        c, s = fast_sincos_2pi(uniform(i, 8, k0, k1))
        speed = uniform(i, 9, k0, k1) * fp[FP.SPEED_MAX_MPS]
        out[0, b, j] = uniform(i, 6, k0, k1) * size
        out[1, b, j] = uniform(i, 7, k0, k1) * size
        out[2, b, j] = speed * c
        out[3, b, j] = speed * s
        return True
    return False


@njit(**STRICT)
def pass_inject(b, k0, k1, fp, out):
    """Replace the particles selected by stream 5 with prior draws (streams 6..9)."""
    for j in range(out.shape[2]):
        _inject(j, k0, k1, fp, out, b, j)


@njit(**STRICT)
def keep_predicted(b, q, lw, best, shift, w, s1, inject, k0, k1, fp, out, logw_out):
    """ESS above threshold: keep the predicted particles and their stabilised log-weights
    ``lw - best``; injected particles carry the average weight (eager: ``logsumexp - log N``
    of the stabilised log-weights). ``w = exp(lw - shift)`` sums to ``s1``. Leaves the
    normalised weights in ``w``."""
    n = w.shape[0]
    mean_w = s1 / n
    log_mean_w = math.log(mean_w) + shift - best
    total = 0.0
    for j in range(n):
        out[0, b, j] = q[0, j]
        out[1, b, j] = q[1, j]
        out[2, b, j] = q[2, j]
        out[3, b, j] = q[3, j]
        logw_out[b, j] = lw[j] - best
        if inject and _inject(j, k0, k1, fp, out, b, j):
            w[j] = mean_w
            logw_out[b, j] = log_mean_w
        total += w[j]
    scale = f32(1.0 / total)
    for j in range(n):
        w[j] = w[j] * scale
