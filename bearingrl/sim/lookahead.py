"""One-step look-ahead over the discrete headings: the expected eq. 10 reward of every action
(docs/experiments/2026-12-13-results-planners-on-the-default-world.md,
"How the greedy planner scores an action (and what it does not know)"). The greedy planner
(``policies.greedy.GreedyPolicy``) takes its argmax, the tree planner reads its helpers and the
``greedy_scores`` observation feature (``envs.features.GreedyScores``) its values.

For every env ``b`` and every discrete action ``a`` (``n_headings`` headings and the null
action, 25 by default), the planner estimates the expected eq. 10 reward of the next step,

    R(a) = E[ l1 H_n(b'_a) + l2 E_n(b'_a) + l3 C(b'_a) ],

where ``b'_a`` is the belief after taking ``a`` and filtering the next bearing (the greedy
planner picks the argmax, the first one on ties). Everything is batched as ``[B, A, K, N]`` (envs x actions x
Monte Carlo samples x particles): no copy of the env, no Python loop over actions.

How one decision is made, from the current particles and weights (``("state", ...)`` keys of
``RadiolocationEnv(emit_state=True)``, or the simulator's state):

1. **Predict** the particles one step with the filter's own motion model
   (``sim.filter.predict``, fresh process noise). The prediction does not depend on the action,
   so it is shared by all branches.
2. **Move** a copy of the seeker pose per action (``sim.world.seeker_step``).
3. **Sample K next bearings** per (env, action) from the predicted belief: draw ``K``
   hypothetical targets from the predicted particles (by weight) and measure them with the
   filter's sensor model (``sensor.measure`` with ``filter_sigma_deg``: the planner does not
   know the true noise when the two differ). The same K targets and noise draws are used
   for every action (common random numbers), so actions are compared on the same hypotheses.
4. **Update without resampling**: weight the shared predicted particles by the sensor's
   likelihood (``sensor.log_likelihood``, broadcast over ``[B, A, K]``) and normalise. The
   branch statistics are weighted statistics of the predicted particles; stratified resampling,
   as the env does, would only add noise to them.
5. **Score** each branch:

   - ``H_n``: ``sim.belief.entropy_norm`` of the weighted ``bins x bins`` histogram (binned by
     ``sim.belief.bin_index``);
   - ``C``: one minus the posterior mass within ``d`` of the moved seeker;
   - ``E_n``, the tracking term. In the env it is **privileged** (it uses the true target);
     the planner does not know the target, so it uses the *posterior expected* tracking term
     ``1 - E_{theta ~ b'}|E[b'] - theta| / (L sqrt 2)``: the weighted mean distance of the
     particles from the posterior mean. By the tower rule its average over the sampled bearings
     estimates ``E_{theta, z}[1 - |E[b'_z] - theta| / (L sqrt 2)]`` with ``theta`` drawn from the
     predicted belief -- the Bayesian expectation of the env's term -- with less variance than
     scoring the sampled hypothetical target alone. Nothing the planner computes reads the true
     target.

The lambdas default to the env config's (eq. 10 as the env computes it).
"""

from __future__ import annotations

import math

import torch

from bearingrl.config import LAMBDA_MAX, EnvConfig
from bearingrl.sim import belief as belief_fns
from bearingrl.sim.emitters import flatten_beliefs
from bearingrl.sim.factory import make_simulator
from bearingrl.sim.filter import predict
from bearingrl.sim.sensors import sensor_from_config
from bearingrl.sim.simulator import BACKENDS, FUSED_FALLBACK, fused_unavailable, warn_fused_fallback
from bearingrl.sim.world import discrete_directions, seeker_step


def planner_sensor(cfg: EnvConfig):
    """The planner's sensor model, the filter's: with model mismatch (``filter_sigma_deg`` or
    ``filter_p_correct`` set) it must not know the true noise either."""
    return sensor_from_config(cfg, model=True)


