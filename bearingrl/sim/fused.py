"""The "fused" CPU backend: one numba kernel per step, same model as the eager reference.

Per environment (a serial loop over ``B``; all scratch stays in cache) the kernel runs

1. the world step (seeker, target, measurement; scalar code);
2. **pass A**, vectorised: counter-based random numbers, Box-Muller normals, prediction with
   reflection, the log-likelihood, carried log-weights, the running maximum, the resampling
   uniforms;
3. **pass B**, vectorised: ``exp`` of the stabilised log-weights (and their sums for the ESS);
4. **pass C**: the cumulative sum (accumulated in float64, as torch's CPU cumsum does);
5. **pass D**: stratified resampling as a two-pointer merge of the sorted points against the
   CDF (no binary search), fused with the gather, prior injection, the histogram (integer
   counts), the mean and the collision count; then the entropy from a ``c log c`` table on
   the counts and the pooled belief observation.

No ``exp``/``log``/``atan2``/``sin``/``cos`` from libm inside the particle loops: numba cannot
vectorise libm calls, so the passes use small polynomial versions written here (accurate to a
few float32 ulps; tested against numpy in ``tests/test_fused.py``). They vectorise to AVX2.

Random numbers come from a counter-based generator: every number is a keyed hash of
``(particle index, stream)``, keyed by a per-env key mixed from ``(step key, env index)``
with SplitMix64's finaliser. The step key is one 63-bit integer drawn from the env's
``torch.Generator`` (``draw_step_key``), so ``set_seed`` reproduces runs exactly.
``materialise_noise`` writes out the very normals and uniforms the kernel uses as a
``StepNoise``, so the eager ``sim_step`` can be fed them (that is how agreement is tested).
The resampling uniforms of the fused backend are the same in distribution as the eager ones,
but not the same numbers: a fused run and an eager run with the same seed differ.

Streams per particle ``i``: 0..3 the process noise (n, e, vn, ve), 4 the resampling uniform,
5 the injection selector, 6..9 the injected prior draw. The observation noise of env ``b``
uses the reserved particle index ``OBS_INDEX``.

numba is imported here only; ``Simulator`` imports this module when ``backend="fused"`` is
asked for, and the kernels compile on their first call (a few seconds, then cached on disk
by numba for later processes). Nothing compiles at import.
"""

from __future__ import annotations

import math
import os

import numpy as np
import torch
from numba import njit, types
from numba.extending import intrinsic
from llvmlite import ir

from bearingrl.sim.filter import FilterNoise
from bearingrl.sim.sensors import BearingSensor, FrontBackSensor
from bearingrl.sim.simulator import BeliefSummary, SimState, StepNoise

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
_EXP_CUT = f32(-40.0)  # weights below e^-40 relative to the largest are set to 0 (no denormals)


@njit(**_INLINE)
def fast_log(x):
    """Natural log of a positive normal float32 (|error| < 1e-6 absolute)."""
    m, e = _split_float(x)
    big = f32(m > _SQRT2)
    m = m * (_ONE - _HALF * big)
    e = e + big
    s = (m - _ONE) / (m + _ONE)  # |s| <= 0.1716
    s2 = s * s
    p = s2 * (_INV[2] + s2 * (_INV[4] + s2 * (_INV[6] + s2 * _INV[8])))
    return e * _LN2 + _TWO * s * (_ONE + p)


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
def _pass_predict_weight(b, particles, logw_in, carry, k0, k1, fp, sensor, sn, se, h, z, q, lw):
    """Pass A: predict into ``q [4, N]``, log-weights into ``lw``; returns their maximum."""
    dt, size, qp, qv, c_a, c_b = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5]
    n = q.shape[1]
    p0, p1, p2, p3 = particles[0, b], particles[1, b], particles[2, b], particles[3, b]
    absolute = z + h
    cz, sz = np.cos(absolute), np.sin(absolute)
    ch, shh = np.cos(h), np.sin(h)
    front_z = z > _HALF
    best = _FLOOR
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
        dn = fn - sn
        de = fe - se
        if sensor == SENSOR_BEARING:
            delta = fast_abs_atan2(de * cz - dn * sz, dn * cz + de * sz)
            w = delta * delta * (-c_a)
        else:
            agree = (dn * ch + de * shh > _ZERO) == front_z
            w = c_a if agree else c_b
        if carry:
            w = logw_in[b, i] + w
        w = max(w, _FLOOR)
        lw[i] = w
        best = _fmax(best, w)
    return best


