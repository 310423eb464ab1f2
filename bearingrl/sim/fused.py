"""The "fused" CPU backend: one numba kernel per step, the same model as the eager reference.

Per environment (a serial loop over ``B``, so all scratch stays in L1/L2) the kernel runs

1. the world step: seeker, target, measurement (scalar code);
2. **pass A**, vectorised (AVX2, 8 particles per instruction): counter-based random numbers,
   Box-Muller normals, prediction with reflection, the log-likelihood, carried log-weights,
   the running maximum and ``exp`` of the log-weights shifted by the sensor's largest
   log-likelihood (a second ``exp`` pass with the true maximum runs only when that maximum
   is far below the bound), with the sums the ESS needs;
3. **pass C**: the cumulative sum, accumulated in float64 as torch's CPU cumsum does;
4. **pass D**: stratified resampling without binary search. The stratified points are sorted,
   so the ancestors are a merge of the points against the CDF; it is done branch-free:
   the number of points below every particle's CDF value (vectorised, the same comparisons
   as ``filter.stratified_resample_indices``), its histogram, and a running sum fused with
   the gather. Then prior injection, the sums for the mean, the collision count and every
   particle's histogram cell (vectorised), integer counts, ``sum c log c`` for the entropy
   and the belief observation, all without a pass over ``[B, bins^2]`` tensors.

With ``ess_fraction`` the rows whose ESS stays above the threshold keep their predicted
particles and weights and get weighted statistics instead (scalar code).

No ``exp``/``log``/``atan2``/``sin``/``cos`` from libm inside the particle loops: numba cannot
vectorise libm calls, so the passes use small polynomial versions written here (accurate to a
few float32 ulps; tested against numpy in ``tests/test_fused.py``).

Random numbers come from a counter-based generator: every number is a keyed 32-bit hash of
``(particle index, stream)``, keyed by a per-env key mixed from ``(step key, env index)``
with SplitMix64's finaliser. The step key is one 63-bit integer drawn from the env's
``torch.Generator`` per step, so ``set_seed`` reproduces runs exactly, and an env's numbers
do not depend on the batch around it. ``materialise_noise`` writes out the very normals and
uniforms the kernel uses as a ``StepNoise``, so the eager ``sim_step`` can be fed them (that
is how agreement is tested). They are the same in distribution as torch's, not the same
numbers: a fused run and an eager run with the same seed differ.

Streams per particle ``i``: 0..3 the process noise (n, e, vn, ve), 4 the resampling uniform,
5 the injection selector, 6..9 the injected prior draw. The observation noise of env ``b``
uses the reserved particle index ``OBS_INDEX``.

numba is imported here only; ``Simulator`` imports this module when ``backend="fused"`` is
first stepped, and the kernels compile on their first call (about 15 s, then cached on disk
by numba next to this file: under a second in later processes). Nothing compiles at import.
Supported: the bearing and front_back sensors, ``ess_fraction``, ``inject_fraction``,
``max_turn_deg``, any ``bins``/``obs_bins``, float32 on CPU. Elsewhere ``Simulator`` warns
and falls back to the compiled backend.
"""

from __future__ import annotations

import math
import os
import weakref

import numpy as np
import torch
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from bearingrl.sim.filter import FilterNoise
from bearingrl.sim.sensors import BearingSensor, FrontBackSensor
from bearingrl.sim.types import TABLE_COLUMNS, BeliefSummary, SimState, StepNoise

OBS_INDEX = (1 << 28) - 1  # reserved particle index for per-env draws (N must stay below it)
N_STREAMS = 10
MAX_PARTICLES = OBS_INDEX

SENSOR_BEARING = 0
SENSOR_FRONT_BACK = 1

# Fast-math for the vectorised passes only; the world step and the merge use strict IEEE
# arithmetic so that their comparisons match the eager reference exactly.
# numba caches the compiled kernels on disk (BEARINGRL_NUMBA_CACHE=0 turns that off, e.g.
# to inspect the generated assembly).
_CACHE = os.environ.get("BEARINGRL_NUMBA_CACHE", "1") != "0"
_FAST = dict(fastmath=True, error_model="numpy", cache=_CACHE)
_STRICT = dict(error_model="numpy", cache=_CACHE)
# Helpers used inside the particle loops are inlined by numba itself: LLVM's inliner leaves
# the larger ones as calls, and a call stops the loop from vectorising.
_INLINE = dict(_FAST, inline="always")

_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_F32 = ir.FloatType()


def _i32(v: int) -> ir.Constant:
    return ir.Constant(_I32, v & 0xFFFFFFFF)


def _i64(v: int) -> ir.Constant:
    return ir.Constant(_I64, v & 0xFFFFFFFFFFFFFFFF)


def _mix32(b: ir.IRBuilder, x):
    # A 32-bit xorshift-multiply finaliser (constants from Wellons' hash-prospector search;
    # full avalanche). Written as IR so that the arithmetic stays 32-bit and vectorises.
    x = b.xor(x, b.lshr(x, _i32(16)))
    x = b.mul(x, _i32(0x21F0AAAD))
    x = b.xor(x, b.lshr(x, _i32(15)))
    x = b.mul(x, _i32(0x735A2D97))
    return b.xor(x, b.lshr(x, _i32(15)))


