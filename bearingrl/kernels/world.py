"""The scalar world of the fused kernels: one env's seeker and target step, its measurement,
and the sensor's log-likelihood of one particle.

Shared by the simulator step (``kernels.step``) and the planner (``kernels.planner``, which
moves one seeker per action with ``world_step``), so both follow the env's world exactly.
``world_step`` and ``measure`` use strict IEEE arithmetic and libm (they run once per env, not
per particle), so their comparisons match the eager ``sim.world`` and ``sim.sensors``;
``fold`` and ``particle_loglik`` run inside the particle loops (inlined, fast-math).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bearingrl.kernels.fastmath import INLINE, ONE, PI, STRICT, TWO_PI, ZERO, f32, fast_abs_atan2, fast_log
from bearingrl.kernels.params import (
    FILTER_TABLE,
    FP,
    SENSOR_BEARING,
    SENSOR_FRONT_BACK,
    SENSOR_RSS,
    TABLE_STEPS,
    TRUE_TABLE,
)

_TABLE_PER_RAD = f32(TABLE_STEPS / (2.0 * math.pi))
_STEPS = f32(TABLE_STEPS)
_INV_LN10 = f32(1.0 / math.log(10.0))


@njit(**STRICT)
def _remainder(x, m):
    """``torch.remainder`` for float32 (floored modulo)."""
    return x - np.floor(x / m) * m


@njit(**STRICT)
def world_step(b, seeker, target, vel, fp, seeker_out, target_out):
    """Seeker and target of env ``b`` (``sim.world.seeker_step`` and ``sim.world.target_step``).
    A velocity with a NaN or infinite component is the null action, as in ``sim.simulator.sim_step``."""
    dt, size, max_turn = fp[FP.DT_S], fp[FP.DOMAIN_SIZE_M], fp[FP.MAX_TURN_RAD]
    vn, ve = vel[b, 0], vel[b, 1]
    if not (np.isfinite(vn) and np.isfinite(ve)):  # the null action (sim.world.null_if_not_finite)
        vn = ve = ZERO
    moving = max(abs(vn), abs(ve)) > ZERO
    desired = np.arctan2(ve, vn)
    heading = seeker[b, 2]
    if max_turn < ZERO:  # unlimited turning
        new_heading = desired if moving else heading
        pn = seeker[b, 0] + dt * vn
        pe = seeker[b, 1] + dt * ve
    else:
        turn = _remainder(desired - heading + PI, TWO_PI) - PI
        if turn <= -PI:
            turn += TWO_PI
        turn = min(max(turn, -max_turn), max_turn)
        new_heading = heading + turn if moving else heading
        speed = np.sqrt(vn * vn + ve * ve)
        pn = seeker[b, 0] + dt * (np.cos(new_heading) * speed)
        pe = seeker[b, 1] + dt * (np.sin(new_heading) * speed)
    seeker_out[b, 0] = min(max(pn, ZERO), size)
    seeker_out[b, 1] = min(max(pe, ZERO), size)
    seeker_out[b, 2] = _remainder(new_heading, TWO_PI)
    for c in range(2):
        v = target[b, 2 + c]
        x = target[b, c] + dt * v
        outside = (x < ZERO) | (x > size)
        target_out[b, c] = min(max(size - abs(abs(x) - size), ZERO), size) if outside else x
        target_out[b, 2 + c] = -v if outside else v


@njit(**INLINE)
def antenna_gain(fp, base, a):
    """An antenna sensor's gain (dBi) at the relative angle ``a`` (radians, any real), from the
    table at ``fp[base:]`` (``kernels.params.gain_table``), linear between its entries."""
    x = a * _TABLE_PER_RAD
    x = x - np.floor(x / _STEPS) * _STEPS
    j = min(max(np.int64(x), 0), TABLE_STEPS - 1)
    g0 = fp[base + j]
    return g0 + (x - f32(j)) * (fp[base + j + 1] - g0)


@njit(**INLINE)
def antenna_expected(sensor, fp, base, exponent, dn, de, a):
    """What an antenna sensor expects (dB) of a target at offset ``(dn, de)`` and relative
    angle ``a``: ``sim.antenna``'s ``G(a) - G_omni`` (dir_omni) or ``P_tx - PL(d0) - 10 n
    log10(max(d, d0) / d0) + G(a)`` (rss; ``exponent`` is ``10 n``)."""
    g = fp[FP.ANT_OFFSET] + antenna_gain(fp, base, a)
    if sensor == SENSOR_RSS:
        d0 = fp[FP.ANT_D0]
        d = max(np.sqrt(dn * dn + de * de), d0)
        g = g - exponent * (fast_log(d / d0) * _INV_LN10)
    return g


@njit(**STRICT)
def measure(sensor, sn, se, h, tn, te, noise, fp):
    """``sensor.measure`` for one env (``noise`` is standard normal, or uniform for front_back)."""
    if sensor == SENSOR_BEARING:
        beta = np.arctan2(te - se, tn - sn)
        z = _remainder(beta - h + fp[FP.MEASURE_NOISE] * noise, TWO_PI)
        return z - TWO_PI if z >= TWO_PI else z
    if sensor == SENSOR_FRONT_BACK:
        front = (tn - sn) * np.cos(h) + (te - se) * np.sin(h) > ZERO
        flip = noise >= fp[FP.MEASURE_NOISE]
        return ONE if front != flip else ZERO
    a = np.arctan2(te - se, tn - sn) - h
    expected = antenna_expected(sensor, fp, TRUE_TABLE, fp[FP.ANT_EXP_TRUE], tn - sn, te - se, a)
    return expected + fp[FP.MEASURE_NOISE] * noise


@njit(**INLINE)
def fold(x, size):
    """Fold a coordinate that left [0, size] back inside (``sim.world.reflect_in_domain``)."""
    return min(max(size - abs(abs(x) - size), ZERO), size)


@njit(**INLINE)
def particle_loglik(sensor, dn, de, cz, sz, ch, shh, front_z, c_a, c_b, z, fp):
    """The sensor's log-likelihood of one particle at offset ``(dn, de)`` from the seeker (the
    one copy used by the simulator and the planner kernels). Bearing: ``-c_a delta^2`` with
    ``delta`` the angle between the particle's direction and the measured absolute bearing
    ``(cz, sz)``; front_back: ``c_a`` (log p) if the particle's side ``(ch, shh)`` agrees with
    ``front_z``, else ``c_b`` (log (1 - p)); the antenna sensors: ``-c_a (z - expected)^2`` with
    the filter's pattern (the particle's relative angle from the heading ``(ch, shh)``)."""
    if sensor == SENSOR_BEARING:
        delta = fast_abs_atan2(de * cz - dn * sz, dn * cz + de * sz)
        return delta * delta * (-c_a)
    if sensor == SENSOR_FRONT_BACK:
        agree = (dn * ch + de * shh > ZERO) == front_z
        return c_a if agree else c_b
    r = z - particle_expected(sensor, dn, de, ch, shh, fp)
    return r * r * (-c_a)


@njit(**INLINE)
def particle_expected(sensor, dn, de, ch, shh, fp):
    """What an antenna sensor's filter expects (dB) of a particle at offset ``(dn, de)`` from a
    seeker with heading ``(ch, shh)`` (its relative angle through the filter's pattern): the
    part of ``particle_loglik`` that does not depend on the measurement, so a planner that scores
    several measurements from one pose computes it once per particle."""
    right = de * ch - dn * shh
    a = fast_abs_atan2(right, dn * ch + de * shh)
    a = -a if right < ZERO else a
    return antenna_expected(sensor, fp, FILTER_TABLE, fp[FP.ANT_EXP_FILTER], dn, de, a)
