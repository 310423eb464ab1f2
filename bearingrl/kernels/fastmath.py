"""Fast math for the fused kernels, and the options every kernel is compiled with.

No ``exp``/``log``/``atan2``/``sin``/``cos`` from libm inside the particle loops: numba cannot
vectorise libm calls, so the passes use the small polynomial versions written here (accurate
to a few float32 ulps; tested against numpy in ``tests/test_fused.py``): ``fast_log``,
``fast_exp``, ``fast_sincos_2pi`` and ``fast_abs_atan2``, with ``fmax`` (a maximum LLVM
vectorises as a reduction). The float32 constants the kernels share are declared here once.

Options: ``FAST`` (fast-math) for the vectorised passes only; ``STRICT`` (IEEE arithmetic)
for the world step and the merge, so that their comparisons match the eager reference
exactly; ``INLINE`` (``FAST`` inlined by numba itself) for the helpers used inside the
particle loops: LLVM's inliner leaves the larger ones as calls, and a call stops the loop
from vectorising. ``CACHE``: numba caches the compiled kernels on disk
(``BEARINGRL_NUMBA_CACHE=0`` turns that off, e.g. to inspect the generated assembly).
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

CACHE = os.environ.get("BEARINGRL_NUMBA_CACHE", "1") != "0"


KERNELS_DIR = Path(__file__).resolve().parent


def drop_stale_cache(folder: Path = KERNELS_DIR) -> bool:
    """Delete numba's cached kernels in ``folder/__pycache__`` when any kernel module changed.

    numba checks only the file that defines a cached function, not those of the functions it
    inlines, so an edit of ``filter.py`` would leave the cached step kernel stale. A stamp of all
    the modules' sources (``kernels-source.sha256``) sits beside the cache; a mismatch drops
    every ``*.nbi``/``*.nbc`` file. Returns True if it dropped them. Never raises on an
    unwritable folder (an installed package: numba then caches elsewhere, and the sources do
    not change)."""
    digest = hashlib.sha256()
    for module in sorted(folder.glob("*.py")):
        digest.update(module.name.encode() + b"\0" + module.read_bytes())
    cache = folder / "__pycache__"
    stamp = cache / "kernels-source.sha256"
    try:
        if stamp.is_file() and stamp.read_text().strip() == digest.hexdigest():
            return False
        cache.mkdir(exist_ok=True)
        for compiled in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            compiled.unlink(missing_ok=True)
        stamp.write_text(digest.hexdigest() + "\n")
    except OSError:
        return False
    return True


if CACHE:
    drop_stale_cache()
FAST = dict(fastmath=True, error_model="numpy", cache=CACHE)
STRICT = dict(error_model="numpy", cache=CACHE)
INLINE = dict(FAST, inline="always")

# LLVM IR types and constants for the intrinsics (here and in ``rng``).
IR_I32 = ir.IntType(32)
IR_I64 = ir.IntType(64)
IR_F32 = ir.FloatType()


def ir_i32(v: int) -> ir.Constant:
    """A 32-bit IR constant (``v`` modulo 2^32)."""
    return ir.Constant(IR_I32, v & 0xFFFFFFFF)


def ir_i64(v: int) -> ir.Constant:
    """A 64-bit IR constant (``v`` modulo 2^64)."""
    return ir.Constant(IR_I64, v & 0xFFFFFFFFFFFFFFFF)


f32 = np.float32
ZERO, HALF, ONE, TWO = f32(0.0), f32(0.5), f32(1.0), f32(2.0)
PI = f32(math.pi)
TWO_PI = f32(2 * math.pi)
TINY = f32(1e-30)
_SQRT2 = f32(math.sqrt(2.0))
_LN2 = f32(math.log(2.0))
_LN2_HI = f32(0.693145751953125)  # 12 bits: n * _LN2_HI is exact
_LN2_LO = f32(math.log(2.0) - 0.693145751953125)
_LOG2E = f32(1.0 / math.log(2.0))
_EXP_MIN = f32(-87.0)
_HALF_PI = f32(math.pi / 2)
_QUARTER_PI = f32(math.pi / 4)
_TAN_PI_8 = f32(math.tan(math.pi / 8))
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
    f32(0.9999999403953552),
    f32(-0.5000036358833313),
    f32(0.33335113525390625),
    f32(-0.24970071017742157),
    f32(0.19898565113544464),
    f32(-0.17247013747692108),
    f32(0.1623418927192688),
    f32(-0.10134056955575943),
)
_LG7 = _LG[7]
_LG_REST = (_LG[6], _LG[5], _LG[4], _LG[3], _LG[2], _LG[1], _LG[0])


@intrinsic
def _split_float(typingctx, x):
    """``x = m 2^e`` for a positive normal float32: ``(m in [1, 2), e)`` as float32."""
    sig = types.UniTuple(types.float32, 2)(types.float32)

    def codegen(context, builder, signature, args):
        bits = builder.bitcast(args[0], IR_I32)
        e = builder.sub(builder.lshr(bits, ir_i32(23)), ir_i32(127))
        m = builder.or_(builder.and_(bits, ir_i32(0x7FFFFF)), ir_i32(0x3F800000))
        parts = [builder.bitcast(m, IR_F32), builder.sitofp(e, IR_F32)]
        return context.make_tuple(builder, signature.return_type, parts)

    return sig, codegen


@intrinsic
def _pow2(typingctx, n):
    """``2^n`` for an integral float32 ``n`` in [-126, 127]."""
    sig = types.float32(types.float32)

    def codegen(context, builder, signature, args):
        bits = builder.shl(builder.add(builder.fptosi(args[0], IR_I32), ir_i32(127)), ir_i32(23))
        return builder.bitcast(bits, IR_F32)

    return sig, codegen


@intrinsic
def fmax(typingctx, a, b):
    """``llvm.maxnum`` with fast-math flags: the form of a max that LLVM vectorises as a reduction."""
    sig = types.float32(types.float32, types.float32)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(IR_F32, [IR_F32, IR_F32])
        fn = builder.module.declare_intrinsic("llvm.maxnum", [IR_F32], fnty)
        return builder.call(fn, args, fastmath=("fast",))

    return sig, codegen


@njit(**INLINE)
def fast_log(x):
    """Natural log of a positive normal float32 (|error| < 1e-6 absolute)."""
    m, e = _split_float(x)
    big = f32(m > _SQRT2)
    m = m * (ONE - HALF * big)
    e = e + big
    x = m - ONE  # in [sqrt(1/2) - 1, sqrt(2) - 1]
    g = _LG7
    for c in _LG_REST:
        g = g * x + c
    return e * _LN2 + x * g


@njit(**INLINE)
def fast_exp(x):
    """``exp`` of a float32 ``x <= 0`` (relative error ~1e-7); 0 below -87."""
    xc = max(x, _EXP_MIN)
    n = np.floor(xc * _LOG2E + HALF)
    r = (xc - n * _LN2_HI) - n * _LN2_LO  # |r| <= ln2 / 2
    p = ONE + r * (
        ONE
        + r
        * _INV[1]
        * (ONE + r * _INV[2] * (ONE + r * _INV[3] * (ONE + r * _INV[4] * (ONE + r * _INV[5] * (ONE + r * _INV[6])))))
    )
    y = p * _pow2(n)
    return y if x >= _EXP_MIN else ZERO


@njit(**INLINE)
def fast_sincos_2pi(u):
    """``(cos 2 pi u, sin 2 pi u)`` for float32 ``u`` in [0, 1) (|error| < 1e-7)."""
    q = np.floor(u * f32(4.0) + HALF)  # quadrant 0..4 (4 = 0)
    t = (u - q * f32(0.25)) * TWO_PI  # |t| <= pi / 4
    t2 = t * t
    s = t * (_SN0 + t2 * (_SN1 + t2 * (_SN2 + t2 * _SN3)))
    c = _CS0 + t2 * (_CS1 + t2 * (_CS2 + t2 * _CS3))
    odd = (q == f32(1.0)) | (q == f32(3.0))
    cos_neg = f32((q == f32(1.0)) | (q == f32(2.0)))
    sin_neg = f32((q == f32(2.0)) | (q == f32(3.0)))
    cs = s if odd else c
    sn = c if odd else s
    return cs * (ONE - TWO * cos_neg), sn * (ONE - TWO * sin_neg)


@njit(**INLINE)
def fast_abs_atan2(y, x):
    """``|atan2(y, x)|`` in [0, pi] for float32 inputs (|error| ~3e-7); 0 at the origin."""
    ax = abs(x)
    ay = abs(y)
    hi = max(ax, ay)
    lo = min(ax, ay)
    big = lo > _TAN_PI_8 * hi
    # t = a or (a - 1) / (a + 1) with a = lo / hi in [0, 1]: one division either way.
    t = (lo - hi if big else lo) / max(lo + hi if big else hi, TINY)
    off = _QUARTER_PI if big else ZERO
    t2 = t * t
    g = _AT0 + t2 * (_AT1 + t2 * (_AT2 + t2 * (_AT3 + t2 * (_AT4 + t2 * _AT5))))
    r = off + t * g
    r = _HALF_PI - r if ay > ax else r
    return PI - r if x < ZERO else r
