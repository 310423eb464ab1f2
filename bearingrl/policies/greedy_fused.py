"""The fused greedy planner: ``GreedyPolicy(backend="fused")``, one numba kernel per decision.

It computes what the eager ``GreedyPolicy._expected_rewards`` computes -- the same predicted
belief, the same K hypothetical targets and bearings, the same posterior weights without
resampling and the same branch statistics -- from the same random numbers, which the policy
draws with its ``torch.Generator`` outside the kernel exactly as the eager path draws them.
So the two give the same per-action expected rewards to float rounding and the same decisions
(``tests/test_greedy_fused.py``).

Per env (a serial loop over ``B``; all scratch is ``O(N)`` and stays in L1/L2):

1. **predict** the particles with the given process noise (reflection at the walls as
   ``world.reflect_in_domain``), centre the positions on their mean, take the K hypothetical
   targets (``ancestors``), and sort the particles by ``bins x bins`` histogram cell (a
   counting sort over the cells they occupy, at most ``min(N, bins^2)``). The branches share
   the particles, so this is done once per env, and every branch's histogram becomes a sum
   over contiguous runs instead of a scatter;
2. move one seeker per action (``fused._world_step``, the env's seeker step) and measure the
   K hypothetical targets from it (``fused._measure``);
3. per branch ``(a, k)``, five passes over the (sorted) particles: (i)a vectorised, the
   log-weights (``fused.fast_abs_atan2`` for the bearing likelihood) and their maximum;
   (i)b vectorised, ``exp`` of the log-weights less the maximum (``fused.fast_exp``: the
   softmax) and the sums of the weights, of the weighted centred positions and of the
   weights inside ``d`` of the moved seeker (two passes, not one: one iteration of the fused
   loop is a dependency chain too long for the CPU to overlap iterations); (ii) the run sums
   (the weighted histogram) and ``sum p log p`` over the occupied cells (vectorised,
   ``fused.fast_log``); (iii) vectorised, the posterior expected distance from the posterior
   mean. The score is ``l1 H_n + l2 clamp(1 - err / (L sqrt 2), 0, 1) + l3 (1 - near)``,
   averaged over k.

The sums run in another order than torch's (and over the sorted particles), so the results
agree with the eager path to float32 rounding, not bit for bit.

No libm ``exp``/``log``/``atan2`` in the particle loops (numba cannot vectorise those): the
polynomials of ``bearingrl.sim.fused`` are imported, not copied. The kernel compiles on its
first call (some seconds) and is cached on disk by numba; it does not depend on B, N or K.
numba is imported here only, and this module is imported only when a fused planner is built.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from numba import njit

from bearingrl.sim.fused import (
    _CACHE,
    _EXP_CUT,
    _FLOOR,
    SENSOR_BEARING,
    FusedStep,
    _as_numpy,
    _fmax,
    _measure,
    _sensor_code,
    _world_step,
    fast_abs_atan2,
    fast_exp,
    fast_log,
    unsupported_reason,
)

_FAST = dict(fastmath=True, error_model="numpy", cache=_CACHE)
_STRICT = dict(error_model="numpy", cache=_CACHE)

f32 = np.float32
_ZERO, _ONE = f32(0.0), f32(1.0)
_TINY = f32(1e-30)  # the eager entropy's clamp_min
_W_FLOOR = f32(1e-38)  # the eager path's weights.clamp_min before the log


@njit(**_FAST)
def _predict(b, prior, noise, fp, q):
    """``filter.predict`` of env ``b``: ``prior``, ``noise [4, B, N]`` -> ``q [4, N]``.
    Returns the mean predicted position (for centring)."""
    dt, size, qp, qv = fp[0], fp[1], fp[2], fp[3]
    n = q.shape[1]
    s0 = _ZERO
    s1 = _ZERO
    for i in range(n):
        x0, x1, v0, v1 = prior[0, b, i], prior[1, b, i], prior[2, b, i], prior[3, b, i]
        xn = (x0 + dt * v0) + qp * noise[0, b, i]
        xe = (x1 + dt * v1) + qp * noise[1, b, i]
        vn = v0 + qv * noise[2, b, i]
        ve = v1 + qv * noise[3, b, i]
        out_n = (xn < _ZERO) | (xn > size)
        out_e = (xe < _ZERO) | (xe > size)
        fn = min(max(size - abs(abs(xn) - size), _ZERO), size)
        fe = min(max(size - abs(abs(xe) - size), _ZERO), size)
        q[0, i] = fn if out_n else xn
        q[1, i] = fe if out_e else xe
        q[2, i] = -vn if out_n else vn
        q[3, i] = -ve if out_e else ve
        s0 += q[0, i]
        s1 += q[1, i]
    return s0 / f32(n), s1 / f32(n)


@njit(**_FAST)
def _centre_and_prior(b, q, m0, m1, weights, has_w, cen, lp):
    """Centred positions ``cen [2, N]``; the log prior weights ``lp`` (weighted rows only)."""
    n = q.shape[1]
    for i in range(n):
        cen[0, i] = q[0, i] - m0
        cen[1, i] = q[1, i] - m1
    if has_w:
        for i in range(n):
            lp[i] = fast_log(max(weights[b, i], _W_FLOOR))


@njit(**_FAST)
def _cells(q, bins, scale, cell):
    """The ``belief.bin_index`` cell ``row * bins + col`` of every predicted particle (vectorised)."""
    last = np.int32(bins - 1)
    zero = np.int32(0)
    for i in range(q.shape[1]):
        r = min(max(np.int32(q[0, i] * scale), zero), last)
        c = min(max(np.int32(q[1, i] * scale), zero), last)
        cell[i] = r * np.int32(bins) + c


@njit(**_STRICT)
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


@njit(**_FAST)
def _pass_loglik(q, lp, has_w, sensor, sn, se, h, z, c_a, c_b, lw):
    """Pass (i)a: the branch's log-weights ``lw`` (the sensor's log-likelihood plus the log
    prior weight); returns their maximum."""
    n = q.shape[1]
    absolute = z + h
    cz, sz = np.cos(absolute), np.sin(absolute)
    ch, shh = np.cos(h), np.sin(h)
    front_z = z > f32(0.5)
    best = _FLOOR
    for i in range(n):
        dn = q[0, i] - sn
        de = q[1, i] - se
        if sensor == SENSOR_BEARING:
            delta = fast_abs_atan2(de * cz - dn * sz, dn * cz + de * sz)
            v = delta * delta * (-c_a)
        else:
            agree = (dn * ch + de * shh > _ZERO) == front_z
            v = c_a if agree else c_b
        if has_w:
            v = v + lp[i]
        v = max(v, _FLOOR)
        lw[i] = v
        best = _fmax(best, v)
    return best


@njit(**_FAST)
def _pass_weights(lw, best, cen, q, sn, se, d2, w):
    """Pass (i)b: ``w = exp(lw - max lw)`` (0 below ``e^-40``: under float32 resolution of
    the sums they join), with ``(sum w, sum w cen_n, sum w cen_e, sum w [inside d])``."""
    n = w.shape[0]
    s = _ZERO
    sm0 = _ZERO
    sm1 = _ZERO
    sin_ = _ZERO
    for i in range(n):
        d = lw[i] - best
        x = fast_exp(d) if d > _EXP_CUT else _ZERO
        w[i] = x
        s += x
        sm0 += x * cen[0, i]
        sm1 += x * cen[1, i]
        dn = q[0, i] - sn
        de = q[1, i] - se
        sin_ += x if dn * dn + de * de < d2 else _ZERO
    return s, sm0, sm1, sin_


@njit(**_FAST)
def _run_sums(w, start, used, hist):
    """Pass (ii)a: the branch's histogram, ``hist[c] = sum w[start[c]:start[c + 1]]``."""
    for c in range(used):
        h = _ZERO
        for i in range(start[c], start[c + 1]):
            h += w[i]
        hist[c] = h


