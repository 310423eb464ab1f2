"""Belief-space Monte Carlo tree search over the discrete headings, batched over envs.

The greedy planner (``policies/greedy.py``, over ``sim.lookahead``) looks one step ahead. This planner searches a tree
of beliefs ``depth`` steps deep with UCT, for all ``B`` envs of a batch at once: every tensor is
``[envs x tree nodes x particles]`` and the Python loop runs over iterations and depth, never
over envs, actions or particles. It maximises the same objective as greedy, eq. 10 of
``docs/model.md`` with the tracking term replaced by its posterior expectation, summed over the
planning horizon with a discount ``gamma``:

    V(b) = max_a E[ r(b'_a) + gamma V(b'_a) ],   r(b') = l1 H_n(b') + l2 E_n(b') + l3 C(b').

How one decision is made, from the current particles and weights (``("state", ...)`` keys of
``RadiolocationEnv(emit_state=True)``; the true target ``("state", "target")`` is never read):

1. **Subsample** the root belief to ``particles`` particles (systematic resampling by weight).
   Every node of the tree holds such a particle set and a seeker pose.
2. **Simulate one belief step** (the belief MDP's transition, used in the tree and in
   rollouts) from a node's particles with action ``a``: predict the particles with the
   filter's motion model (``sim.filter.predict``, fresh process noise); move the seeker
   (``sim.world.seeker_step``); draw one hypothetical target from the predicted particles and
   its bearing from the *filter's* sensor model (``filter_sigma_deg`` where it differs from
   the true noise); weight the predicted particles with the sensor's ``log_likelihood``;
   score the weighted posterior with ``r`` (``H_n`` of its ``bins x bins`` histogram, summed
   over the occupied cells only; ``E_n``
   = one minus the weighted mean distance of the particles from the posterior mean over
   ``L sqrt 2``, the posterior expectation of the env's privileged term, as greedy; ``C`` = one
   minus the posterior mass within ``d`` of the moved seeker); then resample it (stratified,
   as the filter does) into the child's particle set. The next bearing is thus sampled from
   the belief's own predictive distribution ``p(z | b, a)``.
3. **Tree**: a node has, per action, up to ``branches`` observation children (sparse
   sampling: the ``j``-th visit of action ``a`` goes to child ``j mod branches``, created on
   its first visit), so the tree is closed loop: the actions deeper down are chosen after a
   sampled bearing, as the real seeker will. The reward of a tree edge is sampled afresh at
   every visit (a new bearing from the same belief), so ``Q`` averages ``n(h, a)`` immediate
   rewards, not ``branches`` of them (with two stored outcomes per action the search chases
   lucky draws); the stored children carry only the continuation. When a node is first
   selected from (the root at once, other nodes on their second visit, so leaves cost
   nothing), its ``n_headings + 1`` actions are ranked by greedy's one-step estimate at its
   belief (one sampled bearing per action, shared by all; ``prior_samples`` of them at the
   root). **Progressive widening**: a
   node visited ``N`` times may try only its ``ceil(widening * (N + 1) ** widening_power)``
   best-ranked actions, untried ones first (best rank first); among those it selects by UCT,
   ``argmax Q(h, a) + c * span(h) * sqrt(ln N(h) / n(h, a))`` with ``span(h)`` the spread of
   the node's ``Q`` values (so ``c = exploration`` is free of the reward's scale).
4. **Expansion and rollout**: each iteration adds at most one node (the first missing child on
   its path), then continues to ``depth`` steps with the rollout policy (``"greedy"``: greedy's
   one-step objective with one sampled bearing per action, shared by all actions, on every
   ``particles // rollout_particles``-th particle of the belief; ``"random"``: uniform actions).
5. **Backup**: the discounted return from every tree edge of the path updates that edge's
   mean ``Q`` and visit count.
6. **Decide** the root action with the most visits (ties: the larger ``Q``); with
   ``root="gumbel"`` the root instead spends its simulations by sequential halving over
   ``considered`` Gumbel-sampled actions and decides as Gumbel search does (``policies.gumbel``). The root's
   ``Q`` values are written as ``"action_value"`` (``-inf`` for unvisited actions), so a
   shield (``bearingrl.envs.SafetyShield``) can pick the best safe action.

**With a policy-value network** (``net=FILE``, ``policies.policy_value``, trained by
``bearingrl expert-iteration``) its logits rank the actions of the root and of every node in place of greedy's
estimate, and a simulation ends where it leaves the tree: its last edge's reward plus ``gamma``
times the network's value of the new belief, in place of the rollout (AlphaZero's and BetaZero's
leaf evaluation); ``depth`` then caps only the path within the tree.

``backend="fused"`` runs the same search as one numba kernel per decision (``kernels.tree``),
env after env: some 50 times faster at B = 1 (docs/performance.md), with the counter-based
random numbers of the fused kernels, so its decisions are not the eager tree's; one emitter,
the UCT root and no network (a learned root prior is fine).

With ``depth=1`` this is a Monte Carlo estimate of greedy's one-step objective. All random
numbers come from the planner's own generator (``seed``): same seed, same decisions; the env's
noise stream is not touched. The lambdas default to the env config's.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bearingrl.config import EnvConfig
from bearingrl.envs.radiolocation import discrete_directions
from bearingrl.policies import gumbel as gumbel_fns
from bearingrl.policies.greedy import STATE_KEYS, read_belief_state
from bearingrl.sim import belief as belief_fns
from bearingrl.sim import make_simulator
from bearingrl.sim.emitters import emitter_axis, mean_over_emitters, state_batch_shape, to_rows
from bearingrl.sim.filter import (
    FilterParams,
    gather_particles,
    predict,
    stratified_resample_indices,
    systematic_indices,
)
from bearingrl.sim.lookahead import expected_error, near_mass, planner_lambdas, planner_sensor
from bearingrl.sim.world import seeker_step

ROLLOUTS = ("greedy", "random")
NET_LEAVES = ("edge", "tail")
ROOTS = ("uct", "gumbel")
TREE_BACKENDS = ("eager", "fused")


class RootResult(NamedTuple):
    """What a search says of its roots: ``q`` and ``visits`` ``[B, A]``, the chosen ``action``
    ``int64 [B]``, and with the Gumbel root its improved policy ``[B, A]`` (else ``None``)."""

    q: torch.Tensor
    visits: torch.Tensor
    action: torch.Tensor
    improved: torch.Tensor | None


def most_visited(q: torch.Tensor, visits: torch.Tensor) -> torch.Tensor:
    """The root action ``int64 [B]`` with the most ``visits [B, A]``; ties go to the larger ``q``
    (``Q < 3 sum|l| + 1`` per step, so the weight is safe)."""
    return (visits + q.clamp(-1e3, 1e3) * 1e-4).argmax(-1)


def _check_int(name: str, value, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(f"MCTSPolicy.{name} must be an integer in [{low}, {high}], got {value!r}")
    return value


def _check_float(name: str, value, low: float, high: float, open_low: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value > high or value < low or (open_low and value == low):
        bracket = "(" if open_low else "["
        raise ValueError(f"MCTSPolicy.{name} must be in {bracket}{low}, {high}], got {value!r}")
    return float(value)


def systematic_subsample(particles: torch.Tensor, weights: torch.Tensor, n: int, u: torch.Tensor) -> torch.Tensor:
    """``n`` equally weighted particles drawn by weight: ``particles [B, N, 4]``, ``weights
    [B, N]``, one uniform per row ``u [B]`` -> ``[4, B, n]`` (systematic resampling)."""
    return gather_particles(particles.permute(2, 0, 1), systematic_indices(weights, n, u))


def sparse_entropy_norm(cells: tuple[torch.Tensor, torch.Tensor], bins: int, weights: torch.Tensor) -> torch.Tensor:
    """``H_n`` of the weighted ``bins x bins`` histograms of particles in cells ``(row, col)``
    (``int64 [R, n]`` each, from ``sim.belief.bin_index``) under ``weights [R, X, n]`` (rows sum
    to one) -> ``[R, X]``: the value of ``sim.belief.entropy_norm(sim.belief.histogram(...))``
    (tested equal), summed over the occupied cells only (sort the particles by cell once, then
    segment sums), so it costs ``O(n)`` per branch instead of ``O(bins^2)``."""
    row, col = cells
    cell = row * bins + col
    order = cell.argsort(-1)
    sorted_cell = torch.gather(cell, -1, order)
    start = torch.ones_like(sorted_cell, dtype=torch.bool)
    start[:, 1:] = sorted_cell[:, 1:] != sorted_cell[:, :-1]
    segment = (start.cumsum(-1) - 1)[:, None, :].expand_as(weights)  # [R, X, n]
    sorted_w = torch.gather(weights, -1, order[:, None, :].expand_as(weights))
    mass = torch.zeros_like(weights).scatter_add_(-1, segment, sorted_w)
    neg_h = mass.clamp_min(1e-30).log_().mul_(mass).sum(-1)
    return neg_h.mul_(1.0 / math.log(bins * bins)).add_(1.0).clamp_(0.0, 1.0)


class MCTSPolicy(TensorDictModuleBase):
    """Belief-space UCT over the discrete actions, maximising the discounted eq. 10 reward.

    Args:
        config: the env's config (world, sensor, filter, reward lambdas, ``n_headings``).
        iterations: simulations per decision (each adds at most one tree node).
        depth: planning horizon in steps (tree plus rollout).
        particles: particles per tree node (a subsample of the filter's).
        discount: ``gamma`` in (0, 1].
        exploration: UCT constant ``c``, relative to the spread of a node's ``Q`` values.
        branches: observation children per (node, action).
        rollout: ``"greedy"`` (one-sample greedy on ``rollout_particles`` of the node's
            particles) or ``"random"``.
        widening, widening_power: progressive widening: a node visited ``N`` times tries its
            ``ceil(widening * (N + 1) ** widening_power)`` best actions by greedy's one-step
            estimate; ``widening=0`` tries all (plain UCT).
        prior_samples: sampled bearings per action for the root's one-step estimate.
        rollout_particles: particles the greedy rollout policy looks at.
        seed: seeds the planner's own generator.
        lambdas: ``(l1, l2, l3)``; default: the config's.
        net: a policy-value network file (``policies.policy_value.save_network``).
        net_prior: with ``net``, its logits rank the nodes' actions (else greedy's estimate does).
        net_leaf: with ``net``, ``"edge"``: its value ends a simulation where it leaves the tree;
            ``"tail"``: the rollout runs to ``depth`` and the value of its last belief is added.
        root: ``"uct"`` (progressive widening and UCT, the most visited action) or ``"gumbel"``
            (``policies.gumbel``: ``considered`` actions by Gumbel-top-k, sequential halving).
        considered: the Gumbel root's candidates.
        backend: ``"eager"`` (torch, batched over envs; the default, whatever the world's
            backend) or ``"fused"`` (``kernels.tree``: the same search as one numba kernel per
            decision, env after env, with the counter-based random numbers: same seed, same
            decisions, but not the eager tree's decisions; one emitter, the UCT root, no
            ``net``; compiled once a process, some 8 s).
        common_numbers: with ``backend="fused"``, the ``j``-th visit of every action of a node
            draws the same random numbers (process noise, hypothetical target, bearing noise), so
            that the actions' ``Q`` differ by the actions more than by the draws (common random
            numbers, as greedy's one-step estimate has); rollouts draw afresh.

    Reads ``("state", "particles") [*B, N, 4]``, ``("state", "weights") [*B, N]`` and
    ``("state", "seeker") [*B, 3]`` and writes ``"action"`` (``int64 [*B]`` for a discrete env,
    the chosen heading's unit vector ``[*B, 2]`` for a continuous one, zeros for the null
    action) and ``"action_value"`` ``[*B, A]`` (the root's ``Q``; ``-inf`` where unvisited).
    """

    def __init__(
        self,
        config: EnvConfig | None = None,
        iterations: int = 100,
        depth: int = 5,
        particles: int = 200,
        discount: float = 0.95,
        exploration: float = 1.0,
        branches: int = 2,
        rollout: str = "greedy",
        widening: float = 1.0,
        widening_power: float = 0.5,
        prior_samples: int = 4,
        rollout_particles: int = 50,
        seed: int = 0,
        lambdas: tuple[float, float, float] | None = None,
        net: str | None = None,
        net_prior: bool = True,
        net_leaf: str = "edge",
        root: str = "uct",
        considered: int = 8,
        backend: str = "eager",
        common_numbers: bool = False,
        device: torch.device | str = "cpu",
    ):
        super().__init__()
        self.config = cfg = config if config is not None else EnvConfig()
        self.iterations = _check_int("iterations", iterations, 1, 100_000)
        self.depth = _check_int("depth", depth, 1, 1000)
        self.n_particles = _check_int("particles", particles, 1, 1_000_000)
        self.discount = _check_float("discount", discount, 0.0, 1.0, open_low=True)
        self.exploration = _check_float("exploration", exploration, 0.0, 1e6)
        self.branches = _check_int("branches", branches, 1, 1000)
        if rollout not in ROLLOUTS:
            raise ValueError(f"MCTSPolicy.rollout must be one of {list(ROLLOUTS)}, got {rollout!r}")
        self.rollout = rollout
        self.widening = _check_float("widening", widening, 0.0, 1e6)
        self.widening_power = _check_float("widening_power", widening_power, 0.0, 1.0)
        self.prior_samples = _check_int("prior_samples", prior_samples, 1, 10_000)
        self.rollout_particles = _check_int("rollout_particles", rollout_particles, 1, 1_000_000)
        self.in_keys = list(STATE_KEYS)
        self.out_keys = ["action", "action_value"]
        self.device = torch.device(device)
        self.params = make_simulator(cfg).params
        self.filter_params = FilterParams(
            **{
                **self.params.filter.__dict__,
                "n_particles": self.n_particles,
                "ess_fraction": None,
                "inject_fraction": 0.0,
            }
        )
        self.sensor = planner_sensor(cfg)
        self.lambdas = planner_lambdas(cfg, lambdas)
        self.unit_directions = discrete_directions(cfg.n_headings).to(self.device)  # [A, 2]
        self.velocities = self.unit_directions * cfg.seeker_speed_mps
        self.generator = torch.Generator(device=self.device)
        self.set_seed(seed)
        self.net_file, self.net, self.net_digest = None, None, ""
        if not isinstance(net_prior, bool):
            raise ValueError(f"MCTSPolicy.net_prior must be true or false, got {net_prior!r}")
        if net_leaf not in NET_LEAVES:
            raise ValueError(f"MCTSPolicy.net_leaf must be one of {list(NET_LEAVES)}, got {net_leaf!r}")
        self.net_prior, self.net_leaf = net_prior, net_leaf
        if root not in ROOTS:
            raise ValueError(f"MCTSPolicy.root must be one of {list(ROOTS)}, got {root!r}")
        self.root = root
        self.considered = _check_int("considered", considered, 1, 1000)
        self.k = cfg.n_emitters  # a node holds the K emitters' particles side by side
        if net is not None and self.k > 1:
            raise ValueError(f"MCTSPolicy.net reads one belief; the env has n_emitters={self.k}")
        if net is not None:
            from bearingrl.policies.policy_value import network_file

            if not isinstance(net, str) or not net:
                raise ValueError(f"MCTSPolicy.net must be a network file's path, got {net!r}")
            loaded, self.net_digest = network_file(net, self.n_actions)
            self.net_file, self.net = net, loaded.to(self.device)
        if backend not in TREE_BACKENDS:
            raise ValueError(f"MCTSPolicy.backend must be one of {list(TREE_BACKENDS)}, got {backend!r}")
        self.backend = backend
        if not isinstance(common_numbers, bool) or (common_numbers and backend != "fused"):
            raise ValueError(
                "MCTSPolicy.common_numbers must be true or false, and true only with backend='fused'; "
                f"got {common_numbers!r}"
            )
        self.common_numbers = common_numbers
        self._fused = self._make_fused() if backend == "fused" else None

    def _make_fused(self):
        """The fused tree (``kernels.tree.FusedTree``), or ``ValueError`` naming what it cannot run."""
        unsupported = [
            (self.k > 1, f"n_emitters={self.k} (one emitter only)"),
            (self.net is not None, "net (no policy-value network; a learned root prior is fine)"),
            (self.root != "uct", f"root={self.root!r} (the UCT root only)"),
            (self.device.type != "cpu", f"device={self.device.type!r} (CPU only)"),
        ]
        for refused, what in unsupported:
            if refused:
                raise ValueError(f"MCTSPolicy.backend='fused' does not run {what}; use backend='eager'")
        from bearingrl.kernels.tree import FusedTree

        return FusedTree(
            self.params,
            self.sensor,
            self.velocities,
            self.lambdas,
            iterations=self.iterations,
            depth=self.depth,
            particles=self.n_particles,
            discount=self.discount,
            exploration=self.exploration,
            branches=self.branches,
            rollout=self.rollout,
            widening=self.widening,
            widening_power=self.widening_power,
            prior_samples=self.prior_samples,
            rollout_particles=self.rollout_particles,
            common_numbers=self.common_numbers,
        )

    def use_network(self, net, label: str) -> None:
        """Guide the tree with a loaded ``PolicyValueNet`` as ``net=FILE`` does (``label`` names it)."""
        if net.n_actions != self.n_actions:
            raise ValueError(f"MCTSPolicy: the network scores {net.n_actions} actions, the env has {self.n_actions}")
        if self.backend == "fused":
            raise ValueError("MCTSPolicy.backend='fused' does not run a policy-value network; use backend='eager'")
        self.net, self.net_file, self.net_digest = net.to(self.device).eval(), label, "in memory"

    @property
    def rolls_out(self) -> bool:
        """Whether a simulation continues past the tree's edge with the rollout policy."""
        return self.net is None or self.net_leaf == "tail"

    @property
    def n_actions(self) -> int:
        return self.velocities.shape[0]

    def set_seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    # ------------------------------------------------------------------ the belief MDP

    def reward(self, predicted: torch.Tensor, weights: torch.Tensor, seekers: torch.Tensor) -> torch.Tensor:
        """eq. 10 with the posterior expected tracking term, for ``X`` branches per row that share
        the particles: ``predicted [4, R, n]``, posterior ``weights [R, X, n]`` (sum to one),
        moved ``seekers [R, X, 3]`` -> ``[R, X]``."""
        p = self.params
        size = p.domain_size_m
        entropy = sparse_entropy_norm(belief_fns.bin_index(predicted, size, p.bins), p.bins, weights)
        rows, x, n = weights.shape
        tracking = (1.0 - expected_error(predicted, weights) / (size * math.sqrt(2.0))).clamp_(0.0, 1.0)
        near = near_mass(predicted, seekers, weights.reshape(rows * x, 1, n), p.safe_distance_m).view(rows, x)
        l1, l2, l3 = self.lambdas
        return l1 * entropy + l2 * tracking + l3 * (1.0 - near)

    def _emitter_rows(self, particles: torch.Tensor) -> torch.Tensor:
        """A node's particles ``[4, R, K * n]`` as one row per emitter ``[4, R * K, n]``."""
        _, rows, width = particles.shape
        return particles.reshape(4, rows * self.k, width // self.k)

    def simulate(
        self, particles: torch.Tensor, seeker: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One belief step (module docstring, step 2): ``particles [4, R, K * n]`` (the ``K``
        emitters' ``n`` particles side by side), ``seeker [R, 3]``, ``action int64 [R]`` ->
        ``(child particles [4, R, K * n], moved seeker [R, 3], reward [R])``; with several
        emitters each is measured on its own channel and the reward is the mean over them."""
        gen, device = self.generator, particles.device
        p, k = self.params, self.k
        _, rows, width = particles.shape
        particles = self._emitter_rows(particles)
        emitter_rows, n = particles.shape[1:]
        predicted = predict(
            particles, torch.randn((4, emitter_rows, n), generator=gen, device=device), self.filter_params
        )
        moved = seeker_step(seeker, self.velocities[action], p.dt_s, p.domain_size_m, p.max_turn_rad)
        moved_rows = to_rows(moved, k)
        pick = torch.randint(n, (emitter_rows, 1), generator=gen, device=device)
        target = torch.gather(predicted, 2, pick[None].expand(4, emitter_rows, 1))[..., 0].T  # [R * K, 4]
        z = self.sensor.measure(moved_rows, target, self.sensor.draw_noise((emitter_rows,), gen, device))
        weights = belief_fns.normalised_weights(self.sensor.log_likelihood(z, moved_rows, predicted))
        reward = mean_over_emitters(self.reward(predicted, weights[:, None], moved_rows[:, None])[:, 0], k)
        index = stratified_resample_indices(weights, torch.rand((emitter_rows, n), generator=gen, device=device))
        return gather_particles(predicted, index).view(4, rows, width), moved, reward

    def one_step_rewards(self, particles: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
        """Greedy's one-sample estimate of every action's next reward at beliefs ``particles
        [4, R, K * n]``, ``seeker [R, 3]`` -> ``[R, A]`` (the mean over the emitters): one
        predicted particle set and one hypothetical target and noise draw per emitter, shared by
        all actions (common random numbers)."""
        gen, device = self.generator, particles.device
        p, k = self.params, self.k
        rows = particles.shape[1]
        particles = self._emitter_rows(particles)
        emitter_rows, n = particles.shape[1:]
        a = self.n_actions
        predicted = predict(
            particles, torch.randn((4, emitter_rows, n), generator=gen, device=device), self.filter_params
        )
        moved = seeker_step(
            seeker.repeat_interleave(a, dim=0), self.velocities.repeat(rows, 1), p.dt_s, p.domain_size_m, p.max_turn_rad
        ).view(rows, a, 3)
        moved = to_rows(moved, k)
        pick = torch.randint(n, (emitter_rows, 1), generator=gen, device=device)
        target = torch.gather(predicted, 2, pick[None].expand(4, emitter_rows, 1))[..., 0].T  # [R * K, 4]
        z = self.sensor.measure(moved, target[:, None], self.sensor.draw_noise((emitter_rows, 1), gen, device))
        loglik = self.sensor.log_likelihood(z, moved, predicted[:, :, None, :])  # [R * K, A, n]
        return mean_over_emitters(self.reward(predicted, belief_fns.normalised_weights(loglik), moved), k)

    def rollout_action(self, particles: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
        """The rollout policy's action ``int64 [R]`` at beliefs ``particles [4, R, n]`` (greedy
        on every ``n // rollout_particles``-th particle)."""
        if self.rollout == "random":
            return torch.randint(
                self.n_actions, (particles.shape[1],), generator=self.generator, device=particles.device
            )
        stride = max(1, self.n_particles // self.rollout_particles)
        rows = particles.shape[1]  # every emitter's particles strided alike
        strided = particles.reshape(4, rows, self.k, -1)[..., ::stride].reshape(4, rows, -1)
        return self.one_step_rewards(strided, seeker).argmax(-1)

    def evaluate_beliefs(self, particles: torch.Tensor, seeker: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's ``(logits [R, A], value [R])`` at equally weighted beliefs ``particles
        [4, R, n]``, ``seeker [R, 3]``."""
        return self.net.evaluate(particles.permute(1, 2, 0), None, seeker, self.config)

    def node_scores(self, particles: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
        """What ranks a node's actions ``[R, A]``: the network's logits, or greedy's one-step
        estimate without a network."""
        if self.net is not None and self.net_prior:
            return self.evaluate_beliefs(particles, seeker)[0]
        return self.one_step_rewards(particles, seeker)

    @staticmethod
    def _ranks(prior: torch.Tensor) -> torch.Tensor:
        """Rank of every action by its prior ``[R, A]`` (0 = the largest)."""
        return prior.argsort(dim=-1, descending=True, stable=True).argsort(dim=-1)

    def _widened(self, node_visits: torch.Tensor) -> torch.Tensor:
        """How many actions (best ranked first) a node visited ``N`` times may try:
        ``ceil(widening * (N + 1) ** widening_power)``, all of them with ``widening = 0``."""
        if self.widening == 0.0:
            return torch.full_like(node_visits, self.n_actions)
        return (node_visits + 1.0).pow(self.widening_power).mul(self.widening).ceil().clamp(1, self.n_actions)

    # ------------------------------------------------------------------ search

    def search(
        self,
        particles: torch.Tensor,
        weights: torch.Tensor,
        seeker: torch.Tensor,
        root_prior: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The root's ``Q`` and visit counts ``[B, A]`` of ``search_roots``."""
        found = self.search_roots(particles, weights, seeker, root_prior)
        return found.q, found.visits

    def search_roots(
        self,
        particles: torch.Tensor,
        weights: torch.Tensor,
        seeker: torch.Tensor,
        root_prior: torch.Tensor | None = None,
    ) -> RootResult:
        """Run the search for ``B`` envs: ``particles [B, N, 4]``, ``weights [B, N]``, ``seeker
        [B, 3]`` (with ``K`` emitters ``[B, K, N, 4]`` and ``[B, K, N]``) -> ``RootResult``.
        ``root_prior [B, A]`` (larger = better; e.g. a learned policy's logits) ranks the root's
        actions for progressive widening in place of greedy's one-step estimate (the Gumbel root
        reads it as logits)."""
        gen, device = self.generator, weights.device
        batch = weights.shape[0]
        a_count, w_count, n = self.n_actions, self.branches, self.n_particles
        if root_prior is not None and root_prior.shape != (batch, a_count):
            raise ValueError(
                f"MCTSPolicy.search: root_prior must be [{batch}, {a_count}], got {list(root_prior.shape)}"
            )
        if self._fused is not None:
            key = int(torch.randint(2**62, (1,), generator=gen))  # one key per decision
            q, n_root, chosen = self._fused.search(particles, weights, seeker, root_prior, key)
            return RootResult(q, n_root, chosen, None)
        nodes = self.iterations + 1
        rows = torch.arange(batch, device=device)

        k = self.k
        node_particles = torch.empty((4, batch, nodes, k * n), device=device)
        node_seeker = torch.empty((batch, nodes, 3), device=device)
        big_n = weights.shape[-1]
        node_particles[:, :, 0] = systematic_subsample(
            particles.reshape(batch * k, big_n, 4),
            weights.reshape(batch * k, big_n),
            n,
            torch.rand(batch * k, generator=gen, device=device),
        ).view(4, batch, k * n)
        node_seeker[:, 0] = seeker
        # Action ranks by greedy's one-step estimate (0 = best), for progressive widening.
        node_rank = torch.zeros((batch, nodes, a_count), dtype=torch.int64, device=device)
        learned = root_prior is not None or (self.net is not None and self.net_prior)
        if root_prior is None and self.net is not None and self.net_prior:
            root_prior = self.net.evaluate(particles, weights, seeker, self.config)[0]
        elif root_prior is None:
            root_prior = sum(self.one_step_rewards(node_particles[:, :, 0], seeker) for _ in range(self.prior_samples))
        gumbel = None
        if self.root == "gumbel":
            logits = root_prior.to(device) if learned else gumbel_fns.prior_logits(root_prior.to(device))
            u = torch.rand((batch, a_count), generator=gen, device=device).clamp_(1e-12, 1.0 - 1e-7)
            g = -torch.log(-torch.log(u))
            m = min(self.considered, a_count)
            order = (g + logits).topk(m, dim=-1).indices  # the candidates, best first
            schedule = gumbel_fns.halving_schedule(m, self.iterations)
            gumbel = (g, logits)
        node_rank[:, 0] = self._ranks(root_prior.to(device))
        ranked = torch.zeros((batch, nodes), dtype=torch.bool, device=device)
        ranked[:, 0] = True
        children = torch.full((batch, nodes, a_count, w_count), -1, dtype=torch.int64, device=device)
        visits = torch.zeros((batch, nodes, a_count), device=device)
        value = torch.zeros((batch, nodes, a_count), device=device)
        n_nodes = torch.ones(batch, dtype=torch.int64, device=device)
        c = self.exploration

        for it in range(self.iterations):
            if gumbel is not None and it > 0 and schedule[it][1] != schedule[it - 1][1]:  # a phase ends: re-rank
                order = self._halve(order, schedule[it - 1][1], gumbel, value[:, 0], visits[:, 0])
            cur = torch.zeros(batch, dtype=torch.int64, device=device)
            in_tree = torch.ones(batch, dtype=torch.bool, device=device)
            belief, pose = node_particles[:, :, 0], seeker
            path_node, path_action, path_tree, rewards = [], [], [], []
            for _d in range(self.depth):
                fresh = in_tree & ~ranked[rows, cur]  # a node's ranks are computed on its second visit
                if bool(fresh.any()):
                    e, node = rows[fresh], cur[fresh]
                    node_rank[e, node] = self._ranks(self.node_scores(belief[:, e], pose[e]))
                    ranked[e, node] = True
                q, nv = value[rows, cur], visits[rows, cur]  # [B, A]
                node_visits = nv.sum(-1)  # a node's visits are its actions' visits (exact counts)
                tried = nv > 0
                rank = node_rank[rows, cur]
                allowed = rank < self._widened(node_visits)[:, None]
                q_lo = torch.where(tried, q, math.inf).amin(-1, keepdim=True)
                q_hi = torch.where(tried, q, -math.inf).amax(-1, keepdim=True)
                span = (q_hi - q_lo).clamp_min(1e-6)
                bonus = c * span * (node_visits.clamp_min(1.0).log()[:, None] / nv.clamp_min(1.0)).sqrt()
                jitter = torch.rand((batch, a_count), generator=gen, device=device)
                score = torch.where(tried, q + bonus + 1e-6 * span * jitter, 1e30 - rank)
                action = torch.where(allowed, score, -math.inf).argmax(-1)
                if gumbel is not None and _d == 0:  # the root's simulation goes where the halving sends it
                    action = order[:, schedule[it][0]]
                if self.rolls_out and not bool(in_tree.all()):
                    action = torch.where(in_tree, action, self.rollout_action(belief, pose))
                child_belief, child_pose, reward = self.simulate(belief, pose, action)

                branch = visits[rows, cur, action].long() % w_count
                child = children[rows, cur, action, branch]
                follow = in_tree & (child >= 0)
                expand = in_tree & (child < 0) & (n_nodes < nodes)
                if bool(follow.any()):
                    stored = child.clamp_min(0)
                    child_belief = torch.where(follow[None, :, None], node_particles[:, rows, stored], child_belief)
                    child_pose = torch.where(follow[:, None], node_seeker[rows, stored], child_pose)
                if bool(expand.any()):
                    e = rows[expand]
                    new = n_nodes[e]
                    node_particles[:, e, new] = child_belief[:, e]
                    node_seeker[e, new] = child_pose[e]
                    children[e, cur[e], action[e], branch[e]] = new
                    n_nodes[e] += 1
                if not self.rolls_out:  # the edge that leaves the tree ends with the network's value
                    leaving = in_tree & ~follow
                    if bool(leaving.any()):
                        e = rows[leaving]
                        leaf_value = self.evaluate_beliefs(child_belief[:, e], child_pose[e])[1]
                        reward = reward.index_add(0, e, self.discount * leaf_value)
                    reward = torch.where(in_tree, reward, 0.0)
                path_node.append(cur)
                path_action.append(action)
                path_tree.append(in_tree)
                rewards.append(reward)
                cur = torch.where(follow, child, cur)
                in_tree = follow
                belief, pose = child_belief, child_pose
                if not self.rolls_out and not bool(in_tree.any()):
                    break

            ret = torch.zeros(batch, device=device)
            if self.net is not None and self.rolls_out:  # the rollout's tail: the value of its last belief
                ret = self.evaluate_beliefs(belief, pose)[1]
            for d in reversed(range(len(rewards))):
                ret = rewards[d] + self.discount * ret
                e = rows[path_tree[d]]
                node, act = path_node[d][e], path_action[d][e]
                count = visits[e, node, act] + 1.0
                visits[e, node, act] = count
                value[e, node, act] += (ret[e] - value[e, node, act]) / count
        q, n_root = value[:, 0], visits[:, 0]
        if gumbel is None:
            return RootResult(q, n_root, most_visited(q, n_root), None)
        final = self._halve(order, schedule[-1][1], gumbel, q, n_root)[:, 0]
        return RootResult(q, n_root, final, gumbel_fns.improved_policy(q, n_root, gumbel[1]))

    @staticmethod
    def _halve(order: torch.Tensor, remaining: int, gumbel, q: torch.Tensor, visits: torch.Tensor) -> torch.Tensor:
        """``order [B, m]`` with its first ``remaining`` candidates (those still in the race)
        sorted by ``g + logits + sigma(q)``, best first; the eliminated ones stay behind them."""
        head = order[:, :remaining]
        scores = gumbel_fns.candidate_scores(gumbel[0], gumbel[1], q, visits, head)
        ranked = head.gather(-1, scores.argsort(dim=-1, descending=True, stable=True))
        return torch.cat((ranked, order[:, remaining:]), -1)

    # ------------------------------------------------------------------ module interface

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.act(tensordict)

    def act(self, tensordict: TensorDictBase, root_prior: torch.Tensor | None = None) -> TensorDictBase:
        """``forward``, with an optional ``root_prior [*B, A]`` for the root's action ranks
        (``search``)."""
        particles, weights, seeker = read_belief_state(tensordict, "MCTSPolicy")
        emitters = emitter_axis(self.k)
        batch_shape = state_batch_shape(weights, self.k)
        n = weights.shape[-1]
        if root_prior is not None:
            root_prior = root_prior.reshape(-1, root_prior.shape[-1])
        with torch.no_grad():
            q, visits, chosen, _ = self.search_roots(
                particles.reshape(-1, *emitters, n, 4),
                weights.reshape(-1, *emitters, n),
                seeker.reshape(-1, 3),
                root_prior,
            )
        index = chosen.reshape(batch_shape)
        action = index if self.config.action_space == "discrete" else self.unit_directions[index]
        tensordict.set("action", action)
        tensordict.set("action_value", torch.where(visits > 0, q, -math.inf).reshape(*batch_shape, -1))
        return tensordict

    def __repr__(self) -> str:
        return (
            f"MCTSPolicy(iterations={self.iterations}, depth={self.depth}, particles={self.n_particles}, "
            f"discount={self.discount}, exploration={self.exploration}, branches={self.branches}, "
            f"rollout={self.rollout!r}, widening={self.widening}, widening_power={self.widening_power}, "
            f"lambdas={self.lambdas}"
            + (f", root='gumbel', considered={self.considered}" if self.root == "gumbel" else "")
            + (", backend='fused'" if self.backend == "fused" else "")
            + (", common_numbers=True" if self.common_numbers else "")
            + (
                f", net={self.net_file!r} sha256={self.net_digest}, net_prior={self.net_prior}, "
                f"net_leaf={self.net_leaf!r}"
                if self.net
                else ""
            )
            + ")"
        )