def _hash_ir(b: ir.IRBuilder, i, s, k0, k1):
    """32-bit hash of counter ``10 i + s`` keyed by ``(k0, k1)``: a keyed Weyl step, one
    finaliser round, the second key word xor-ed in. (The per-env keys are themselves
    SplitMix64 outputs; a second round costs 40% more and changed none of the statistics.)"""
    c = b.add(b.mul(b.trunc(i, _I32), _i32(N_STREAMS)), b.trunc(s, _I32))
    x = b.add(b.mul(c, _i32(0x9E3779B9)), k0)
    return b.xor(_mix32(b, x), k1)


@intrinsic
def _uniform(typingctx, i, s, k0, k1):
    """Uniform in ``[0, 1)`` on the 2^-24 grid from the hash of ``(i, s)``."""
    sig = types.float32(types.int64, types.int64, types.uint32, types.uint32)

    def codegen(context, builder, signature, args):
        h = _hash_ir(builder, *args)
        f = builder.sitofp(builder.lshr(h, _i32(8)), _F32)
        return builder.fmul(f, ir.Constant(_F32, 2.0**-24))

    return sig, codegen


@intrinsic
def _uniform_open(typingctx, i, s, k0, k1):
    """Uniform in ``(0, 1)``: ``(v + 1/2) 2^-23`` with 23 hash bits ``v`` (exact in float32)."""
    sig = types.float32(types.int64, types.int64, types.uint32, types.uint32)

    def codegen(context, builder, signature, args):
        h = _hash_ir(builder, *args)
        f = builder.sitofp(builder.lshr(h, _i32(9)), _F32)
        f = builder.fadd(f, ir.Constant(_F32, 0.5))
        return builder.fmul(f, ir.Constant(_F32, 2.0**-23))

    return sig, codegen


@intrinsic
def _env_key(typingctx, key, b):
    """Two 32-bit keys for env ``b``: SplitMix64's finaliser of ``key + (b + 1) * gamma``."""
    sig = types.UniTuple(types.uint32, 2)(types.uint64, types.int64)

    def codegen(context, builder, signature, args):
        key, b = args
        z = builder.add(key, builder.mul(builder.add(b, _i64(1)), _i64(0x9E3779B97F4A7C15)))
        z = builder.mul(builder.xor(z, builder.lshr(z, _i64(30))), _i64(0xBF58476D1CE4E5B9))
        z = builder.mul(builder.xor(z, builder.lshr(z, _i64(27))), _i64(0x94D049BB133111EB))
        z = builder.xor(z, builder.lshr(z, _i64(31)))
        lo = builder.trunc(z, _I32)
        hi = builder.trunc(builder.lshr(z, _i64(32)), _I32)
        return context.make_tuple(builder, signature.return_type, [lo, hi])

    return sig, codegen


@intrinsic
def _split_float(typingctx, x):
    """``x = m 2^e`` for a positive normal float32: ``(m in [1, 2), e)`` as float32."""
    sig = types.UniTuple(types.float32, 2)(types.float32)

    def codegen(context, builder, signature, args):
        bits = builder.bitcast(args[0], _I32)
        e = builder.sub(builder.lshr(bits, _i32(23)), _i32(127))
        m = builder.or_(builder.and_(bits, _i32(0x7FFFFF)), _i32(0x3F800000))
        parts = [builder.bitcast(m, _F32), builder.sitofp(e, _F32)]
        return context.make_tuple(builder, signature.return_type, parts)

    return sig, codegen


@intrinsic
def _pow2(typingctx, n):
    """``2^n`` for an integral float32 ``n`` in [-126, 127]."""
    sig = types.float32(types.float32)

    def codegen(context, builder, signature, args):
        bits = builder.shl(builder.add(builder.fptosi(args[0], _I32), _i32(127)), _i32(23))
        return builder.bitcast(bits, _F32)

    return sig, codegen


@intrinsic
def _fmax(typingctx, a, b):
    """``llvm.maxnum`` with fast-math flags: the form of a max that LLVM vectorises as a reduction."""
    sig = types.float32(types.float32, types.float32)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(_F32, [_F32, _F32])
        fn = builder.module.declare_intrinsic("llvm.maxnum", [_F32], fnty)
        return builder.call(fn, args, fastmath=("fast",))

    return sig, codegen


