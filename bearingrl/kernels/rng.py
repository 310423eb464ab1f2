"""The counter-based random numbers of the fused kernels.

Every number is a keyed 32-bit hash of ``(particle index i, stream s)``: the counter
``N_STREAMS i + s``, a keyed Weyl step and one xorshift-multiply finaliser round, written as
LLVM IR so that the arithmetic stays 32-bit and vectorises (8 numbers per AVX2 instruction).
The key is a per-env pair ``(k0, k1) = env_key(step key, env index)``, mixed with SplitMix64's
finaliser. A step key is one 63-bit integer drawn from a ``torch.Generator`` (per simulator
step, or per planner decision), so seeding the generator reproduces runs exactly, and an env's
numbers do not depend on the batch around it. They are the same in distribution as torch's,
not the same numbers: a fused run and an eager run with the same seed differ.

``uniform`` is on the 2^-24 grid in ``[0, 1)``, ``uniform_open`` in ``(0, 1)`` (for logs),
``normals`` the four Box-Muller normals of a particle, ``obs_normal`` the observation normal.

Streams of the simulator step's key, per particle ``i`` (``kernels.step``): 0..3 the process
noise (n, e, vn, ve; ``normals``), 4 the resampling uniform, 5 the injection selector, 6..9 the
injected prior draw. The observation noise of env ``b`` uses the reserved particle index
``OBS_INDEX`` (streams 0..1 the bearing normal, 4 the front_back uniform), so ``N`` must stay
below it (``MAX_PARTICLES``).

Streams of the planner's key (``kernels.planner``, ``rng="counter"``), per particle or sample
``i``: 0..3 the process normals of particle ``i`` (``normals``, as in the step), 4 the ancestor
of sample ``i``, 5..6 its bearing noise (Box-Muller), 7 its front_back flip uniform.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from bearingrl.kernels.fastmath import INLINE, IR_F32, IR_I32, f32, fast_log, fast_sincos_2pi, ir_i32, ir_i64

OBS_INDEX = (1 << 28) - 1  # reserved particle index for per-env draws (N must stay below it)
N_STREAMS = 10
MAX_PARTICLES = OBS_INDEX


def _mix32(b: ir.IRBuilder, x):
    # A 32-bit xorshift-multiply finaliser (constants from Wellons' hash-prospector search;
    # full avalanche). Written as IR so that the arithmetic stays 32-bit and vectorises.
    x = b.xor(x, b.lshr(x, ir_i32(16)))
    x = b.mul(x, ir_i32(0x21F0AAAD))
    x = b.xor(x, b.lshr(x, ir_i32(15)))
    x = b.mul(x, ir_i32(0x735A2D97))
    return b.xor(x, b.lshr(x, ir_i32(15)))


def _hash_ir(b: ir.IRBuilder, i, s, k0, k1):
    """32-bit hash of counter ``10 i + s`` keyed by ``(k0, k1)``: a keyed Weyl step, one
    finaliser round, the second key word xor-ed in. (The per-env keys are themselves
    SplitMix64 outputs; a second round costs 40% more and changed none of the statistics.)"""
    c = b.add(b.mul(b.trunc(i, IR_I32), ir_i32(N_STREAMS)), b.trunc(s, IR_I32))
    x = b.add(b.mul(c, ir_i32(0x9E3779B9)), k0)
    return b.xor(_mix32(b, x), k1)


@intrinsic
def uniform(typingctx, i, s, k0, k1):
    """Uniform in ``[0, 1)`` on the 2^-24 grid from the hash of ``(i, s)``."""
    sig = types.float32(types.int64, types.int64, types.uint32, types.uint32)

    def codegen(context, builder, signature, args):
        h = _hash_ir(builder, *args)
        f = builder.sitofp(builder.lshr(h, ir_i32(8)), IR_F32)
        return builder.fmul(f, ir.Constant(IR_F32, 2.0**-24))

    return sig, codegen


@intrinsic
def uniform_open(typingctx, i, s, k0, k1):
    """Uniform in ``(0, 1)``: ``(v + 1/2) 2^-23`` with 23 hash bits ``v`` (exact in float32)."""
    sig = types.float32(types.int64, types.int64, types.uint32, types.uint32)

    def codegen(context, builder, signature, args):
        h = _hash_ir(builder, *args)
        f = builder.sitofp(builder.lshr(h, ir_i32(9)), IR_F32)
        f = builder.fadd(f, ir.Constant(IR_F32, 0.5))
        return builder.fmul(f, ir.Constant(IR_F32, 2.0**-23))

    return sig, codegen


@intrinsic
def env_key(typingctx, key, b):
    """Two 32-bit keys for env ``b``: SplitMix64's finaliser of ``key + (b + 1) * gamma``."""
    sig = types.UniTuple(types.uint32, 2)(types.uint64, types.int64)

    def codegen(context, builder, signature, args):
        key, b = args
        z = builder.add(key, builder.mul(builder.add(b, ir_i64(1)), ir_i64(0x9E3779B97F4A7C15)))
        z = builder.mul(builder.xor(z, builder.lshr(z, ir_i64(30))), ir_i64(0xBF58476D1CE4E5B9))
        z = builder.mul(builder.xor(z, builder.lshr(z, ir_i64(27))), ir_i64(0x94D049BB133111EB))
        z = builder.xor(z, builder.lshr(z, ir_i64(31)))
        lo = builder.trunc(z, IR_I32)
        hi = builder.trunc(builder.lshr(z, ir_i64(32)), IR_I32)
        return context.make_tuple(builder, signature.return_type, [lo, hi])

    return sig, codegen


@njit(**INLINE)
def normals(i, k0, k1):
    """The four standard normals (process noise) of particle ``i``: two Box-Muller pairs."""
    r0 = np.sqrt(f32(-2.0) * fast_log(uniform_open(i, 0, k0, k1)))
    c0, s0 = fast_sincos_2pi(uniform(i, 1, k0, k1))
    r1 = np.sqrt(f32(-2.0) * fast_log(uniform_open(i, 2, k0, k1)))
    c1, s1 = fast_sincos_2pi(uniform(i, 3, k0, k1))
    return r0 * c0, r0 * s0, r1 * c1, r1 * s1


@njit(**INLINE)
def normal(i, s, k0, k1):
    """One standard normal from streams ``s`` and ``s + 1`` of ``i`` (Box-Muller, cosine half)."""
    r = np.sqrt(f32(-2.0) * fast_log(uniform_open(i, s, k0, k1)))
    c, _ = fast_sincos_2pi(uniform(i, s + 1, k0, k1))
    return r * c


@njit(**INLINE)
def obs_normal(k0, k1):
    """The observation normal of an env (streams 0 and 1 of ``OBS_INDEX``)."""
    return normal(OBS_INDEX, 0, k0, k1)