@njit(**_FAST)
def _pass_exp(lw, best, w):
    """Pass B: ``w = exp(lw - best)``; returns ``(sum w, sum w^2)``."""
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
def _pass_ancestors(cdf, k0, k1, below, anc):
    """Pass D1: stratified resampling without binary search (``filter.stratified_resample_indices``).

    Point ``j`` sits at ``(j + u_j) / N`` of the normalised CDF. ``below[k]`` counts the points
    below particle ``k``'s scaled CDF ``s_k``: ``floor(s_k) + [u_floor(s_k) < s_k - floor(s_k)]``
    (vectorised: the uniform is hashed, not gathered; strict arithmetic, so the comparisons
    are the eager ones). The ancestor of
    point ``j`` is the number of particles with at most ``j`` points below them: a histogram
    of ``below`` and its running sum, both branch-free.
    """
    n = cdf.shape[0]
    factor = f32(n) / cdf[n - 1]
    last = n - 1
    for k in range(n):
        scaled = cdf[k] * factor
        floor_k = min(int(scaled), last)
        below[k] = floor_k + (_uniform(floor_k, 4, k0, k1) < scaled - f32(floor_k))
    anc[:] = 0
    for k in range(n):
        c = below[k]
        if c < n:
            anc[c] += 1
    acc = 0
    for j in range(n):
        acc += anc[j]
        anc[j] = min(acc, last)


@njit(**_FAST)
def _pass_gather(b, anc, q, out):
    """Pass D2: ``out[:, b, j] = q[:, anc[j]]``."""
    for j in range(anc.shape[0]):
        k = anc[j]
        out[0, b, j] = q[0, k]
        out[1, b, j] = q[1, k]
        out[2, b, j] = q[2, k]
        out[3, b, j] = q[3, k]


@njit(**_STRICT)
def _pass_inject(b, k0, k1, fp, out):
    """Replace the particles selected by stream 5 with prior draws (streams 6..9)."""
    for j in range(out.shape[2]):
        _inject(j, k0, k1, fp, out, b, j)


@njit(**_FAST)
def _pass_stats(b, out, sn, se, fp, ip, cell, ocell):
    """Pass D3: sums of the particles, collision count and histogram cell of each particle
    (``cell``, ``ocell`` for a separate observation histogram). Returns the five sums."""
    n = out.shape[2]
    bins, obins, separate = ip[0], ip[1], ip[2]
    bscale, oscale, d2 = fp[8], fp[9], fp[12]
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
        r = min(max(np.int32(a0 * bscale), np.int32(0)), np.int32(bins - 1))
        c = min(max(np.int32(a1 * bscale), np.int32(0)), np.int32(bins - 1))
        cell[j] = r * np.int32(bins) + c
        if separate:
            r = min(max(np.int32(a0 * oscale), np.int32(0)), np.int32(obins - 1))
            c = min(max(np.int32(a1 * oscale), np.int32(0)), np.int32(obins - 1))
            ocell[j] = r * np.int32(obins) + c
    return s0, s1, s2, s3, hits


@njit(**_STRICT)
def _count_cells(cell, counts):
    """Histogram of ``cell`` into ``counts [4, M]`` (four interleaved copies, so that runs of
    one cell do not chain every increment through the same memory word); returns nothing."""
    n = cell.shape[0]
    m = n - n % 4
    for j in range(0, m, 4):
        counts[0, cell[j]] += 1
        counts[1, cell[j + 1]] += 1
        counts[2, cell[j + 2]] += 1
        counts[3, cell[j + 3]] += 1
    for j in range(m, n):
        counts[0, cell[j]] += 1


@njit(**_STRICT)
def _fold_counts(counts4, counts):
    """``counts = counts4.sum(0)``; zeroes ``counts4``."""
    for c in range(counts.shape[0]):
        counts[c] = counts4[0, c] + counts4[1, c] + counts4[2, c] + counts4[3, c]
        counts4[0, c] = counts4[1, c] = counts4[2, c] = counts4[3, c] = 0


@njit(**_STRICT)
def _weighted_stats(b, out, w, sn, se, fp, ip, hist, ohist):
    """Weighted statistics of ``out[:, b]`` with normalised weights ``w``: histograms into
    ``hist`` / ``ohist`` (float64), returns ``(means..., collision mass)``."""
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
        hist[r * bins + c] += wj
        if separate:
            r = min(max(int(a0 * oscale), 0), obins - 1)
            c = min(max(int(a1 * oscale), 0), obins - 1)
            ohist[r * obins + c] += wj
    return s0, s1, s2, s3, coll