def planner_lambdas(cfg: EnvConfig, lambdas: tuple[float, float, float] | None) -> tuple[float, ...]:
    """``lambdas`` as floats, or the env config's eq. 10 weights when ``None``; ``ValueError``
    unless they are three finite numbers within ``LAMBDA_MAX`` of zero (as the config's)."""
    if lambdas is not None:
        ok = isinstance(lambdas, (tuple, list)) and len(lambdas) == 3
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in lambdas)
        if not ok or not all(math.isfinite(x) and abs(x) <= LAMBDA_MAX for x in lambdas):
            raise ValueError(
                f"planner lambdas (l1, l2, l3) must be three numbers in [-{LAMBDA_MAX:g}, {LAMBDA_MAX:g}], "
                f"got {lambdas!r}"
            )
        return tuple(float(x) for x in lambdas)
    return (cfg.lambda_entropy, cfg.lambda_tracking, cfg.lambda_collision)


def expected_error(predicted: torch.Tensor, post: torch.Tensor) -> torch.Tensor:
    """Posterior expected distance ``E_w |x_i - E_w[x]|`` (m) per branch: shared predicted
    particles ``[4, B, N]``, per-branch weights ``post [B, branches, N]`` -> ``[B, branches]``.

    Positions are centred on the predicted mean first, so float32 keeps centimetres.
    """
    pos = predicted[:2]
    centred = pos - pos.mean(-1, keepdim=True)  # [2, B, N]
    mean = torch.bmm(post, centred.permute(1, 2, 0))  # [B, branches, 2]
    dn = centred[0][:, None, :] - mean[..., 0:1]
    de = centred[1][:, None, :] - mean[..., 1:2]
    dist = dn.square_().addcmul_(de, de).sqrt_()
    return dist.mul_(post).sum(-1)


def near_mass(
    predicted: torch.Tensor, seekers: torch.Tensor, post: torch.Tensor, safe_distance_m: float
) -> torch.Tensor:
    """Posterior mass within ``d`` of each moved seeker: predicted particles ``[4, B, N]``,
    ``seekers [B, S, 3]``, ``post [B*S, K, N]`` (``K`` weightings per seeker) -> ``[B*S, K]``."""
    batch, s, _ = seekers.shape
    dn = predicted[0][:, None, :] - seekers[..., 0:1]  # [B, S, N]
    de = predicted[1][:, None, :] - seekers[..., 1:2]
    inside = belief_fns.inside_distance(dn, de, safe_distance_m)  # float, in place
    return torch.bmm(post, inside.view(batch * s, -1, 1)).squeeze(-1)


MAX_SAMPLES = 10_000  # K: sampled measurements per action (the shipped planners use 1 to 16)


