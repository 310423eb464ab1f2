"""The fused greedy planner (``GreedyPolicy(backend="fused")``): the eager planner's numbers,
its decisions, its interface, and the fallback without numba.

Tolerance: expected rewards agree to ``ATOL = 1e-5`` absolute (a reward is
``l1 H_n + l2 E_n + l3 (1 - C)``, of order 1). Both paths work in float32 from the same
random numbers; they differ only by the order of the float32 sums over N particles
(relative rounding ~1e-7 per term, ~1e-6 accumulated at N = 2000), by the polynomial
``atan2``/``exp``/``log`` of ``bearingrl.kernels.fastmath`` (a few float32 ulps) and by weights below
``e^-40`` of the largest being set to 0 (a relative change below 1e-17). Measured: at most
about 1e-6, so ``ATOL`` leaves a 10x margin and still catches any modelling difference
(a wrong bin, a dropped particle or a wrong seeker move changes a reward by far more).
"""

from __future__ import annotations

import sys
import warnings

import pytest
import torch
from torchrl.collectors import Collector

from bearingrl import EnvConfig
from bearingrl.envs import RadiolocationEnv
from bearingrl.policies import GreedyPolicy, make_planner
from bearingrl.sim import FUSED_FALLBACK

pytest.importorskip("numba")

ATOL = 1e-5
SMALL = EnvConfig(n_particles=300, bins=20, obs_bins=10, horizon=8)


def _situation(cfg: EnvConfig, batch: int, seed: int, steps: int = 4):
    """The greedy's inputs ``(particles, weights, seeker)`` a few random steps into an episode."""
    env = RadiolocationEnv(cfg, batch_size=[batch], seed=seed, emit_state=True)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(steps):
        td = env.step(td.set("action", torch.randint(0, cfg.n_actions, (batch,), generator=gen)))["next"]
    return td["state", "particles"], td["state", "weights"], td["state", "seeker"]


def _both(cfg, args, samples=2, seed=0, **kw):
    eager = GreedyPolicy(cfg, samples=samples, seed=seed, **kw).expected_rewards(*args)
    fused_policy = GreedyPolicy(cfg, samples=samples, seed=seed, backend="fused", **kw)
    assert fused_policy._fused is not None
    return eager, fused_policy.expected_rewards(*args)


VARIANTS = {
    "default": {},
    "front_back": {"sensor": "front_back"},
    "max-turn": {"max_turn_deg": 30.0},
    "model-mismatch": {"filter_sigma_deg": 8.0},
    "bins-50": {"bins": 50, "obs_bins": 25},
    "dir_omni": {"sensor": "dir_omni"},
    "rss": {"sensor": "rss", "sensor_params": {"filter_shadowing_db": 6.0}},
}


@pytest.mark.parametrize("changes", VARIANTS.values(), ids=VARIANTS.keys())
def test_fused_expected_rewards_equal_the_eager_ones(changes):
    changes = dict(changes)  # the parameter dicts are shared with the counter-RNG test
    cfg = EnvConfig(n_particles=300, bins=changes.pop("bins", 20), obs_bins=changes.pop("obs_bins", 10), **changes)
    for seed, samples in ((0, 1), (1, 3)):
        eager, fused = _both(cfg, _situation(cfg, 3, seed), samples=samples, seed=seed + 10)
        assert fused.shape == eager.shape == (3, cfg.n_actions) and fused.dtype == torch.float32
        assert torch.allclose(eager, fused, atol=ATOL, rtol=0.0), float((eager - fused).abs().max())


def test_fused_uses_the_weights_of_weighted_particles():
    cfg = EnvConfig(n_particles=300, bins=20, obs_bins=10, ess_fraction=0.5)
    particles, _, seeker = _situation(cfg, 2, seed=3)
    weights = torch.rand(2, 300, generator=torch.Generator().manual_seed(0)) ** 4
    weights[1, :50] = 0.0  # zero weights: the eager path's clamp before the log
    weights = weights / weights.sum(-1, keepdim=True)
    eager, fused = _both(cfg, (particles, weights, seeker), samples=3)
    assert torch.allclose(eager, fused, atol=ATOL, rtol=0.0)
    uniform = torch.full_like(weights, 1.0 / 300)
    assert not torch.allclose(fused, _both(cfg, (particles, uniform, seeker), samples=3)[1], atol=1e-3)