f32 = np.float32
_ZERO, _HALF, _ONE, _TWO = f32(0.0), f32(0.5), f32(1.0), f32(2.0)
_SQRT2 = f32(math.sqrt(2.0))
_LN2 = f32(math.log(2.0))
_LN2_HI = f32(0.693145751953125)  # 12 bits: n * _LN2_HI is exact
_LN2_LO = f32(math.log(2.0) - 0.693145751953125)
_LOG2E = f32(1.0 / math.log(2.0))
_EXP_MIN = f32(-87.0)
_PI = f32(math.pi)
_HALF_PI = f32(math.pi / 2)
_QUARTER_PI = f32(math.pi / 4)
_TWO_PI = f32(2 * math.pi)
_TAN_PI_8 = f32(math.tan(math.pi / 8))
_TINY = f32(1e-30)
_FLOOR = f32(-1e30)  # = filter.LOG_WEIGHT_FLOOR
# atan(t) = t * g(t^2) on |t| <= tan(pi/8): least-squares fit at 400 Chebyshev nodes
# (max error 1.2e-9 with these float32 coefficients; done with numpy.polynomial.polyfit).
_AT0, _AT1, _AT2, _AT3, _AT4, _AT5 = (
    f32(1.0),
    f32(-0.3333330750465393),
    f32(0.19998210668563843),
    f32(-0.1423998326063156),
    f32(0.1057281419634819),
    f32(-0.060332417488098145),
)
_INV = tuple(f32(1.0 / k) for k in range(1, 10))
# sin(t) = t * p(t^2) and cos(t) = q(t^2) on |t| <= pi/4, fitted the same way (max errors
# 6e-9 and 5.5e-8).
_SN0, _SN1, _SN2, _SN3 = f32(1.0), f32(-0.16666650772094727), f32(0.008332036435604095), f32(-0.0001950396253960207)
_CS0, _CS1, _CS2, _CS3 = f32(1.0), f32(-0.4999985694885254), f32(0.04165502265095711), f32(-0.0013585843844339252)
# log(1 + x) = x * g(x) on [sqrt(1/2) - 1, sqrt(2) - 1], g of degree 7, fitted like the others
# (max error 6e-8): no division, unlike the atanh series.
_LG = (
    f32(0.9999999403953552), f32(-0.5000036358833313), f32(0.33335113525390625), f32(-0.24970071017742157),
    f32(0.19898565113544464), f32(-0.17247013747692108), f32(0.1623418927192688), f32(-0.10134056955575943),
)
_LG7 = _LG[7]
_LG_REST = (_LG[6], _LG[5], _LG[4], _LG[3], _LG[2], _LG[1], _LG[0])
_EXP_CUT = f32(-40.0)  # weights below e^-40 relative to the largest are set to 0 (no denormals)
_RESHIFT = f32(-5.0)  # below this maximum log-weight, exp is redone with the shift


@njit(**_INLINE)
def fast_log(x):
    """Natural log of a positive normal float32 (|error| < 1e-6 absolute)."""
    m, e = _split_float(x)
    big = f32(m > _SQRT2)
    m = m * (_ONE - _HALF * big)
    e = e + big
    x = m - _ONE  # in [sqrt(1/2) - 1, sqrt(2) - 1]
    g = _LG7
    for c in _LG_REST:
        g = g * x + c
    return e * _LN2 + x * g


@njit(**_INLINE)
def fast_exp(x):
    """``exp`` of a float32 ``x <= 0`` (relative error ~1e-7); 0 below -87."""
    xc = max(x, _EXP_MIN)
    n = np.floor(xc * _LOG2E + _HALF)
    r = (xc - n * _LN2_HI) - n * _LN2_LO  # |r| <= ln2 / 2
    p = _ONE + r * (_ONE + r * _INV[1] * (_ONE + r * _INV[2] * (_ONE + r * _INV[3] * (
        _ONE + r * _INV[4] * (_ONE + r * _INV[5] * (_ONE + r * _INV[6]))))))
    y = p * _pow2(n)
    return y if x >= _EXP_MIN else _ZERO


@njit(**_INLINE)
def fast_sincos_2pi(u):
    """``(cos 2 pi u, sin 2 pi u)`` for float32 ``u`` in [0, 1) (|error| < 1e-7)."""
    q = np.floor(u * f32(4.0) + _HALF)  # quadrant 0..4 (4 = 0)
    t = (u - q * f32(0.25)) * _TWO_PI  # |t| <= pi / 4
    t2 = t * t
    s = t * (_SN0 + t2 * (_SN1 + t2 * (_SN2 + t2 * _SN3)))
    c = _CS0 + t2 * (_CS1 + t2 * (_CS2 + t2 * _CS3))
    odd = (q == f32(1.0)) | (q == f32(3.0))
    cos_neg = f32((q == f32(1.0)) | (q == f32(2.0)))
    sin_neg = f32((q == f32(2.0)) | (q == f32(3.0)))
    cs = s if odd else c
    sn = c if odd else s
    return cs * (_ONE - _TWO * cos_neg), sn * (_ONE - _TWO * sin_neg)


@njit(**_INLINE)
def fast_abs_atan2(y, x):
    """``|atan2(y, x)|`` in [0, pi] for float32 inputs (|error| ~3e-7); 0 at the origin."""
    ax = abs(x)
    ay = abs(y)
    hi = max(ax, ay)
    lo = min(ax, ay)
    big = lo > _TAN_PI_8 * hi
    # t = a or (a - 1) / (a + 1) with a = lo / hi in [0, 1]: one division either way.
    t = (lo - hi if big else lo) / max(lo + hi if big else hi, _TINY)
    off = _QUARTER_PI if big else _ZERO
    t2 = t * t
    g = _AT0 + t2 * (_AT1 + t2 * (_AT2 + t2 * (_AT3 + t2 * (_AT4 + t2 * _AT5))))
    r = off + t * g
    r = _HALF_PI - r if ay > ax else r
    return _PI - r if x < _ZERO else r


