"""The fused tree planner: ``MCTSPolicy(backend="fused")``, one numba kernel per decision.

The search of ``policies.mcts`` (its module docstring says what a decision does: systematic
subsample of the root belief, the belief MDP's step, sparse observation children, ranks by
greedy's one-step estimate on a node's second visit, progressive widening, UCT with the
spread of a node's ``Q``, the greedy rollout on every ``particles // rollout_particles``-th
particle, discounted backup, the most visited root action) for one env at a time, the envs
of a batch in slices on threads (``FusedTree``). Supported: one emitter,
``root="uct"``, no policy-value network (a learned policy's scores reach the root as
``root_prior``, which is how ``PriorGuidedTree`` guides it); ``MCTSPolicy`` refuses the rest
before any work.

The same search, other random numbers: each env's numbers come from the counter-based RNG of
``kernels.rng`` under a key drawn from the planner's ``torch.Generator`` once per decision,
so a seed repeats a run's decisions, and a fused tree and an eager tree with the same seed
decide differently, as two eager trees with different seeds do (the statistical tests are in
``tests/test_tree_fused.py``). The kernel is not cached on disk: a process that loaded it from
numba's cache rounded a ``Q`` differently in its last bits from one that compiled it (one value
of 1,536, by 1.9e-6, after 8 steps; the episodes then parted), while compiled ones agree, so
every process compiles it once, some 8 s on its first decision. Not a stale cache: the same
code, cached by one process and loaded by the next, hashed 30 steps x 16 envs differently from
its compiled self; the greedy kernel and the env step show no such split. Where the eager tree
computes a child it then discards (an edge that follows a stored child, or the last step of a
path), this one does not resample it.

Per simulation step one call key ``c`` (``call_key``) draws, under
``env_key(call_key(key, b, c), 0)``: the process normals of particle ``i`` (streams 0-3), its
resampling uniform (4), the bearing noise (5-6; 7 for front_back), the hypothetical target
(8, index 0), the UCT tie-break jitter of action ``a`` (9, index ``a``). With
``common_numbers`` the in-tree step of the ``j``-th visit of any action at node ``v`` takes
streams 0-8 from ``call_key(key ^ _COMMON_SALT, b, v * (iterations + 1) + j)`` instead, the
same for every action. A node's ranks and the rollout's greedy action each take a call key of
their own and run the greedy kernel (``kernels.planner.greedy_kernel``, ``K = 1``, counter RNG)
on the node's particles.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from numba import literally, njit

from bearingrl.kernels.fastmath import STRICT, ZERO, f32
from bearingrl.kernels.params import (
    FP,
    IP,
    SENSOR_DIR_OMNI,
    SENSOR_FRONT_BACK,
    SENSOR_RSS,
    as_numpy,
    pack_params,
)
from bearingrl.kernels.planner import (
    centre_and_prior,
    greedy_kernel,
    particle_scratch,
    pass_error,
    pass_expected,
    pass_loglik,
    pass_weights,
    predict_counter,
    sum_plogp,
)
from bearingrl.kernels.rng import env_key, normal, uniform
from bearingrl.kernels.world import measure, world_step
from bearingrl.sim.sensors import Sensor
from bearingrl.sim.types import SimParams

# not cached on disk (the module docstring says why)
_UNCACHED = {**STRICT, "cache": False}
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_COMMON_SALT = np.int64(0x5DEECE66D2F1A3B7)  # the common-numbers keys' own stream
_ENV_MUL = np.uint64(0xD1B54A32D192ED03)


@njit(**_UNCACHED)
def call_key(key, b, c):
    """The 64-bit key of call ``c`` of env ``b`` under the decision's ``key`` (SplitMix64's
    finaliser of ``key + (b + 1) * m + (c + 1) * gamma``), as an ``int64``."""
    z = np.uint64(key) + np.uint64(b + 1) * _ENV_MUL + np.uint64(c + 1) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return np.int64(z)


@njit(**_UNCACHED)
def _subsample(prior, weights, b, u, nodes_p, slot):
    """Systematic resampling of env ``b``'s filter particles (``prior [4, B, N]``, ``weights
    [B, N]``) into ``nodes_p[:, slot]`` (``n`` particles) at the points ``(k + u) / n`` of the CDF
    (``sim.filter.systematic_indices``: the first particle whose CDF reaches the point)."""
    big_n = weights.shape[1]
    n = nodes_p.shape[2]
    total = 0.0
    for i in range(big_n):
        total += weights[b, i]
    j = 0
    acc = weights[b, 0] / total
    for k in range(n):
        point = (k + u) / n
        while j < big_n - 1 and acc < point:
            j += 1
            acc += weights[b, j] / total
        for d in range(4):
            nodes_p[d, slot, k] = prior[d, b, j]


@njit(**_UNCACHED)
def _ranks(scores, out):
    """Rank of every action by ``scores [A]`` into ``out [A]`` (0 = the largest; ties: the lower
    index first, as a stable descending argsort)."""
    a_n = scores.shape[0]
    for a in range(a_n):
        r = 0
        for o in range(a_n):
            if scores[o] > scores[a] or (scores[o] == scores[a] and o < a):
                r += 1
        out[a] = r


@njit(**_UNCACHED)
def _one_step(nodes_p, slot, stride, pose, key, world, gs, shared, out):
    """Greedy's one-sample estimate of every action's reward at the belief ``nodes_p[:, slot]``
    (every ``stride``-th particle) from ``pose [3]`` into ``out [1, A]``; returns its argmax.
    ``world``: ``(velocities, fp, ip, lam)``; ``gs``: the greedy kernel's scratch for that many
    particles; ``shared``: the rest."""
    velocities, fp, ip, lam = world
    prior, wts, seek, keys, anc, obs, particles, targets, best = gs
    q, cen, lp, w, srt, islot, hist = particles
    cellslot, seek_in, seek_out, tgt_in, tgt_out, noise = shared
    m = prior.shape[2]
    for i in range(m):
        for d in range(4):
            prior[d, 0, i] = nodes_p[d, slot, i * stride]
    seek[0, 0], seek[0, 1], seek[0, 2] = pose[0], pose[1], pose[2]
    keys[0] = key
    # Typed, not literal, flags and indices throughout: a literal argument compiles the callee once more.
    weighted, counter = m < 0, m > 0  # no prior weights; the counter RNG
    greedy_kernel(
        prior, wts, weighted, seek, noise, keys, counter, anc, obs, velocities, fp, ip, lam,
        q, cen, lp, w, srt, islot, hist, cellslot, targets, seek_in, seek_out, tgt_in, tgt_out, out, best,
    )  # fmt: skip
    return best[0]


@njit(**_UNCACHED)
def _simulate(nodes_p, src, pose, action, key, world, ss, shared, dst, moved):
    """One belief step (``MCTSPolicy.simulate``) from ``nodes_p[:, src]`` and ``pose`` with
    ``action``: the moved seeker into ``moved [3]``; the posterior resampled (stratified) into
    ``nodes_p[:, dst]`` unless ``dst < 0``. Returns the eq. 10 reward of the posterior."""
    velocities, fp, ip, lam = world
    q, cen, lp, lw, w, mu, cell, hist, cum = ss
    cellslot, seek_in, seek_out, tgt_in, tgt_out, _ = shared
    n = q.shape[1]
    bins, sensor = ip[IP.BINS], ip[IP.SENSOR]
    antenna = sensor == SENSOR_DIR_OMNI or sensor == SENSOR_RSS
    c_a, c_b, d2, inv_log_m = fp[FP.LOGLIK_A], fp[FP.LOGLIK_B], fp[FP.SAFE_DISTANCE_SQ], fp[FP.INV_LOG_CELLS]
    bscale, inv_diag = fp[FP.BIN_SCALE], fp[FP.INV_DIAGONAL]
    k0, k1 = env_key(np.uint64(key), 0)
    m0, m1 = predict_counter(src, nodes_p, k0, k1, fp, q)
    zero, weighted = n - n, n < 0  # typed, not literal (each literal compiles the callee once more)
    centre_and_prior(zero, q, m0, m1, q, weighted, cen, lp)  # no prior weights: q is not read
    seek_in[action, 0], seek_in[action, 1], seek_in[action, 2] = pose[0], pose[1], pose[2]
    world_step(action, seek_in, tgt_in, velocities, fp, seek_out, tgt_out)
    sn, se, h = seek_out[action, 0], seek_out[action, 1], seek_out[action, 2]
    moved[0], moved[1], moved[2] = sn, se, h
    j = min(np.int64(uniform(0, 8, k0, k1) * f32(n)), n - 1)
    noise = uniform(0, 7, k0, k1) if sensor == SENSOR_FRONT_BACK else normal(0, 5, k0, k1)
    z = measure(sensor, sn, se, h, q[0, j], q[1, j], noise, fp)
    if antenna:
        pass_expected(q, sensor, sn, se, h, mu, fp)
    best = pass_loglik(q, lp, weighted, sensor, sn, se, h, z, c_a, c_b, lw, fp, antenna, mu)
    s, sm0, sm1, sin_ = pass_weights(lw, best, cen, q, sn, se, d2, w)
    inv_s = f32(1.0) / s
    # The posterior histogram over the occupied cells (slots in order of first occurrence).
    last = np.int32(bins - 1)
    used = 0
    for i in range(n):
        r = min(max(np.int32(q[0, i] * bscale), np.int32(0)), last)
        col = min(max(np.int32(q[1, i] * bscale), np.int32(0)), last)
        c = r * np.int32(bins) + col
        slot = cellslot[c]
        if slot < 0:
            slot = used
            cellslot[c] = slot
            hist[slot] = ZERO
            cell[slot] = c
            used += 1
        hist[slot] += w[i]
    for u in range(used):
        cellslot[cell[u]] = -1
    entropy = min(max(1.0 + sum_plogp(hist, used, inv_s) * inv_log_m, 0.0), 1.0)
    err = pass_error(cen, w, sm0 * inv_s, sm1 * inv_s) * inv_s
    tracking = min(max(1.0 - err * inv_diag, 0.0), 1.0)
    reward = lam[0] * entropy + lam[1] * tracking + lam[2] * (1.0 - sin_ * inv_s)
    if dst >= 0:  # stratified resampling (sim.filter.stratified_resample_indices' rule)
        acc = 0.0
        for i in range(n):
            acc += w[i]
            cum[i] = acc
        j = 0
        for i in range(n):
            point = (i + uniform(i, 4, k0, k1)) / n * acc
            while j < n - 1 and cum[j] <= point:
                j += 1
            for d in range(4):
                nodes_p[d, dst, i] = q[d, j]
    return reward


@njit(**_UNCACHED)
def _search_env(
    b, prior, weights, seeker, root_prior, has_prior, key, settings, fsettings,
    world, tree, path, gs_full, gs_roll, ss, shared, q_out, visits_out, action_out, common,
):  # fmt: skip
    """The search for env ``b`` (module docstring): writes the root's ``Q`` and visits ``[A]``
    into ``q_out[b]``, ``visits_out[b]`` and the most visited action into ``action_out[b]``."""
    iterations, depth, branches, rollout_greedy, stride, prior_samples = (
        settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
    )  # fmt: skip
    discount, exploration, widening, widening_power = fsettings[0], fsettings[1], fsettings[2], fsettings[3]
    velocities = world[0]
    nodes_p, node_seek, node_rank, ranked, children, visits, value, scores, pose, moved = tree
    p_node, p_action, p_tree, p_reward = path
    a_n = velocities.shape[0]
    nodes = iterations + 1
    roll_a, roll_b = nodes, nodes + 1  # the rollout's two belief slots, beyond the tree's
    root = iterations - iterations  # the root's slot, typed (a literal 0 compiles the callee once more)
    one = root + 1  # the full stride
    calls = 0
    k0, k1 = env_key(np.uint64(call_key(key, b, calls)), 0)
    calls += 1
    _subsample(prior, weights, b, uniform(0, 8, k0, k1), nodes_p, 0)
    for d in range(3):
        node_seek[0, d] = seeker[b, d]
    for v in range(nodes):
        ranked[v] = False
        for a in range(a_n):
            visits[v, a] = 0.0
            value[v, a] = 0.0
            for w in range(branches):
                children[v, a, w] = -1
    if has_prior:
        for a in range(a_n):
            scores[0, a] = root_prior[b, a]
        _ranks(scores[0], node_rank[0])
    else:
        for a in range(a_n):
            scores[1, a] = 0.0
        for _s in range(prior_samples):
            _one_step(nodes_p, root, one, node_seek[0], call_key(key, b, calls), world, gs_full, shared, scores)
            calls += 1
            for a in range(a_n):
                scores[1, a] += scores[0, a]
        _ranks(scores[1], node_rank[0])
    ranked[0] = True
    n_nodes = 1
    for _it in range(iterations):
        cur = 0
        in_tree = True
        src = root  # the belief's slot in nodes_p
        for d in range(3):
            pose[d] = node_seek[0, d]
        steps = 0
        for step in range(depth):
            ck = call_key(key, b, calls)
            calls += 1
            if in_tree:
                if not ranked[cur]:  # a node's ranks are computed on its second visit
                    _one_step(nodes_p, src, one, pose, call_key(key, b, calls), world, gs_full, shared, scores)
                    calls += 1
                    _ranks(scores[0], node_rank[cur])
                    ranked[cur] = True
                node_visits = 0.0
                q_lo, q_hi = math.inf, -math.inf
                for a in range(a_n):
                    nv = visits[cur, a]
                    node_visits += nv
                    if nv > 0:
                        q_lo = min(q_lo, value[cur, a])
                        q_hi = max(q_hi, value[cur, a])
                span = max(q_hi - q_lo, 1e-6)
                if widening == 0.0:
                    allowed = a_n
                else:
                    allowed = min(max(math.ceil(widening * (node_visits + 1.0) ** widening_power), 1), a_n)
                log_n = math.log(max(node_visits, 1.0))
                jk0, jk1 = env_key(np.uint64(ck), 0)
                action = -1
                top = -math.inf
                for a in range(a_n):
                    rank = node_rank[cur, a]
                    if rank >= allowed:
                        continue
                    nv = visits[cur, a]
                    if nv > 0:
                        jitter = uniform(a, 9, jk0, jk1)
                        score = value[cur, a] + exploration * span * math.sqrt(log_n / nv) + 1e-6 * span * jitter
                    else:
                        score = 1e30 - rank
                    if score > top:
                        top = score
                        action = a
            elif rollout_greedy:
                action = _one_step(
                    nodes_p,
                    src,
                    stride,
                    pose,
                    call_key(key, b, calls),
                    world,
                    gs_roll,
                    shared,
                    scores,
                )
                calls += 1
            else:
                k0, k1 = env_key(np.uint64(call_key(key, b, calls)), 0)
                calls += 1
                action = min(np.int64(uniform(0, 9, k0, k1) * f32(a_n)), a_n - 1)
            follow = False
            child = -1
            branch = 0
            if in_tree:
                branch = np.int64(visits[cur, action]) % branches
                child = children[cur, action, branch]
                follow = child >= 0
            expand = in_tree and child < 0 and n_nodes < nodes
            if expand:  # a new node keeps its belief, even at the path's last step
                dst = n_nodes
            elif follow or step == depth - 1:  # the stored child continues, or nothing does
                dst = -1
            else:
                dst = roll_b if src == roll_a else roll_a
            sk = ck
            if common:  # a literal: the branch is compiled only where it is on
                if in_tree:  # the j-th visit of every action of a node draws the same numbers
                    sk = call_key(key ^ _COMMON_SALT, b, cur * nodes + np.int64(visits[cur, action]))
            reward = _simulate(nodes_p, src, pose, action, sk, world, ss, shared, dst, moved)
            p_node[step] = cur
            p_action[step] = action
            p_tree[step] = in_tree
            p_reward[step] = reward
            steps += 1
            if follow:
                src = child
                for d in range(3):
                    pose[d] = node_seek[child, d]
                cur = child
            else:
                if expand:
                    for d in range(3):
                        node_seek[n_nodes, d] = moved[d]
                    children[cur, action, branch] = n_nodes
                    n_nodes += 1
                src = dst
                for d in range(3):
                    pose[d] = moved[d]
                in_tree = False
        ret = 0.0
        for step in range(steps - 1, -1, -1):
            ret = p_reward[step] + discount * ret
            if p_tree[step]:
                node, act = p_node[step], p_action[step]
                count = visits[node, act] + 1.0
                visits[node, act] = count
                value[node, act] += (ret - value[node, act]) / count
    best = 0
    best_key = -math.inf
    for a in range(a_n):
        q_out[b, a] = value[0, a]
        visits_out[b, a] = visits[0, a]
        k = visits[0, a] + min(max(value[0, a], -1e3), 1e3) * 1e-4
        if k > best_key:
            best_key = k
            best = a
    action_out[b] = best


@njit(**_UNCACHED)
def _greedy_scratch(m, a_n):
    """The greedy kernel's scratch for a belief of ``m`` particles, one env, ``K = 1``."""
    return (
        np.empty((4, 1, m), dtype=np.float32),  # the strided belief
        np.ones((1, m), dtype=np.float32),  # uniform weights
        np.empty((1, 3), dtype=np.float32),  # the pose
        np.zeros(1, dtype=np.int64),  # the key
        np.zeros((1, 1), dtype=np.int64),  # the ancestor
        np.zeros((1, 1), dtype=np.float32),  # the bearing noise
        particle_scratch(m),
        np.empty((1, 2), dtype=np.float32),
        np.zeros(1, dtype=np.int64),
    )