def test_fused_lambdas_and_chunking_match_eager():
    args = _situation(SMALL, 3, seed=2)
    eager, fused = _both(SMALL, args, samples=2, lambdas=(0.3, 1.0, 2.0), max_branch_elements=1)
    assert torch.allclose(eager, fused, atol=ATOL, rtol=0.0)


def test_fused_and_eager_choose_the_same_actions_on_seeded_situations():
    """48 situations (6 seeds x 8 envs, default bins, N = 1000, K = 1 and 4): the same argmax,
    except where the eager top two are closer than ``2 ATOL`` (each score may be off by ``ATOL``,
    so the order of such a pair is not defined by the tolerance). Measured: 5 of the 96 are that
    close (gaps 2e-6 to 2e-5) and even those agree."""
    cfg = EnvConfig(n_particles=1000)
    compared = ties = 0
    for seed in range(6):
        args = _situation(cfg, 8, seed, steps=3 + seed)
        for samples in (1, 4):
            eager, fused = _both(cfg, args, samples=samples, seed=seed)
            top2 = eager.topk(2, dim=-1).values
            tie = (top2[:, 0] - top2[:, 1]) < 2 * ATOL
            same = eager.argmax(-1) == fused.argmax(-1)
            assert bool((same | tie).all()), (seed, samples, eager.argmax(-1), fused.argmax(-1))
            compared += int((~tie).sum())
            ties += int(tie.sum())
    assert compared >= 80 and ties <= 16


def test_fused_policy_runs_under_a_collector_and_writes_the_eager_actions():
    env = RadiolocationEnv(SMALL, batch_size=[2], seed=0, emit_state=True)
    policy = make_planner("greedy", SMALL, seed=0, samples=2, backend="fused")
    frames = 2 * SMALL.horizon
    collector = Collector(
        env, policy, frames_per_batch=frames, total_frames=frames, auto_register_policy_transforms=False
    )
    for batch in collector:
        actions = batch["action"]
        assert actions.shape == (2, SMALL.horizon) and actions.dtype == torch.int64
        assert int(actions.min()) >= 0 and int(actions.max()) <= SMALL.n_headings
    collector.shutdown()
    # Step for step, the same decisions as the eager planner on the same episode.
    envs = [RadiolocationEnv(SMALL, batch_size=[2], seed=4, emit_state=True) for _ in range(2)]
    planners = [GreedyPolicy(SMALL, samples=2, seed=1), GreedyPolicy(SMALL, samples=2, seed=1, backend="fused")]
    tds = [e.reset() for e in envs]
    for _ in range(SMALL.horizon):
        tds = [p(td) for p, td in zip(planners, tds)]
        assert torch.equal(tds[0]["action"], tds[1]["action"])
        tds = [e.step(td)["next"] for e, td in zip(envs, tds)]


def test_fused_policy_in_the_evaluator_and_a_continuous_env():
    from bearingrl.evaluation.evaluator import evaluate

    cfg = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=6)
    eager = evaluate("greedy:K=1", cfg, episodes=2, seed=5, chunk_size=2)
    fused = evaluate("greedy:K=1:backend=fused", cfg, episodes=2, seed=5, chunk_size=2)
    assert "fused" in fused.description
    for name in eager.per_episode:
        a, b = torch.as_tensor(eager.per_episode[name]), torch.as_tensor(fused.per_episode[name])
        assert torch.allclose(a, b, equal_nan=True), name
    cont = EnvConfig(n_particles=200, bins=20, obs_bins=10, action_space="continuous")
    env = RadiolocationEnv(cont, batch_size=[2], seed=0, emit_state=True)
    td = GreedyPolicy(cont, samples=1, backend="fused")(env.reset())
    assert td["action"].shape == (2, 2)
    env.step(td)


def test_backend_is_the_one_switch_and_is_checked():
    assert GreedyPolicy(SMALL).backend == "eager"
    compiled = GreedyPolicy(SMALL, backend="compiled")  # torch.compile is lazy: nothing compiles here
    assert compiled.backend == "compiled" and "compiled" in repr(compiled)
    assert "fused" in repr(GreedyPolicy(SMALL, backend="fused"))
    with pytest.raises(ValueError, match="backend"):
        GreedyPolicy(SMALL, backend="numba")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['compile'\].*'backend'"):
        make_planner("greedy", SMALL, compile=True)  # no second flag for backend="compiled"
    with pytest.raises(ValueError, match="fused_rng"):
        GreedyPolicy(SMALL, fused_rng="counter")  # the counter RNG is the fused kernel's