@njit(**_INLINE)
def _normals(i, k0, k1):
    """The four standard normals (process noise) of particle ``i``: two Box-Muller pairs."""
    r0 = np.sqrt(f32(-2.0) * fast_log(_uniform_open(i, 0, k0, k1)))
    c0, s0 = fast_sincos_2pi(_uniform(i, 1, k0, k1))
    r1 = np.sqrt(f32(-2.0) * fast_log(_uniform_open(i, 2, k0, k1)))
    c1, s1 = fast_sincos_2pi(_uniform(i, 3, k0, k1))
    return r0 * c0, r0 * s0, r1 * c1, r1 * s1


@njit(**_INLINE)
def _obs_normal(k0, k1):
    r = np.sqrt(f32(-2.0) * fast_log(_uniform_open(OBS_INDEX, 0, k0, k1)))
    c, _ = fast_sincos_2pi(_uniform(OBS_INDEX, 1, k0, k1))
    return r * c


@njit(**_INLINE)
def _fold(x, size):
    """Fold a coordinate that left [0, size] back inside (``world.reflect_in_domain``)."""
    return min(max(size - abs(abs(x) - size), _ZERO), size)


@njit(**_INLINE)
def _particle_loglik(sensor, dn, de, cz, sz, ch, shh, front_z, c_a, c_b):
    """The sensor's log-likelihood of one particle at offset ``(dn, de)`` from the seeker (the
    one copy used by the simulator and the planner kernels). Bearing: ``-c_a delta^2`` with
    ``delta`` the angle between the particle's direction and the measured absolute bearing
    ``(cz, sz)``; front_back: ``c_a`` (log p) if the particle's side ``(ch, shh)`` agrees with
    ``front_z``, else ``c_b`` (log (1 - p))."""
    if sensor == SENSOR_BEARING:
        delta = fast_abs_atan2(de * cz - dn * sz, dn * cz + de * sz)
        return delta * delta * (-c_a)
    agree = (dn * ch + de * shh > _ZERO) == front_z
    return c_a if agree else c_b


# --------------------------------------------------------------------------- world step (scalar)


@njit(**_STRICT)
def _remainder(x, m):
    """``torch.remainder`` for float32 (floored modulo)."""
    return x - np.floor(x / m) * m


@njit(**_STRICT)
def _world_step(b, seeker, target, vel, fp, seeker_out, target_out):
    """Seeker and target of env ``b`` (``world.seeker_step`` and ``world.target_step``)."""
    dt, size, max_turn = fp[0], fp[1], fp[7]
    vn, ve = vel[b, 0], vel[b, 1]
    moving = max(abs(vn), abs(ve)) > _ZERO
    desired = np.arctan2(ve, vn)
    heading = seeker[b, 2]
    if max_turn < _ZERO:  # unlimited turning
        new_heading = desired if moving else heading
        pn = seeker[b, 0] + dt * vn
        pe = seeker[b, 1] + dt * ve
    else:
        turn = _remainder(desired - heading + _PI, _TWO_PI) - _PI
        if turn <= -_PI:
            turn += _TWO_PI
        turn = min(max(turn, -max_turn), max_turn)
        new_heading = heading + turn if moving else heading
        speed = np.sqrt(vn * vn + ve * ve)
        pn = seeker[b, 0] + dt * (np.cos(new_heading) * speed)
        pe = seeker[b, 1] + dt * (np.sin(new_heading) * speed)
    seeker_out[b, 0] = min(max(pn, _ZERO), size)
    seeker_out[b, 1] = min(max(pe, _ZERO), size)
    seeker_out[b, 2] = _remainder(new_heading, _TWO_PI)
    for c in range(2):
        v = target[b, 2 + c]
        x = target[b, c] + dt * v
        outside = (x < _ZERO) | (x > size)
        target_out[b, c] = min(max(size - abs(abs(x) - size), _ZERO), size) if outside else x
        target_out[b, 2 + c] = -v if outside else v


@njit(**_STRICT)
def _measure(sensor, sn, se, h, tn, te, noise, fp):
    """``sensor.measure`` for one env (``noise`` is standard normal or uniform)."""
    if sensor == SENSOR_BEARING:
        beta = np.arctan2(te - se, tn - sn)
        z = _remainder(beta - h + fp[6] * noise, _TWO_PI)
        return z - _TWO_PI if z >= _TWO_PI else z
    front = (tn - sn) * np.cos(h) + (te - se) * np.sin(h) > _ZERO
    flip = noise >= fp[6]
    return _ONE if front != flip else _ZERO


# --------------------------------------------------------------------------- particle passes


