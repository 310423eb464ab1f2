"""The reward of eq. 5-10 (docs/model.md, section 5), recomputed independently in numpy from the
particles the env exposes with ``emit_state=True``."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.sim.belief import collision_fraction, entropy_norm, histogram

TERMS = ("entropy", "tracking", "collision")


def _random_rollout(env: RadiolocationEnv, steps: int, seed: int = 0) -> list[TensorDict]:
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    outs = []
    for _ in range(steps):
        if env.config.action_space == "discrete":
            action = torch.randint(0, env.config.n_actions, env.batch_size, generator=gen)
        else:
            action = torch.rand(*env.batch_size, 2, generator=gen) * 2 - 1
        td = env.step(td.set("action", action))
        outs.append(td["next"].clone())
        td = td["next"]
    return outs


def _eq10_numpy(next_td: TensorDict, cfg: EnvConfig) -> dict[str, np.ndarray]:
    """H_n, E_n, C and R from the exposed particles, weights, target and seeker (float64)."""
    particles = next_td["state", "particles"].double().numpy()  # [B, N, 4]
    weights = next_td["state", "weights"].double().numpy()  # [B, N]
    target = next_td["state", "target"].double().numpy()
    seeker = next_td["state", "seeker"].double().numpy()
    size, m = cfg.domain_size_m, cfg.bins
    out = {k: [] for k in (*TERMS, "reward", "error", "near")}
    for b in range(particles.shape[0]):
        w = weights[b] / weights[b].sum()
        hist, _, _ = np.histogram2d(
            particles[b, :, 0], particles[b, :, 1], bins=m, range=[[0, size], [0, size]], weights=w
        )
        p = hist[hist > 0]
        h_n = 1.0 - (-(p * np.log(p)).sum()) / math.log(m * m)  # eq. 5
        mean = (particles[b, :, :2] * w[:, None]).sum(0)
        error = float(np.linalg.norm(mean - target[b, :2]))
        e_n = 1.0 - error / (size * math.sqrt(2.0))  # eq. 6 (privileged: the true target)
        d = np.linalg.norm(particles[b, :, :2] - seeker[b, :2], axis=-1)
        c = 1.0 - (w * (d < cfg.safe_distance_m)).sum()  # eq. 7 (belief-based)
        r = cfg.lambda_entropy * h_n + cfg.lambda_tracking * e_n + cfg.lambda_collision * c  # eq. 10
        for key, val in zip((*TERMS, "reward", "error"), (h_n, e_n, c, r, error)):
            out[key].append(val)
        out["near"].append(bool(np.linalg.norm(target[b, :2] - seeker[b, :2]) < cfg.safe_distance_m))
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.parametrize(
    "cfg_kwargs",
    [
        dict(),
        dict(lambda_entropy=0.5, lambda_tracking=2.0, lambda_collision=-1.0, action_space="continuous"),
        dict(ess_fraction=0.5, inject_fraction=0.05),  # weighted particles
        dict(sensor="front_back", safe_distance_m=60.0),
    ],
    ids=["default", "lambdas_continuous", "weighted", "front_back_big_d"],
)
def test_reward_equals_eq10_recomputed_from_the_exposed_particles(cfg_kwargs):
    cfg = EnvConfig(n_particles=500, seeker_start=[100.0, 100.0, 0.0], **cfg_kwargs)
    env = RadiolocationEnv(cfg, batch_size=[6], seed=3, emit_state=True)
    weighted_seen = False
    for nxt in _random_rollout(env, 12):
        ref = _eq10_numpy(nxt, cfg)
        for k in TERMS:
            np.testing.assert_allclose(nxt["reward_terms", k][:, 0].numpy(), ref[k], atol=2e-5, rtol=0)
        np.testing.assert_allclose(nxt["reward"][:, 0].numpy(), ref["reward"], atol=1e-4, rtol=0)
        np.testing.assert_allclose(nxt["info", "tracking_error"][:, 0].numpy(), ref["error"], atol=1e-3, rtol=1e-5)
        np.testing.assert_allclose(nxt["info", "entropy_norm"][:, 0].numpy(), ref["entropy"], atol=2e-5, rtol=0)
        assert nxt["info", "near_collision"][:, 0].tolist() == ref["near"].tolist()
        weights = nxt["state", "weights"]
        weighted_seen |= bool((weights.max(-1).values - weights.min(-1).values > 1e-6).any())
    assert weighted_seen == (cfg.ess_fraction is not None)


@pytest.mark.parametrize("action_space", ["discrete", "continuous"])
@pytest.mark.parametrize("sensor", ["bearing", "front_back"])
def test_each_reward_term_is_in_0_1_and_the_reward_is_their_weighted_sum(action_space, sensor):
    cfg = EnvConfig(n_particles=300, action_space=action_space, sensor=sensor, lambda_tracking=3.0)
    env = RadiolocationEnv(cfg, batch_size=[8], seed=1)
    for nxt in _random_rollout(env, 20, seed=5):
        terms = [nxt["reward_terms", k] for k in TERMS]
        for t in terms:
            assert bool(((t >= 0) & (t <= 1)).all())
        torch.testing.assert_close(nxt["reward"], terms[0] + 3.0 * terms[1] + terms[2])
        assert bool(((nxt["info", "entropy_norm"] >= 0) & (nxt["info", "entropy_norm"] <= 1)).all())
        assert bool((nxt["info", "tracking_error"] >= 0).all())


def test_uniform_histogram_has_normalised_entropy_0_and_a_single_bin_1():
    m = 50
    uniform = torch.full((1, m, m), 1.0 / (m * m))
    single = torch.zeros(1, m, m)
    single[0, 17, 3] = 1.0
    h = entropy_norm(torch.cat((uniform, single)))
    assert h[0].item() == pytest.approx(0.0, abs=1e-5)
    assert h[1].item() == pytest.approx(1.0, abs=1e-6)
    # two equal bins: H = log 2, H_n = 1 - log 2 / log M
    two = torch.zeros(1, m, m)
    two[0, 0, 0] = two[0, 49, 49] = 0.5
    assert entropy_norm(two).item() == pytest.approx(1 - math.log(2) / math.log(m * m), abs=1e-6)


def test_particle_histograms_of_a_grid_and_of_a_point_give_entropy_0_and_1():
    m, size = 50, 200.0
    centres = (torch.arange(m, dtype=torch.float32) + 0.5) * (size / m)
    grid_n, grid_e = torch.meshgrid(centres, centres, indexing="ij")
    grid = torch.stack((grid_n.reshape(-1), grid_e.reshape(-1), torch.zeros(m * m), torch.zeros(m * m)))[:, None]
    point = torch.zeros_like(grid)
    point[0], point[1] = 123.0, 7.0
    hist = histogram(torch.cat((grid, point), 1), size, m)
    assert hist.shape == (2, m, m)
    # float32 accumulation of 2500 masses of 1/2500: rounding up to ~N * eps = 1.5e-4
    torch.testing.assert_close(hist.sum((1, 2)), torch.ones(2), atol=1.5e-4, rtol=0)
    h = entropy_norm(hist)
    assert h[0].item() == pytest.approx(0.0, abs=1e-5)
    assert h[1].item() == pytest.approx(1.0, abs=1e-5)
    # row = north bin, column = east bin
    assert hist[1, int(123.0 // 4), int(7.0 // 4)].item() == pytest.approx(1.0, abs=1.5e-4)


def test_particles_on_the_far_walls_fall_into_the_last_bin():
    p = torch.tensor([[200.0, 0.0], [200.0, 200.0], [0.0, 0.0], [0.0, 0.0]])[:, None]
    hist = histogram(p, 200.0, 10)
    assert hist[0, 9, 9].item() == pytest.approx(0.5) and hist[0, 0, 9].item() == pytest.approx(0.5)


def test_collision_fraction_counts_the_belief_mass_within_d():
    seeker = torch.tensor([[100.0, 100.0, 0.0]])
    offsets = torch.tensor([0.0, 10.0, 14.9, 15.1, 30.0])
    p = torch.stack((100.0 + offsets, torch.full((5,), 100.0), torch.zeros(5), torch.zeros(5)))[:, None]
    assert collision_fraction(p, seeker, 15.0).item() == pytest.approx(3 / 5)
    w = torch.tensor([[0.1, 0.1, 0.1, 0.2, 0.5]])
    assert collision_fraction(p, seeker, 15.0, w).item() == pytest.approx(0.3)


def test_collision_term_is_0_when_all_particles_are_on_the_seeker_and_1_when_none_are():
    cfg = EnvConfig(n_particles=100, seeker_start=[100.0, 100.0, 0.0], pos_noise_m=0.0, vel_noise_mps=0.0)
    env = RadiolocationEnv(cfg, batch_size=[2], seed=0, emit_state=True)
    env.reset()
    state = env.sim_state
    state.particles[0, 0], state.particles[1, 0] = 100.0, 100.0  # env 0: every particle on the seeker
    state.particles[0, 1], state.particles[1, 1] = 10.0, 10.0  # env 1: all far away
    state.particles[2:] = 0.0
    null = torch.full((2,), cfg.n_headings)
    nxt = env.step(TensorDict({"action": null}, batch_size=[2]))["next"]
    torch.testing.assert_close(nxt["reward_terms", "collision"][:, 0], torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(nxt["reward_terms", "entropy"][:, 0], torch.tensor([1.0, 1.0]))


@pytest.mark.parametrize("n_particles", [2000, 20000])
@pytest.mark.parametrize("ess_fraction", [None, 0.5], ids=["unweighted", "weighted"])
def test_a_collapsed_belief_stays_inside_its_spec_bounds(n_particles, ess_fraction):
    """All particles in one bin: the belief cell must be <= 1 exactly (the observation spec is
    Bounded(0, 1) and ``is_in`` compares without tolerance), not 1 + float32 rounding."""
    cfg = EnvConfig(n_particles=n_particles, ess_fraction=ess_fraction, pos_noise_m=0.0, vel_noise_mps=0.0)
    env = RadiolocationEnv(cfg, batch_size=[1], seed=0)
    env.reset()
    state = env.sim_state
    state.particles[0], state.particles[1], state.particles[2:] = 50.0, 50.0, 0.0
    nxt = env.step(TensorDict({"action": torch.tensor([cfg.n_headings])}, batch_size=[1]))["next"]
    assert nxt["belief"].max().item() == pytest.approx(1.0, abs=1e-3)
    assert bool(env.observation_spec["belief"].is_in(nxt["belief"])), nxt["belief"].max().item() - 1.0
    assert bool(env.observation_spec.is_in(nxt.select(*env.observation_spec.keys(True, True))))