@njit(**_UNCACHED)
def make_scratch(settings, n, a_n, bins):
    """One search's arrays ``(tree, path, gs_full, gs_roll, ss, shared)`` for ``settings`` (as
    ``FusedTree.settings``), ``n`` particles a node, ``a_n`` actions and ``bins`` cells a side."""
    iterations, depth, branches, stride = settings[0], settings[1], settings[2], settings[4]
    nodes = iterations + 1
    tree = (
        np.empty((4, nodes + 2, n), dtype=np.float32),  # node beliefs, then the rollout's two
        np.empty((nodes, 3), dtype=np.float32),
        np.zeros((nodes, a_n), dtype=np.int64),
        np.zeros(nodes, dtype=np.bool_),
        np.full((nodes, a_n, branches), -1, dtype=np.int64),
        np.zeros((nodes, a_n), dtype=np.float64),
        np.zeros((nodes, a_n), dtype=np.float64),
        np.zeros((2, a_n), dtype=np.float32),  # one-step scores, and their sum over samples
        np.empty(3, dtype=np.float32),
        np.empty(3, dtype=np.float32),
    )
    path = (
        np.zeros(depth, dtype=np.int64),
        np.zeros(depth, dtype=np.int64),
        np.zeros(depth, dtype=np.bool_),
        np.zeros(depth, dtype=np.float64),
    )
    ss = (
        np.empty((4, n), dtype=np.float32),
        np.empty((2, n), dtype=np.float32),
        np.zeros(n, dtype=np.float32),
        np.empty(n, dtype=np.float32),
        np.empty(n, dtype=np.float32),
        np.empty(n, dtype=np.float32),
        np.empty(n, dtype=np.int32),
        np.empty(n, dtype=np.float32),
        np.empty(n, dtype=np.float64),
    )
    shared = (
        np.full(bins * bins, -1, dtype=np.int32),
        np.empty((a_n, 3), dtype=np.float32),
        np.empty((a_n, 3), dtype=np.float32),
        np.zeros((a_n, 4), dtype=np.float32),
        np.zeros((a_n, 4), dtype=np.float32),
        np.zeros((4, 1, 1), dtype=np.float32),
    )
    m_roll = (n + stride - 1) // stride
    return tree, path, _greedy_scratch(n, a_n), _greedy_scratch(m_roll, a_n), ss, shared