@njit(**_FAST)
def _pass_predict_weight(b, particles, logw_in, carry, k0, k1, fp, sensor, sn, se, h, z, q, lw, wts):
    """Pass A: predict into ``q [4, N]``, log-weights into ``lw`` and ``exp(lw - bound)`` into
    ``wts``, where ``bound = fp[16]`` is the sensor's largest log-likelihood (0 for the
    bearing, ``log p_correct`` for front_back; carried log-weights are stabilised to at most
    0). So no second pass is needed for the shift unless the maximum is far below the bound,
    where the caller redoes the exponentials with it (``_pass_exp``).
    Returns ``(max lw, sum wts, sum wts^2)``.
    """
    dt, size, qp, qv, c_a, c_b, bound = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[16]
    n = q.shape[1]
    p0, p1, p2, p3 = particles[0, b], particles[1, b], particles[2, b], particles[3, b]
    absolute = z + h
    cz, sz = np.cos(absolute), np.sin(absolute)
    ch, shh = np.cos(h), np.sin(h)
    front_z = z > _HALF
    best = _FLOOR
    s1 = _ZERO
    s2 = _ZERO
    for i in range(n):
        e0, e1, e2, e3 = _normals(i, k0, k1)
        xn = (p0[i] + dt * p2[i]) + qp * e0
        xe = (p1[i] + dt * p3[i]) + qp * e1
        vn = p2[i] + qv * e2
        ve = p3[i] + qv * e3
        out_n = (xn < _ZERO) | (xn > size)
        out_e = (xe < _ZERO) | (xe > size)
        fn = _fold(xn, size) if out_n else xn
        fe = _fold(xe, size) if out_e else xe
        vn = -vn if out_n else vn
        ve = -ve if out_e else ve
        q[0, i] = fn
        q[1, i] = fe
        q[2, i] = vn
        q[3, i] = ve
        w = _particle_loglik(sensor, fn - sn, fe - se, cz, sz, ch, shh, front_z, c_a, c_b)
        if carry:
            w = logw_in[b, i] + w
        w = max(w, _FLOOR)
        lw[i] = w
        best = _fmax(best, w)
        d = w - bound
        x = fast_exp(d) if d > _EXP_CUT else _ZERO
        wts[i] = x
        s1 += x
        s2 += x * x
    return best, s1, s2


@njit(**_FAST)
def _pass_exp(lw, best, w):
    """Pass B (only when ``max lw`` is far below 0): ``w = exp(lw - best)``; returns
    ``(sum w, sum w^2)``."""
    s1 = _ZERO
    s2 = _ZERO
    for i in range(lw.shape[0]):
        d = lw[i] - best
        # Below e^-40 a weight is under float32 resolution of any CDF it joins; cutting it
        # there keeps x * x out of the denormals (which cost ~100 cycles each on x86).
        x = fast_exp(d) if d > _EXP_CUT else _ZERO
        w[i] = x
        s1 += x
        s2 += x * x
    return s1, s2


@njit(**_STRICT)
def _pass_cumsum(w):
    """Pass C: in-place cumulative sum, accumulated in float64 (like torch's CPU cumsum)."""
    acc = 0.0
    for i in range(w.shape[0]):
        acc += w[i]
        w[i] = acc


@njit(**_STRICT)
def _pass_ancestors(cdf, k0, k1, below, cnt):
    """Pass D1: stratified resampling without binary search (``filter.stratified_resample_indices``).

    Point ``j`` sits at ``(j + u_j) / N`` of the normalised CDF. ``below[k]`` counts the points
    below particle ``k``'s scaled CDF ``s_k``: ``floor(s_k) + [u_floor(s_k) < s_k - floor(s_k)]``
    (vectorised: the uniform is hashed, not gathered; strict arithmetic, so the comparisons
    are the eager ones). The ancestor of point ``j`` is the number of particles with at most
    ``j`` points below them: here the histogram ``cnt [2, N + 1]`` of ``below`` (two
    interleaved copies, so that long runs of one value do not chain every increment through
    one memory word); ``_pass_gather`` takes its running sum.
    """
    n = cdf.shape[0]
    factor = f32(n) / cdf[n - 1]
    last = np.int32(n - 1)
    for k in range(n):
        scaled = cdf[k] * factor
        floor_k = min(np.int32(scaled), last)
        below[k] = floor_k + np.int32(_uniform(floor_k, 4, k0, k1) < scaled - f32(floor_k))
    half = n // 2
    for k in range(half):
        cnt[0, below[2 * k]] += 1
        cnt[1, below[2 * k + 1]] += 1
    if n % 2:
        cnt[0, below[n - 1]] += 1


@njit(**_STRICT)
def _pass_gather(b, cnt, q, out):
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


@njit(**_STRICT)
def _inject(i, k0, k1, fp, out, b, j):
    """Overwrite ``out[:, b, j]`` with a prior draw if particle ``i`` is selected for injection."""
    if _uniform(i, 5, k0, k1) < fp[11]:
        size = fp[1]
        c, s = fast_sincos_2pi(_uniform(i, 8, k0, k1))
        speed = _uniform(i, 9, k0, k1) * fp[10]
        out[0, b, j] = _uniform(i, 6, k0, k1) * size
        out[1, b, j] = _uniform(i, 7, k0, k1) * size
        out[2, b, j] = speed * c
        out[3, b, j] = speed * s
        return True
    return False


@njit(**_STRICT)
def _pass_inject(b, k0, k1, fp, out):
    """Replace the particles selected by stream 5 with prior draws (streams 6..9)."""
    for j in range(out.shape[2]):
        _inject(j, k0, k1, fp, out, b, j)