class OneStepLookahead:
    """The expected eq. 10 reward of the next step for every discrete action (the module
    docstring): ``expected_rewards`` for one belief per row, ``joint_rewards`` averaged over the
    emitters of each env.

    Args:
        config: the env's config (world, sensor, filter, reward lambdas, ``n_headings``).
        samples: K, Monte Carlo bearings per (env, action).
        seed: seeds the planner's own generator (the env's noise stream is not touched).
        lambdas: ``(l1, l2, l3)``; default: the config's.
        max_branch_elements: at most this many ``env x action x sample x particle`` elements are
            held at once; larger batches are planned in chunks of envs (bounds memory).
        backend: one of ``bearingrl.sim.BACKENDS``, default (``None``) the world's
            (``config.backend``): ``"eager"`` (the reference);
            ``"compiled"``: the deterministic part of a decision through
            ``torch.compile`` (random numbers are drawn outside it), the same numbers to float
            rounding, 2-4x faster on CPU, but the first decision for every new chunk shape
            compiles (10-30 s); or ``"fused"``: one numba kernel per decision
            (``bearingrl.kernels.planner``; CPU, every shipped sensor), fed the same
            random numbers as the eager path, so the same expected rewards to float rounding.
            Where it cannot run (numba missing, a device other than the CPU, another sensor) it
            warns once and runs ``bearingrl.sim.FUSED_FALLBACK`` (``"compiled"``), as the
            simulator does.
        fused_rng: with ``backend="fused"``: ``"torch"`` (the eager planner's random numbers,
            the same decisions one for one; the default when ``backend`` is given) or
            ``"counter"`` (the default when the backend is the world's ``"fused"``) (the process noise
            drawn inside the kernel by the counter-based RNG of ``bearingrl.kernels.rng``, from one
            key drawn from the generator: faster, the same quantity, but not the eager planner's
            draws).
    """

    def __init__(
        self,
        config: EnvConfig | None = None,
        samples: int = 4,
        seed: int = 0,
        lambdas: tuple[float, float, float] | None = None,
        max_branch_elements: int = 1 << 20,
        device: torch.device | str = "cpu",
        backend: str | None = None,
        fused_rng: str | None = None,
    ):
        super().__init__()  # a planner module's TensorDictModuleBase (``policies.greedy``), else object
        self.config = config if config is not None else EnvConfig()
        if not isinstance(samples, int) or isinstance(samples, bool) or not 1 <= samples <= MAX_SAMPLES:
            raise ValueError(
                f"{type(self).__name__}.samples (K) must be an integer in [1, {MAX_SAMPLES}], got {samples!r}"
            )
        self.samples = samples
        self.device = torch.device(device)
        cfg = self.config
        self.params = make_simulator(cfg).params
        self.sensor = planner_sensor(cfg)
        self.lambdas = planner_lambdas(cfg, lambdas)
        self.unit_directions = discrete_directions(cfg.n_headings).to(self.device)  # [A, 2]
        self.velocities = self.unit_directions * cfg.seeker_speed_mps
        self.max_branch_elements = int(max_branch_elements)
        if fused_rng is None:  # the fast draws where the backend comes from a fused world
            fused_rng = "counter" if backend is None and cfg.backend == "fused" else "torch"
        backend = cfg.backend if backend is None else backend
        if backend not in BACKENDS:
            raise ValueError(f"{type(self).__name__}.backend must be one of {list(BACKENDS)}, got {backend!r}")
        if fused_rng not in ("torch", "counter") or (fused_rng != "torch" and backend != "fused"):
            raise ValueError(
                f"{type(self).__name__}.fused_rng must be 'torch' or 'counter' (with backend='fused'), "
                f"got {fused_rng!r}"
            )
        self.fused_rng = fused_rng
        self.backend = backend
        self._fused = self._make_fused() if backend == "fused" else None
        runs = FUSED_FALLBACK if backend == "fused" and self._fused is None else backend
        self._plan_chunk = (
            torch.compile(self._expected_rewards, dynamic=False) if runs == "compiled" else self._expected_rewards
        )
        self.generator = torch.Generator(device=self.device)
        self.set_seed(seed)

    def _make_fused(self):
        """The fused planner, or ``None`` after a one-time warning where it cannot run."""
        reason = fused_unavailable(self.params, self.sensor, self.device)
        if reason is not None:
            warn_fused_fallback(type(self).__name__, reason, stacklevel=3)
            return None
        import bearingrl.kernels.planner as kernel_planner

        return kernel_planner.FusedPlanner(self.params, self.sensor, self.velocities, self.lambdas, rng=self.fused_rng)

    @property
    def n_actions(self) -> int:
        return self.velocities.shape[0]

    def set_seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))
        if self._fused is not None:
            self._fused.reset_keys()

    # ------------------------------------------------------------------ planning

    def expected_rewards(self, particles: torch.Tensor, weights: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
        """Monte Carlo estimate of the next step's expected eq. 10 reward per action.

        ``particles [B, N, 4]``, ``weights [B, N]`` (sum to one), ``seeker [B, 3]`` -> ``[B, A]``.
        All random numbers are drawn for the whole batch first, so the result does not depend
        on how the batch is chunked (``max_branch_elements``).
        """
        gen, device = self.generator, weights.device
        batch, n = weights.shape
        k = self.samples
        if self._fused is not None:  # the same draws, into preallocated buffers
            return self._fused.expected_rewards(particles, weights, seeker, gen, k)
        uniform = bool((weights == weights[:, :1]).all())  # the default: resampled every step
        process_noise = torch.randn((4, batch, n), generator=gen, device=device)
        if uniform:
            ancestors = torch.randint(n, (batch, k), generator=gen, device=device)
        else:
            ancestors = torch.multinomial(weights, k, replacement=True, generator=gen)
        obs_noise = self.sensor.draw_noise((batch, 1, k), gen, device)
        chunk = max(1, self.max_branch_elements // (self.n_actions * k * n))
        parts = [
            self._plan_chunk(
                particles[i : i + chunk].permute(2, 0, 1).contiguous(),
                None if uniform else weights[i : i + chunk],
                seeker[i : i + chunk],
                process_noise[:, i : i + chunk],
                ancestors[i : i + chunk],
                obs_noise[i : i + chunk],
            )
            for i in range(0, batch, chunk)
        ]
        return parts[0] if len(parts) == 1 else torch.cat(parts)

    def _expected_rewards(self, prior, weights, seeker, process_noise, ancestors, obs_noise) -> torch.Tensor:
        """One chunk: ``prior [4, B, N]``, ``weights [B, N]`` or None (uniform), ``seeker [B, 3]``,
        and the chunk's random draws. Returns ``[B, A]``."""
        p = self.params
        _, batch, n = prior.shape
        a, k = self.n_actions, self.samples
        size = p.domain_size_m

        # 1. Predict: [4, B, N], shared by every action.
        predicted = predict(prior, process_noise, p.filter)

        # 2. One moved seeker per action: [B, A, 3].
        seekers = seeker_step(
            seeker.repeat_interleave(a, dim=0), self.velocities.repeat(batch, 1), p.dt_s, size, p.max_turn_rad
        ).view(batch, a, 3)

        # 3. K hypothetical targets from the predicted belief and their bearings: z [B, A, K].
        targets = torch.gather(predicted, 2, ancestors[None].expand(4, batch, k)).permute(1, 2, 0)  # [B, K, 4]
        branch_seekers = seekers[:, :, None, :].expand(batch, a, k, 3)
        z = self.sensor.measure(branch_seekers, targets[:, None], obs_noise)

        # 4. Posterior weights per branch, no resampling: [B, A*K, N].
        loglik = self.sensor.log_likelihood(z, branch_seekers, predicted[:, :, None, None, :])
        if weights is not None:
            loglik = loglik + weights.clamp_min(1e-38).log()[:, None, None, :]
        post = belief_fns.normalised_weights(loglik).view(batch, a * k, n)

        # 5. Branch statistics, each [B, A, K].
        entropy = belief_fns.entropy_norm(self._branch_histograms(predicted, post)).view(batch, a, k)
        tracking = 1.0 - expected_error(predicted, post).view(batch, a, k) / (size * math.sqrt(2.0))
        near = near_mass(predicted, seekers, post.view(batch * a, k, n), p.safe_distance_m).view(batch, a, k)

        l1, l2, l3 = self.lambdas
        reward = l1 * entropy + l2 * tracking.clamp_(0.0, 1.0) + l3 * (1.0 - near)
        return reward.mean(-1)

    def _branch_histograms(self, predicted: torch.Tensor, post: torch.Tensor) -> torch.Tensor:
        """Weighted ``bins x bins`` histograms ``[B * branches, bins, bins]`` of the shared
        predicted particles ``[4, B, N]`` under per-branch weights ``post [B, branches, N]``.

        Binned by ``sim.belief.bin_index`` like ``sim.belief.histogram`` (tested equal); the
        bin of each particle is computed once, not once per branch.
        """
        batch, branches, n = post.shape
        bins = self.params.bins
        row, col = belief_fns.bin_index(predicted, self.params.domain_size_m, bins)
        cell = row.mul_(bins).add_(col)[:, None, :].expand(batch, branches, n)
        hist = torch.zeros(batch, branches, bins * bins, dtype=post.dtype, device=post.device)
        return hist.scatter_add_(2, cell, post).view(batch * branches, bins, bins)

    # ------------------------------------------------------------------ several emitters

    def joint_rewards(self, particles: torch.Tensor, weights: torch.Tensor, seeker: torch.Tensor) -> torch.Tensor:
        """With ``K = config.n_emitters`` emitters, the expected reward of every action averaged
        over the emitters (the env's reward, ``sim.emitters``): ``particles [B, K, N, 4]``,
        ``weights [B, K, N]``, ``seeker [B, 3]`` -> ``[B, A]``. The emitters' filters are
        independent given the seeker's move, so the expectation of the mean is the mean of each
        emitter's one-step expectation."""
        k = self.config.n_emitters
        with torch.no_grad():  # expected_rewards runs the fused kernel where there is one
            per_row = self.expected_rewards(*flatten_beliefs(particles, weights, seeker, k))
        return per_row.view(-1, k, per_row.shape[-1]).mean(1)


__all__ = ["MAX_SAMPLES", "OneStepLookahead", "expected_error", "near_mass", "planner_lambdas", "planner_sensor"]