def test_fused_falls_back_like_the_simulator_with_one_warning_without_numba(monkeypatch):
    """Without numba the planner runs ``FUSED_FALLBACK`` (``"compiled"``), as ``Simulator`` does.
    ``torch.compile`` is replaced by a recorder here (a real compile takes 10-30 s; the compiled
    planner's numbers are tested in ``tests/test_policies.py``)."""
    compiled = []
    monkeypatch.setattr(torch, "compile", lambda fn, **kwargs: compiled.append(fn) or fn)
    for name in [m for m in sys.modules if m.startswith("bearingrl.kernels.")]:
        monkeypatch.delitem(sys.modules, name)  # imported afresh, as on an install without numba
    monkeypatch.setitem(sys.modules, "numba", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        policy = GreedyPolicy(SMALL, samples=2, seed=0, backend="fused")
        args = _situation(SMALL, 2, seed=0)
        rewards = policy.expected_rewards(*args)
        policy.expected_rewards(*args)
    falls_back = [w for w in caught if issubclass(w.category, RuntimeWarning) and "falls back" in str(w.message)]
    assert len(falls_back) == 1
    assert str(falls_back[0].message).startswith(
        f"GreedyPolicy(backend='fused') falls back to {FUSED_FALLBACK!r}: numba is not importable"
    )
    assert FUSED_FALLBACK == "compiled" and compiled == [policy._expected_rewards]
    assert policy._fused is None and "fused->compiled" in repr(policy)
    assert torch.equal(rewards, GreedyPolicy(SMALL, samples=2, seed=0).expected_rewards(*args))


# ---------------------------------------------------------------- rng="counter" (issue 5)


def _counter_vs_eager(cfg, args, samples, seed=0):
    """The counter-RNG fused rewards of one decision and the eager ``_expected_rewards`` fed the
    random numbers it drew (``FusedPlanner.counter_draws`` of its key)."""
    particles, weights, seeker = args
    fused = GreedyPolicy(cfg, samples=samples, seed=seed, backend="fused", fused_rng="counter")
    got = fused.expected_rewards(particles, weights, seeker)
    w, noise, anc, obs = fused._fused.counter_draws(fused._fused.last_key, weights, samples)
    eager = GreedyPolicy(cfg, samples=samples, seed=seed)
    with torch.no_grad():
        want = eager._expected_rewards(particles.permute(2, 0, 1).contiguous(), w, seeker, noise, anc, obs)
    return want, got, (w, noise, anc, obs)


@pytest.mark.parametrize("changes", VARIANTS.values(), ids=VARIANTS.keys())
def test_counter_rng_rewards_equal_the_eager_ones_fed_the_same_draws(changes):
    changes = dict(changes)
    cfg = EnvConfig(n_particles=300, bins=changes.pop("bins", 20), obs_bins=changes.pop("obs_bins", 10), **changes)
    for seed, samples in ((0, 1), (1, 3)):
        want, got, _ = _counter_vs_eager(cfg, _situation(cfg, 3, seed), samples, seed=seed + 10)
        assert got.shape == want.shape == (3, cfg.n_actions)
        assert torch.allclose(want, got, atol=ATOL, rtol=0.0), float((want - got).abs().max())


def test_counter_rng_with_weighted_particles_and_at_n_2000():
    cfg = EnvConfig(n_particles=300, bins=20, obs_bins=10, ess_fraction=0.5)
    particles, _, seeker = _situation(cfg, 2, seed=3)
    weights = torch.rand(2, 300, generator=torch.Generator().manual_seed(0)) ** 4
    weights[1, :50] = 0.0
    weights = weights / weights.sum(-1, keepdim=True)
    want, got, (w, _, anc, _) = _counter_vs_eager(cfg, (particles, weights, seeker), samples=8)
    assert w is weights and int(anc[1].min()) >= 50  # by weight: never a zero-weight particle
    assert torch.allclose(want, got, atol=ATOL, rtol=0.0)
    big = EnvConfig(n_particles=2000)
    want, got, _ = _counter_vs_eager(big, _situation(big, 2, seed=1), samples=1)
    assert torch.allclose(want, got, atol=ATOL, rtol=0.0), float((want - got).abs().max())


def test_counter_rng_draws_have_the_right_distributions():
    policy = GreedyPolicy(SMALL, samples=1, backend="fused", fused_rng="counter")
    weights = torch.zeros(1, 300)
    weights[0, :3] = torch.tensor([0.5, 0.3, 0.2])
    uniform = torch.full((1, 300), 1.0 / 300)
    picks, obs, noise, uni = [], [], [], []
    for key in range(400):
        _, z, a, o = policy._fused.counter_draws(key, weights, 8)
        picks.append(a.flatten())
        obs.append(o.flatten())
        noise.append(z.flatten())
        uni.append(policy._fused.counter_draws(key, uniform, 8)[2].flatten())
    freq = torch.bincount(torch.cat(picks), minlength=300).float() / 3200
    assert torch.allclose(freq[:3], torch.tensor([0.5, 0.3, 0.2]), atol=0.03) and float(freq[3:].sum()) == 0.0
    uni = torch.cat(uni)
    assert int(uni.min()) >= 0 and int(uni.max()) < 300 and uni.unique().numel() > 280
    for x in (torch.cat(obs), torch.cat(noise)):
        assert abs(float(x.mean())) < 0.06 and abs(float(x.std()) - 1.0) < 0.05


def test_counter_rng_is_seeded_reseedable_and_differs_from_the_torch_stream():
    cfg = EnvConfig(n_particles=300, bins=20, obs_bins=10)
    args = _situation(cfg, 2, seed=0)
    a = GreedyPolicy(cfg, samples=2, seed=3, backend="fused", fused_rng="counter")
    b = GreedyPolicy(cfg, samples=2, seed=3, backend="fused", fused_rng="counter")
    first = [a.expected_rewards(*args) for _ in range(70)]  # more than one block of 64 keys
    assert all(torch.equal(x, b.expected_rewards(*args)) for x in first)
    a.set_seed(3)
    assert torch.equal(first[0], a.expected_rewards(*args))
    torch_rng = GreedyPolicy(cfg, samples=2, seed=3, backend="fused").expected_rewards(*args)
    assert not torch.equal(first[0], torch_rng)
    with pytest.raises(ValueError, match="fused_rng"):
        GreedyPolicy(cfg, fused_rng="counter")
    with pytest.raises(ValueError, match="fused_rng"):
        GreedyPolicy(cfg, backend="fused", fused_rng="philox")


def test_fused_sees_in_place_changes_of_the_same_tensordict():
    """The fused planner caches the numpy views of the tensors it is given; planning again on
    the same TensorDict after an in-place change must see the change."""
    env = RadiolocationEnv(SMALL, batch_size=[2], seed=0, emit_state=True)
    td = env.reset()
    eager, fused = GreedyPolicy(SMALL, samples=2, seed=1), GreedyPolicy(SMALL, samples=2, seed=1, backend="fused")
    for shift in (0.0, 30.0, -45.0):
        td["state", "particles"][..., 0].add_(shift).clamp_(0.0, SMALL.domain_size_m)
        td["state", "seeker"][..., 1].add_(shift).clamp_(0.0, SMALL.domain_size_m)
        args = td["state", "particles"], td["state", "weights"], td["state", "seeker"]
        assert torch.allclose(eager.expected_rewards(*args), fused.expected_rewards(*args), atol=ATOL, rtol=0.0)


@pytest.mark.parametrize("rng", ["torch", "counter"])
def test_fused_decision_is_the_first_argmax_of_its_rewards(rng):
    """The kernel writes the argmax itself; it must be torch's (first index on ties), on the
    situations of many steps, for both random-number modes (two planners with the same seed)."""
    env = RadiolocationEnv(SMALL, batch_size=[4], seed=2, emit_state=True)
    deciding = GreedyPolicy(SMALL, samples=2, seed=5, backend="fused", fused_rng=rng)
    scoring = GreedyPolicy(SMALL, samples=2, seed=5, backend="fused", fused_rng=rng)
    td = env.reset()
    for _ in range(SMALL.horizon):
        rewards = scoring.expected_rewards(td["state", "particles"], td["state", "weights"], td["state", "seeker"])
        td = deciding(td)
        assert torch.equal(td["action"], rewards.argmax(-1))
        td = env.step(td)["next"]