@njit(**_FAST)
def _pass_stats(b, out, sn, se, fp, ip, cells):
    """Pass D3: sums of the particles, the collision count, and the histogram cells of every
    particle: ``cells[0]`` in the ``bins^2`` grid, ``cells[1]`` in the ``obins^2`` one (the
    pooled cell ``(row // k, col // k)``, or its own binning when ``bins % obins != 0``)."""
    n = out.shape[2]
    bins, obins, separate = np.int32(ip[0]), np.int32(ip[1]), ip[2]
    bscale, oscale, d2, inv_k = fp[8], fp[9], fp[12], fp[15]
    zero = np.int32(0)
    s0 = s1 = s2 = s3 = _ZERO
    hits = 0
    for j in range(n):
        a0, a1 = out[0, b, j], out[1, b, j]
        s0 += a0
        s1 += a1
        s2 += out[2, b, j]
        s3 += out[3, b, j]
        dn = a0 - sn
        de = a1 - se
        hits += np.int32(dn * dn + de * de < d2)
        r = min(max(np.int32(a0 * bscale), zero), bins - np.int32(1))
        c = min(max(np.int32(a1 * bscale), zero), bins - np.int32(1))
        cells[0, j] = r * bins + c
        if separate:
            r = min(max(np.int32(a0 * oscale), zero), obins - np.int32(1))
            c = min(max(np.int32(a1 * oscale), zero), obins - np.int32(1))
        else:
            # floor((r + 1/2) / k) = r // k exactly, without an integer division
            r = np.int32((f32(r) + _HALF) * inv_k)
            c = np.int32((f32(c) + _HALF) * inv_k)
        cells[1, j] = r * obins + c
    return s0, s1, s2, s3, hits


@njit(**_STRICT)
def _count_cells(cells, counts, ocounts):
    """Histograms of ``cells[0]`` and ``cells[1]`` (added into ``counts``, ``ocounts``)."""
    for j in range(cells.shape[1]):
        counts[cells[0, j]] += 1
        ocounts[cells[1, j]] += 1


@njit(**_FAST)
def _entropy_counts(counts):
    """``sum c log c`` over the cells (vectorised); zeroes ``counts``."""
    acc = _ZERO
    for c in range(counts.shape[0]):
        fv = f32(counts[c])
        counts[c] = 0
        acc += fv * fast_log(max(fv, _ONE))  # 0 for empty and single cells
    return acc


@njit(**_FAST)
def _belief_from_counts(ocounts, scale, belief, b):
    """``belief[b] = scale * ocounts`` (as ``obins x obins``); zeroes ``ocounts``."""
    obins = belief.shape[1]
    for r in range(obins):
        for c in range(obins):
            belief[b, r, c] = f32(ocounts[r * obins + c]) * scale
            ocounts[r * obins + c] = 0


@njit(**_STRICT)
def _weighted_stats(b, out, w, sn, se, fp, ip, hist):
    """Statistics of ``out[:, b]`` under normalised weights ``w``: histograms into
    ``hist[0]`` (and ``hist[1]`` when separate), returns ``(means..., collision mass)``."""
    n = w.shape[0]
    bins, obins, separate = ip[0], ip[1], ip[2]
    bscale, oscale, d2 = fp[8], fp[9], fp[12]
    s0 = s1 = s2 = s3 = coll = 0.0
    for j in range(n):
        wj = w[j]
        a0, a1 = out[0, b, j], out[1, b, j]
        s0 += wj * a0
        s1 += wj * a1
        s2 += wj * out[2, b, j]
        s3 += wj * out[3, b, j]
        dn = a0 - sn
        de = a1 - se
        if dn * dn + de * de < d2:
            coll += wj
        r = min(max(int(a0 * bscale), 0), bins - 1)
        c = min(max(int(a1 * bscale), 0), bins - 1)
        hist[0, r * bins + c] += wj
        if separate:
            r = min(max(int(a0 * oscale), 0), obins - 1)
            c = min(max(int(a1 * oscale), 0), obins - 1)
            hist[1, r * obins + c] += wj
    return s0, s1, s2, s3, coll


@njit(**_FAST)
def _entropy_weighted(hist, m):
    """``sum p log p`` over the first ``m`` cells of ``hist`` (vectorised)."""
    acc = _ZERO
    for c in range(m):
        p = f32(hist[c])
        acc += p * fast_log(max(p, _TINY)) if p > _ZERO else _ZERO
    return acc


@njit(**_STRICT)
def _summarise_weighted(hist, separate, bins, obins, belief, b):
    """The belief from the weighted histogram(s) ``hist``, which are zeroed."""
    if not separate:
        k = bins // obins
        for rr in range(obins):
            for cc in range(obins):
                total = 0.0
                for r in range(rr * k, rr * k + k):
                    for c in range(cc * k, cc * k + k):
                        total += hist[0, r * bins + c]
                belief[b, rr, cc] = total
    else:
        for r in range(obins):
            for c in range(obins):
                belief[b, r, c] = hist[1, r * obins + c]
    hist[:] = 0.0


@njit(**_STRICT)
def _keep_predicted(b, q, lw, best, shift, w, s1, inject, k0, k1, fp, out, logw_out):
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


