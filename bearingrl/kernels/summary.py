"""The belief summaries of the fused step, from the new particles of one env (``kernels.step``
calls them after the filter passes).

After resampling (uniform weights): **pass D3** (``pass_stats``), vectorised, the sums for the
mean, the collision count and every particle's histogram cell; integer counts
(``count_cells``), ``sum c log c`` for the entropy (``entropy_counts``) and the belief
observation (``belief_from_counts``), all without a pass over ``[B, bins^2]`` tensors. Rows
that kept weighted particles (the ESS gate) get weighted statistics instead
(``weighted_stats``, ``entropy_weighted``, ``summarise_weighted``; scalar code). ``table_row``
writes the env's row of ``sim.simulator.step_table``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from bearingrl.kernels.fastmath import FAST, HALF, INLINE, ONE, STRICT, TINY, ZERO, f32, fast_log
from bearingrl.kernels.params import FP, IP


@njit(**FAST)
def pass_stats(b, out, sn, se, fp, ip, cells):
    """Pass D3: sums of the particles, the collision count, and the histogram cells of every
    particle: ``cells[0]`` in the ``bins^2`` grid, ``cells[1]`` in the ``obins^2`` one (the
    pooled cell ``(row // k, col // k)``, or its own binning when ``bins % obins != 0``)."""
    n = out.shape[2]
    bins, obins, separate = np.int32(ip[IP.BINS]), np.int32(ip[IP.OBS_BINS]), ip[IP.SEPARATE_OBS]
    bscale, oscale, d2, inv_k = fp[FP.BIN_SCALE], fp[FP.OBS_BIN_SCALE], fp[FP.SAFE_DISTANCE_SQ], fp[FP.INV_POOL]
    zero = np.int32(0)
    s0 = s1 = s2 = s3 = ZERO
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
            r = np.int32((f32(r) + HALF) * inv_k)
            c = np.int32((f32(c) + HALF) * inv_k)
        cells[1, j] = r * obins + c
    return s0, s1, s2, s3, hits


@njit(**STRICT)
def count_cells(cells, counts, ocounts):
    """Histograms of ``cells[0]`` and ``cells[1]`` (added into ``counts``, ``ocounts``)."""
    for j in range(cells.shape[1]):
        counts[cells[0, j]] += 1
        ocounts[cells[1, j]] += 1


@njit(**FAST)
def entropy_counts(counts):
    """``sum c log c`` over the cells (vectorised); zeroes ``counts``."""
    acc = ZERO
    for c in range(counts.shape[0]):
        fv = f32(counts[c])
        counts[c] = 0
        acc += fv * fast_log(max(fv, ONE))  # 0 for empty and single cells
    return acc


@njit(**FAST)
def belief_from_counts(ocounts, scale, belief, b):
    """``belief[b] = scale * ocounts`` (as ``obins x obins``); zeroes ``ocounts``."""
    obins = belief.shape[1]
    for r in range(obins):
        for c in range(obins):
            belief[b, r, c] = f32(ocounts[r * obins + c]) * scale
            ocounts[r * obins + c] = 0


@njit(**STRICT)
def weighted_stats(b, out, w, sn, se, fp, ip, hist):
    """Statistics of ``out[:, b]`` under normalised weights ``w``: histograms into
    ``hist[0]`` (and ``hist[1]`` when separate), returns ``(means..., collision mass)``."""
    n = w.shape[0]
    bins, obins, separate = ip[IP.BINS], ip[IP.OBS_BINS], ip[IP.SEPARATE_OBS]
    bscale, oscale, d2 = fp[FP.BIN_SCALE], fp[FP.OBS_BIN_SCALE], fp[FP.SAFE_DISTANCE_SQ]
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


@njit(**FAST)
def entropy_weighted(hist, m):
    """``sum p log p`` over the first ``m`` cells of ``hist`` (vectorised)."""
    acc = ZERO
    for c in range(m):
        p = f32(hist[c])
        acc += p * fast_log(max(p, TINY)) if p > ZERO else ZERO
    return acc


@njit(**STRICT)
def summarise_weighted(hist, separate, bins, obins, belief, b):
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


@njit(**INLINE)
def table_row(b, ecm, seeker, fp, table):
    """Row ``b`` of ``sim.simulator.step_table`` (``TABLE_COLUMNS``), as its torch ops compute it:
    the reward terms, the tracking error, eq. 10 with the ``FP.LAMBDA_*`` and the seeker's pose."""
    entropy, err = ecm[0, b], ecm[1, b]
    tracking = min(max(ONE - err * fp[FP.INV_DIAGONAL], ZERO), ONE)
    collision = min(max(ONE - ecm[2, b], ZERO), ONE)  # a mass summed in float32 may pass 1 by a rounding
    table[b, 0] = entropy
    table[b, 1] = tracking
    table[b, 2] = collision
    table[b, 3] = err
    table[b, 4] = entropy
    table[b, 5] = (entropy * fp[FP.LAMBDA_ENTROPY] + tracking * fp[FP.LAMBDA_TRACKING]) + (
        collision * fp[FP.LAMBDA_COLLISION]
    )
    h = seeker[b, 2]
    table[b, 6] = seeker[b, 0] * fp[FP.INV_DOMAIN_SIZE]
    table[b, 7] = seeker[b, 1] * fp[FP.INV_DOMAIN_SIZE]
    table[b, 8] = np.sin(h)
    table[b, 9] = np.cos(h)