@njit(**_FAST)
def _entropy_weighted(hist, inv_log_m):
    """``H_n`` of a normalised float histogram (vectorised ``p log p``); zeroes ``hist``."""
    acc = _ZERO
    for c in range(hist.shape[0]):
        p = f32(hist[c])
        acc += p * fast_log(max(p, _TINY)) if p > _ZERO else _ZERO
    return min(max(_ONE + acc * inv_log_m, _ZERO), _ONE)


@njit(**_STRICT)
def _pool(counts, scale, bins, obins, belief, b):
    """Add ``counts * scale`` into ``belief[b]`` (sum-pooling ``bins`` to ``obins``)."""
    k = bins // obins
    for r in range(bins):
        for c in range(bins):
            v = counts[r * bins + c]
            if v != 0:
                belief[b, r // k, c // k] += v * scale


@njit(**_STRICT)
def _unpool(counts, scale, obins, belief, b):
    for r in range(obins):
        for c in range(obins):
            belief[b, r, c] = counts[r * obins + c] * scale


@njit(**_STRICT)
def _step_kernel(
    particles, logw_in, carry, seeker, target, vel, key, fp, ip, clogc,
    out, logw_out, seeker_out, target_out, z_out, stats, near, belief,
):
    """The whole step for every env. ``stats [B, 7]``: entropy_norm, tracking error,
    collision fraction, mean (4). ``logw_out`` is written when ``ess`` is on (``ip[4]``)."""
    n_env = particles.shape[1]
    n = particles.shape[2]
    bins, obins, separate, sensor, ess, inject = ip[0], ip[1], ip[2], ip[3], ip[4], ip[5]
    q = np.empty((4, n), dtype=np.float32)
    lw = np.empty(n, dtype=np.float32)
    w = np.empty(n, dtype=np.float32)
    below = np.empty(n, dtype=np.int64)
    anc = np.empty(n + 1, dtype=np.int64)
    cell = np.empty(n, dtype=np.int32)
    ocell = np.empty(n if separate else 1, dtype=np.int32)
    counts4 = np.zeros((4, bins * bins), dtype=np.int64)
    ocounts4 = np.zeros((4, obins * obins if separate else 1), dtype=np.int64)
    counts = np.zeros(bins * bins, dtype=np.int64)
    ocounts = np.zeros(obins * obins if separate else 1, dtype=np.int64)
    hist = np.zeros(bins * bins if ess else 1, dtype=np.float64)
    ohist = np.zeros(obins * obins if (ess and separate) else 1, dtype=np.float64)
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
        best = _pass_predict_weight(b, particles, logw_in, carry, k0, k1, fp, sensor, sn, se, h, z, q, lw)
        s1, s2 = _pass_exp(lw, best, w)
        redo = True
        if ess:
            redo = s1 * s1 / s2 < fp[14]  # ESS = (sum w)^2 / sum w^2
        for c in range(obins):
            for d in range(obins):
                belief[b, c, d] = 0.0
        if redo:
            _pass_cumsum(w)
            _pass_ancestors(w, k0, k1, below, anc)
            _pass_gather(b, anc, q, out)
            if inject:
                _pass_inject(b, k0, k1, fp, out)
            m0, m1, m2, m3, hits = _pass_stats(b, out, sn, se, fp, ip, cell, ocell)
            _count_cells(cell, counts4)
            _fold_counts(counts4, counts)
            if separate:
                _count_cells(ocell, ocounts4)
                _fold_counts(ocounts4, ocounts)
            acc = 0.0
            for c in range(bins * bins):
                acc += clogc[counts[c]]
            stats[b, 0] = min(max(1.0 - (log_n - acc * inv_n) * inv_log_m, 0.0), 1.0)
            stats[b, 2] = hits * inv_n
            if separate:
                _unpool(ocounts, inv_n, obins, belief, b)
                ocounts[:] = 0
            else:
                _pool(counts, inv_n, bins, obins, belief, b)
            counts[:] = 0
            if ess:
                logw_out[b, :] = 0.0
        else:
            # Keep the predicted particles and their weights; injected particles carry the
            # average weight S / N (eager: logsumexp(logw) - log N with max(logw) = 0).
            total = 0.0
            mean_w = s1 / n
            log_mean_w = math.log(mean_w)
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
            scale = 1.0 / total
            for j in range(n):
                w[j] = w[j] * scale
            m0, m1, m2, m3, coll = _weighted_stats(b, out, w, sn, se, fp, ip, hist, ohist)
            stats[b, 0] = _entropy_weighted(hist, inv_log_m)
            stats[b, 2] = coll
            if separate:
                _unpool(ohist, 1.0, obins, belief, b)
                ohist[:] = 0.0
            else:
                _pool(hist, 1.0, bins, obins, belief, b)
            hist[:] = 0.0
            inv_n_w = 1.0
            m0, m1, m2, m3 = m0 * inv_n_w, m1 * inv_n_w, m2 * inv_n_w, m3 * inv_n_w
        if redo:
            m0, m1, m2, m3 = m0 * inv_n, m1 * inv_n, m2 * inv_n, m3 * inv_n
        stats[b, 3], stats[b, 4], stats[b, 5], stats[b, 6] = m0, m1, m2, m3
        en = f32(stats[b, 3]) - tn
        ee = f32(stats[b, 4]) - te
        stats[b, 1] = np.sqrt(en * en + ee * ee)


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
    """One 63-bit step key from ``generator`` (the only draw the fused step makes)."""
    return int(torch.randint(0, 2**63 - 1, (1,), generator=generator, dtype=torch.int64).item())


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


def _clogc_table(n: int) -> np.ndarray:
    c = np.arange(n + 1, dtype=np.float64)
    return c * np.log(np.maximum(c, 1.0))


class FusedStep:
    """The fused ``step_and_summarise`` for one ``SimParams`` and sensor (CPU, float32).

    ``__call__(state, velocity_ne, key)`` returns ``(SimState, z, BeliefSummary)`` like
    ``simulator.step_and_summarise`` given ``materialise_noise(key, ...)``.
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
        separate = params.bins % params.obs_bins != 0
        self.params = params
        self.n = fp.n_particles
        self.ess = fp.ess_fraction is not None
        self.fp = np.array(
            [
                fp.dt_s, fp.domain_size_m, fp.pos_noise_m, fp.vel_noise_mps, c_a, c_b, c_m,
                -1.0 if params.max_turn_rad is None else params.max_turn_rad,
                params.bins / fp.domain_size_m, params.obs_bins / fp.domain_size_m, fp.speed_max_mps,
                fp.inject_fraction, params.safe_distance_m**2, 1.0 / math.log(params.bins**2),
                (fp.ess_fraction or 0.0) * fp.n_particles,
            ],
            dtype=np.float32,
        )
        self.ip = np.array(
            [params.bins, params.obs_bins, separate, code, self.ess, fp.inject_fraction > 0.0], dtype=np.int64
        )
        self.clogc = _clogc_table(self.n)
        self._dummy = np.zeros((1, 1), dtype=np.float32)

    def __call__(self, state, velocity_ne: torch.Tensor, key: int):
        particles = state.particles.contiguous()
        batch = particles.shape[1]
        obins = self.params.obs_bins
        out = torch.empty_like(particles)
        seeker = torch.empty(batch, 3)
        target = torch.empty(batch, 4)
        z = torch.empty(batch)
        stats = torch.empty(batch, 7)
        near = torch.empty(batch, dtype=torch.bool)
        belief = torch.empty(batch, obins, obins)
        carry = state.logw is not None
        logw_in = state.logw.contiguous().numpy() if carry else self._dummy
        logw = torch.empty(batch, self.n) if self.ess else None
        _step_kernel(
            particles.numpy(), logw_in, carry,
            state.seeker.contiguous().numpy(), state.target.contiguous().numpy(),
            velocity_ne.to(torch.float32).contiguous().numpy(), np.uint64(key),
            self.fp, self.ip, self.clogc,
            out.numpy(), self._dummy if logw is None else logw.numpy(),
            seeker.numpy(), target.numpy(), z.numpy(), stats.numpy(), near.numpy(), belief.numpy(),
        )
        summary = BeliefSummary(
            entropy_norm=stats[:, 0], tracking_error_m=stats[:, 1], collision_fraction=stats[:, 2],
            near_collision=near, mean=stats[:, 3:7], belief=belief,
        )
        return SimState(seeker, target, out, logw), z, summary