@njit(**_STRICT)
def _step_kernel(
    particles, logw_in, carry, seeker, target, vel, key_arr, fp, ip,
    fscratch, iscratch, cells, counts, ocounts, hist,
    out, logw_out, seeker_out, target_out, z_out, ecm, mean, near, belief, table,
):
    """The whole step for every env.

    Scratch (kept zero where stated, reused across calls): ``fscratch [6, N]`` (predicted
    particles, log-weights, weights/CDF), ``iscratch [3, N + 1]`` int32 (below; two rows of
    counts, zero), ``cells [2, N]``, ``counts [bins^2]`` and ``ocounts [obins^2]`` (zero),
    ``hist [2, bins^2]`` (zero). Outputs: ``ecm [3, B]`` = entropy_norm, tracking error,
    collision fraction; ``mean [B, 4]``; ``logw_out`` only when ``ip[4]`` (ESS) is set;
    ``table [B, 10]``, ``simulator.step_table`` of the new state (``_table_row``).
    """
    n_env = particles.shape[1]
    n = particles.shape[2]
    bins, obins, separate, sensor, ess, inject = ip[0], ip[1], ip[2], ip[3], ip[4], ip[5]
    key = np.uint64(key_arr[0])
    q = fscratch[0:4]
    lw = fscratch[4]
    w = fscratch[5]
    below = iscratch[0]
    cnt = iscratch[1:3]
    inv_n = 1.0 / n
    log_n = math.log(n)
    inv_log_m = fp[13]
    for b in range(n_env):
        k0, k1 = _env_key(key, b)
        _world_step(b, seeker, target, vel, fp, seeker_out, target_out)
        sn, se, h = seeker_out[b, 0], seeker_out[b, 1], seeker_out[b, 2]
        tn, te = target_out[b, 0], target_out[b, 1]
        noise = _obs_normal(k0, k1) if sensor == SENSOR_BEARING else _uniform(OBS_INDEX, 4, k0, k1)
        z = _measure(sensor, sn, se, h, tn, te, noise, fp)
        z_out[b] = z
        dtn, dte = tn - sn, te - se
        near[b] = dtn * dtn + dte * dte < fp[12]
        best, s1, s2 = _pass_predict_weight(b, particles, logw_in, carry, k0, k1, fp, sensor, sn, se, h, z, q, lw, w)
        shift = fp[16]
        if best < shift + _RESHIFT:
            s1, s2 = _pass_exp(lw, best, w)
            shift = best
        if not ess or s1 * s1 / s2 < fp[14]:  # ESS = (sum w)^2 / sum w^2
            _pass_cumsum(w)
            _pass_ancestors(w, k0, k1, below, cnt)
            _pass_gather(b, cnt, q, out)
            if inject:
                _pass_inject(b, k0, k1, fp, out)
            m0, m1, m2, m3, hits = _pass_stats(b, out, sn, se, fp, ip, cells)
            _count_cells(cells, counts, ocounts)
            acc = _entropy_counts(counts)
            _belief_from_counts(ocounts, f32(inv_n), belief, b)
            ecm[0, b] = min(max(1.0 - (log_n - acc * inv_n) * inv_log_m, 0.0), 1.0)
            ecm[2, b] = hits * inv_n
            m0, m1, m2, m3 = m0 * inv_n, m1 * inv_n, m2 * inv_n, m3 * inv_n
            if ess:
                logw_out[b, :] = 0.0
        else:
            _keep_predicted(b, q, lw, best, shift, w, s1, inject, k0, k1, fp, out, logw_out)
            m0, m1, m2, m3, coll = _weighted_stats(b, out, w, sn, se, fp, ip, hist)
            plogp = _entropy_weighted(hist[0], bins * bins)
            ecm[0, b] = min(max(1.0 + plogp * inv_log_m, 0.0), 1.0)
            ecm[2, b] = coll
            _summarise_weighted(hist, separate, bins, obins, belief, b)
        mean[b, 0], mean[b, 1], mean[b, 2], mean[b, 3] = m0, m1, m2, m3
        en = mean[b, 0] - tn
        ee = mean[b, 1] - te
        ecm[1, b] = np.sqrt(en * en + ee * ee)
        _table_row(b, ecm, seeker_out, fp, table)


@njit(**_INLINE)
def _table_row(b, ecm, seeker, fp, table):
    """Row ``b`` of ``simulator.step_table`` (``TABLE_COLUMNS``), as its torch ops compute it:
    the reward terms, the tracking error, eq. 10 with ``fp[18:21]`` and the seeker's pose."""
    entropy, err = ecm[0, b], ecm[1, b]
    tracking = min(max(_ONE - err * fp[17], _ZERO), _ONE)
    collision = _ONE - ecm[2, b]
    table[b, 0] = entropy
    table[b, 1] = tracking
    table[b, 2] = collision
    table[b, 3] = err
    table[b, 4] = entropy
    table[b, 5] = (entropy * fp[18] + tracking * fp[19]) + collision * fp[20]
    h = seeker[b, 2]
    table[b, 6] = seeker[b, 0] * fp[21]
    table[b, 7] = seeker[b, 1] * fp[21]
    table[b, 8] = np.sin(h)
    table[b, 9] = np.cos(h)


@njit(**_FAST)
def _noise_kernel(key, n, sensor, process, resample, inject, obs):
    """Materialise the kernel's random numbers (``process [4, B, N]``, ``resample [B, N]``,
    ``inject [5, B, N]`` or a dummy, ``obs [B]``)."""
    with_inject = inject.shape[1] == process.shape[1]
    for b in range(process.shape[1]):
        k0, k1 = _env_key(key, b)
        obs[b] = _obs_normal(k0, k1) if sensor == SENSOR_BEARING else _uniform(OBS_INDEX, 4, k0, k1)
        for i in range(n):
            e0, e1, e2, e3 = _normals(i, k0, k1)
            process[0, b, i] = e0
            process[1, b, i] = e1
            process[2, b, i] = e2
            process[3, b, i] = e3
            resample[b, i] = _uniform(i, 4, k0, k1)
        if with_inject:
            for s in range(5):
                for i in range(n):
                    inject[s, b, i] = _uniform(i, 5 + s, k0, k1)