@njit(nogil=True, **_UNCACHED)
def _tree_kernel(
    start, stop, prior, weights, seeker, root_prior, has_prior, key, settings, fsettings, world, n,
    q_out, visits_out, action_out, common,
):  # fmt: skip
    """``_search_env`` for the envs ``start`` to ``stop - 1`` of ``prior [4, B, N]``, ``weights
    [B, N]``, ``seeker [B, 3]``, with arrays of its own (the GIL released: ``FusedTree`` runs
    slices of a batch on threads of its own)."""
    literally(common)  # compiled once per value
    tree, path, gs_full, gs_roll, ss, shared = make_scratch(settings, n, world[0].shape[0], world[2][IP.BINS])
    for b in range(start, stop):
        _search_env(
            b, prior, weights, seeker, root_prior, has_prior, key, settings, fsettings,
            world, tree, path, gs_full, gs_roll, ss, shared, q_out, visits_out, action_out, common,
        )  # fmt: skip


class FusedTree:
    """The kernel's torch glue for one ``MCTSPolicy`` (its params, sensor, velocities, lambdas
    and search settings). A batch is searched in ``torch.get_num_threads()`` contiguous slices on
    as many threads (at most one an env; the kernel releases the GIL, and each slice has arrays of
    its own, so an env's numbers do not depend on the slice), so ``--threads`` sets both. Not
    numba's parallel loops: their OpenMP layer shares torch's runtime (one call set torch's thread
    count to 2), and they took some 6 s more to compile.

    ``search(particles [B, N, 4], weights [B, N], seeker [B, 3], root_prior [B, A] or None,
    key) -> (q [B, A], visits [B, A], action int64 [B])`` (tensors). ``key``: the decision's
    63-bit key (``MCTSPolicy`` draws one from its generator per decision).
    """

    def __init__(
        self,
        params: SimParams,
        sensor: Sensor,
        velocities: torch.Tensor,
        lambdas,
        *,
        iterations: int,
        depth: int,
        particles: int,
        discount: float,
        exploration: float,
        branches: int,
        rollout: str,
        widening: float,
        widening_power: float,
        prior_samples: int,
        rollout_particles: int,
        common_numbers: bool = False,
    ):
        self.common_numbers = bool(common_numbers)
        self.fp, self.ip = pack_params(params, sensor)  # ValueError where the kernel cannot run
        self.velocities = as_numpy(velocities)
        self.lam = np.asarray(lambdas, dtype=np.float32)
        a_n, n = self.velocities.shape[0], particles
        stride = max(1, particles // rollout_particles)
        self.settings = np.array(
            [iterations, depth, branches, rollout == "greedy", stride, prior_samples], dtype=np.int64
        )
        self.fsettings = np.array([discount, exploration, widening, widening_power], dtype=np.float64)
        self.n_particles = n
        self._no_prior = np.zeros((1, a_n), dtype=np.float32)
        self._pool: ThreadPoolExecutor | None = None
        self._pool_size = 0

    def search(self, particles, weights, seeker, root_prior, key: int):
        batch = weights.shape[0]
        a_n = self.velocities.shape[0]
        q = np.empty((batch, a_n), dtype=np.float64)
        visits = np.empty((batch, a_n), dtype=np.float64)
        action = np.empty(batch, dtype=np.int64)
        has_prior = root_prior is not None
        args = (
            as_numpy(particles.permute(2, 0, 1)),
            as_numpy(weights),
            as_numpy(seeker),
            as_numpy(root_prior) if has_prior else self._no_prior,
            has_prior,
            np.int64(key),
            self.settings,
            self.fsettings,
            (self.velocities, self.fp, self.ip, self.lam),
            self.n_particles,
            q,
            visits,
            action,
            self.common_numbers,
        )
        threads = max(1, min(torch.get_num_threads(), batch))
        if threads == 1:
            _tree_kernel(0, batch, *args)
        else:  # contiguous slices of the batch, one a thread (the kernel releases the GIL)
            if self._pool_size != threads:
                if self._pool is not None:
                    self._pool.shutdown()
                self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="bearingrl-tree")
                self._pool_size = threads
            bounds = [batch * i // threads for i in range(threads + 1)]
            jobs = [self._pool.submit(_tree_kernel, lo, hi, *args) for lo, hi in zip(bounds, bounds[1:])]
            for job in jobs:
                job.result()
        return torch.from_numpy(q).float(), torch.from_numpy(visits).float(), torch.from_numpy(action)