@njit(**_FAST)
def _plogp(hist, used, inv_s):
    """Pass (ii)b: ``sum p log max(p, tiny)`` of the normalised histogram (vectorised)."""
    acc = _ZERO
    for c in range(used):
        p = hist[c] * inv_s
        acc += p * fast_log(max(p, _TINY))
    return acc


@njit(**_FAST)
def all_uniform(weights):
    """``bool((weights == weights[:, :1]).all())`` for ``[B, N]`` (the eager path's test)."""
    same = True
    for b in range(weights.shape[0]):
        first = weights[b, 0]
        for i in range(weights.shape[1]):
            same &= weights[b, i] == first
    return same


@njit(**_FAST)
def _pass_error(cen, w, m0, m1):
    """Pass (iii): ``sum w |cen - m|`` (unnormalised weights)."""
    acc = _ZERO
    for i in range(w.shape[0]):
        dn = cen[0, i] - m0
        de = cen[1, i] - m1
        acc += w[i] * np.sqrt(dn * dn + de * de)
    return acc


@njit(**_STRICT)
def _greedy_kernel(
    prior, weights, has_w, seeker, noise, ancestors, obs_noise, velocities, fp, ip, lam,
    q, cen, lp, w, srt, islot, hist, cellslot, targets, seek_in, seek_out, tgt_in, tgt_out, out,
):
    """Expected reward ``out [B, A]`` of every action for every env (see the module docstring).

    ``prior [4, B, N]``, ``weights [B, N]`` (read only when ``has_w``), ``seeker [B, 3]``,
    ``noise [4, B, N]``, ``ancestors [B, K]`` int64, ``obs_noise [B, K]``, ``velocities [A, 2]``;
    ``fp``/``ip`` as ``FusedStep``'s; ``lam`` the lambdas. Scratch: ``q [4, N]``, ``cen [2, N]``,
    ``lp [N]``, ``w [2, N]``, ``srt [5, N]`` (the sorted particles), ``islot [3, N + 1]`` int32,
    ``hist [N]``, ``cellslot [bins^2]`` int32 (-1), ``targets [K, 2]``, ``seek_in``/``seek_out
    [A, 3]``, ``tgt_in``/``tgt_out [A, 4]``.
    """
    n_env = prior.shape[1]
    a_n = velocities.shape[0]
    k_n = ancestors.shape[1]
    bins, sensor = ip[0], ip[3]
    size, c_a, c_b, bscale, d2, inv_log_m = fp[1], fp[4], fp[5], fp[8], fp[12], fp[13]
    inv_diag = 1.0 / (size * math.sqrt(2.0))
    l1, l2, l3 = lam[0], lam[1], lam[2]
    cell, occupied, start = islot[0], islot[1], islot[2]
    pos_s, cen_s, lp_s = srt[0:2], srt[2:4], srt[4]
    for b in range(n_env):
        m0, m1 = _predict(b, prior, noise, fp, q)
        _centre_and_prior(b, q, m0, m1, weights, has_w, cen, lp)
        for k in range(k_n):  # the hypothetical targets, before the particles are reordered
            j = ancestors[b, k]
            targets[k, 0], targets[k, 1] = q[0, j], q[1, j]
        _cells(q, bins, bscale, cell)
        used = _sort_by_cell(q, cen, lp, has_w, cell, cellslot, occupied, start, pos_s, cen_s, lp_s)
        for a in range(a_n):
            seek_in[a, 0], seek_in[a, 1], seek_in[a, 2] = seeker[b, 0], seeker[b, 1], seeker[b, 2]
            _world_step(a, seek_in, tgt_in, velocities, fp, seek_out, tgt_out)
        for a in range(a_n):
            sn, se, h = seek_out[a, 0], seek_out[a, 1], seek_out[a, 2]
            total = 0.0
            for k in range(k_n):
                z = _measure(sensor, sn, se, h, targets[k, 0], targets[k, 1], obs_noise[b, k], fp)
                best = _pass_loglik(pos_s, lp_s, has_w, sensor, sn, se, h, z, c_a, c_b, w[1])
                s, sm0, sm1, sin_ = _pass_weights(w[1], best, cen_s, pos_s, sn, se, d2, w[0])
                inv_s = f32(1.0) / s
                _run_sums(w[0], start, used, hist)
                plogp = _plogp(hist, used, inv_s)
                entropy = min(max(1.0 + plogp * inv_log_m, 0.0), 1.0)
                err = _pass_error(cen_s, w[0], sm0 * inv_s, sm1 * inv_s) * inv_s
                tracking = min(max(1.0 - err * inv_diag, 0.0), 1.0)
                near = sin_ * inv_s
                total += l1 * entropy + l2 * tracking + l3 * (1.0 - near)
            out[b, a] = total / k_n