# --------------------------------------------------------------------------- torch glue


def draw_step_key(generator: torch.Generator | None) -> int:
    """One 63-bit step key from ``generator``, drawn as ``FusedStep`` draws it."""
    return int(torch.empty(1, dtype=torch.int64).random_(generator=generator).item())


def _sensor_code(sensor) -> int | None:
    if type(sensor) is BearingSensor:
        return SENSOR_BEARING
    if type(sensor) is FrontBackSensor:
        return SENSOR_FRONT_BACK
    return None


def unsupported_reason(params, sensor, device) -> str | None:
    """Why the fused kernel cannot run this configuration (``None`` if it can)."""
    if torch.device(device).type != "cpu":
        return f"the fused kernels are CPU-only (numba), got device {torch.device(device)}"
    if _sensor_code(sensor) is None:
        return f"the fused kernel knows the bearing and front_back sensors, got {type(sensor).__name__}"
    if params.filter.n_particles >= MAX_PARTICLES:
        return f"the fused kernel supports fewer than {MAX_PARTICLES} particles"
    return None


def materialise_noise(key: int, batch: int, params, sensor) -> StepNoise:
    """The random inputs the fused step uses with ``key``, as the eager ``StepNoise``."""
    n = params.filter.n_particles
    code = _sensor_code(sensor)
    process = torch.empty(4, batch, n)
    resample = torch.empty(batch, n)
    with_inject = params.filter.inject_fraction > 0.0
    inject = torch.empty(5, batch, n) if with_inject else torch.empty(5, 1, 1)
    obs = torch.empty(batch)
    _noise_kernel(np.uint64(key), n, code, process.numpy(), resample.numpy(), inject.numpy(), obs.numpy())
    return StepNoise(obs, FilterNoise(process, resample, inject if with_inject else None))


def _as_numpy(t: torch.Tensor) -> np.ndarray:
    """A C-contiguous float32 numpy view (or copy) of a CPU tensor."""
    if t.dtype != torch.float32:
        t = t.to(torch.float32)
    view = t.detach().numpy()
    # One memory layout only: every other layout would compile the kernel once more.
    return view if view.flags.c_contiguous else np.ascontiguousarray(view)


class FusedStep:
    """The fused ``step_and_summarise`` for one ``SimParams`` and sensor (CPU, float32).

    ``__call__(state, velocity_ne, generator)`` draws one step key from ``generator`` and
    returns ``(SimState, z, BeliefSummary)``, equal (to float tolerance) to the eager
    ``step_and_summarise`` fed ``materialise_noise(key, ...)``. ``step_with_key`` takes the
    key directly. Owns scratch buffers: one instance serves one thread at a time.
    """

    def __init__(self, params, sensor):
        reason = unsupported_reason(params, sensor, "cpu")
        if reason is not None:
            raise ValueError(reason)
        fp, code = params.filter, _sensor_code(sensor)
        if code == SENSOR_BEARING:
            c_a, c_b, c_m = sensor._half_inv_var, 0.0, sensor.sigma_rad
        else:
            c_a, c_b, c_m = sensor._log_right, sensor._log_wrong, sensor.p_correct
        n, bins, obins = fp.n_particles, params.bins, params.obs_bins
        separate = bins % obins != 0
        self.params = params
        self.n = n
        self.ess = fp.ess_fraction is not None
        self.fp = np.array(
            [
                fp.dt_s, fp.domain_size_m, fp.pos_noise_m, fp.vel_noise_mps, c_a, c_b, c_m,
                -1.0 if params.max_turn_rad is None else params.max_turn_rad,
                bins / fp.domain_size_m, obins / fp.domain_size_m, fp.speed_max_mps,
                fp.inject_fraction, params.safe_distance_m**2, 1.0 / math.log(bins**2),
                (fp.ess_fraction or 0.0) * n, 1.0 / (bins // obins), c_a if code == SENSOR_FRONT_BACK else 0.0,
                # 17-21: what ``simulator.step_table`` needs
                1.0 / (fp.domain_size_m * math.sqrt(2.0)), *params.reward_weights, 1.0 / fp.domain_size_m,
            ],
            dtype=np.float32,
        )
        self.ip = np.array([bins, obins, separate, code, self.ess, fp.inject_fraction > 0.0], dtype=np.int64)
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
        return _as_numpy(t)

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
            particles, self._numpy(state.logw) if carry else self._dummy, carry,
            self._numpy(state.seeker), self._numpy(state.target), _as_numpy(velocity_ne), key_np,
            self.fp, self.ip,
            self._fscratch, self._iscratch, self._cells, self._counts, self._ocounts, self._hist,
            out, logw, seeker, target, z, ecm, mean, near, belief, table,
        )
        tensor = torch.from_numpy
        summary = BeliefSummary(
            entropy_norm=tensor(ecm[0]), tracking_error_m=tensor(ecm[1]), collision_fraction=tensor(ecm[2]),
            near_collision=tensor(near), mean=tensor(mean), belief=tensor(belief), table=tensor(table),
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