def unsupported(params, sensor, device) -> str | None:
    """Why the fused planner cannot run here (``None`` if it can): the fused step's limits."""
    return unsupported_reason(params, sensor, device)


class FusedPlanner:
    """The kernel's torch glue for one ``GreedyPolicy`` (its params, sensor, velocities, lambdas).

    ``__call__(particles [B, N, 4], weights [B, N] or None, seeker [B, 3], process_noise
    [4, B, N], ancestors [B, K], obs_noise [B, 1, K]) -> [B, A]`` float32, the eager
    ``_expected_rewards`` of the same inputs. Owns scratch: one thread at a time.
    """

    def __init__(self, params, sensor, velocities: torch.Tensor, lambdas):
        reason = unsupported(params, sensor, "cpu")
        if reason is not None:
            raise ValueError(reason)
        # The parameter vectors of the fused step (same layout, so its helpers can be reused).
        step = FusedStep(params, sensor)
        self.fp, self.ip = step.fp, step.ip
        self.code = _sensor_code(sensor)
        self.bins = params.bins
        self.velocities = _as_numpy(velocities)
        self.lam = np.asarray(lambdas, dtype=np.float32)
        a = self.velocities.shape[0]
        self._seek = np.empty((2, a, 3), dtype=np.float32)
        self._tgt = np.zeros((2, a, 4), dtype=np.float32)
        self._cellslot = np.full(params.bins * params.bins, -1, dtype=np.int32)
        self._dummy_w = np.zeros((1, 1), dtype=np.float32)
        self._n = -1

    def _scratch(self, n: int) -> None:
        if n != self._n:
            self._q = np.empty((4, n), dtype=np.float32)
            self._cen = np.empty((2, n), dtype=np.float32)
            self._lp = np.empty(n, dtype=np.float32)
            self._w = np.empty((2, n), dtype=np.float32)
            self._srt = np.empty((5, n), dtype=np.float32)
            self._islot = np.empty((3, n + 1), dtype=np.int32)
            self._hist = np.empty(n, dtype=np.float32)
            self._n = n

    def _targets(self, k: int) -> np.ndarray:
        if getattr(self, "_tg", None) is None or self._tg.shape[0] != k:
            self._tg = np.empty((k, 2), dtype=np.float32)
        return self._tg

    def uniform(self, weights: torch.Tensor) -> bool:
        """Whether every row of ``weights [B, N]`` is constant (the eager test, without torch ops)."""
        return bool(all_uniform(_as_numpy(weights)))

    def __call__(self, particles, weights, seeker, process_noise, ancestors, obs_noise) -> torch.Tensor:
        batch, n, _ = particles.shape
        self._scratch(n)
        # The env's particles are a [B, N, 4] view of [4, B, N] storage: permuted back, no copy.
        prior = particles.permute(2, 0, 1)
        out = np.empty((batch, self.velocities.shape[0]), dtype=np.float32)
        anc = ancestors.numpy()
        if anc.dtype != np.int64 or not anc.flags.c_contiguous:
            anc = np.ascontiguousarray(anc, dtype=np.int64)
        _greedy_kernel(
            _as_numpy(prior), self._dummy_w if weights is None else _as_numpy(weights), weights is not None,
            _as_numpy(seeker), _as_numpy(process_noise), anc, _as_numpy(obs_noise.reshape(batch, -1)),
            self.velocities, self.fp, self.ip, self.lam,
            self._q, self._cen, self._lp, self._w, self._srt, self._islot, self._hist, self._cellslot,
            self._targets(ancestors.shape[1]),
            self._seek[0], self._seek[1], self._tgt[0], self._tgt[1], out,
        )
        return torch.from_numpy(out)
