"""The safety shield: what it lets through, what it replaces, and the action mask."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs import ActionMask, Compose, TransformedEnv

from bearingrl import EnvConfig
from bearingrl._compat import Composite
from bearingrl.envs import RadiolocationEnv, SafetyShield, discrete_directions

CFG = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=10)
CONT = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=10, action_space="continuous")
NULL = CFG.n_headings


def brute_mass(particles, weights, seeker, velocity, cfg=CFG):
    """Predicted mass within d of the moved seeker, one env, written out with numpy (no walls:
    the hand-built beliefs stay inside the domain; no turn limit)."""
    p = np.asarray(particles, dtype=np.float64)
    pos = p[:, :2] + p[:, 2:] * cfg.dt_s
    moved = np.asarray(seeker[:2], dtype=np.float64) + np.asarray(velocity, dtype=np.float64) * cfg.dt_s
    inside = np.hypot(pos[:, 0] - moved[0], pos[:, 1] - moved[1]) < cfg.safe_distance_m
    return float((np.asarray(weights, dtype=np.float64) * inside).sum())


def _velocity(action, cfg):
    if cfg.action_space == "discrete":
        return (discrete_directions(cfg.n_headings)[int(action)] * cfg.seeker_speed_mps).numpy()
    a = np.asarray(action, dtype=np.float64)
    return cfg.seeker_speed_mps * a / max(1.0, float(np.hypot(*a)))


def _cluster(centre, n=100, spread=2.0, seed=0):
    gen = torch.Generator().manual_seed(seed)
    pos = torch.tensor(centre) + spread * torch.randn(n, 2, generator=gen)
    return torch.cat((pos, torch.zeros(n, 2)), -1)


def _flat(particles, seeker, weights=None):
    n = particles.shape[0]
    w = torch.full((1, n), 1.0 / n) if weights is None else weights[None]
    return particles[None].float(), w.float(), torch.tensor([seeker], dtype=torch.float32)


def test_an_action_into_the_belief_is_replaced_by_the_safe_heading_closest_to_it():
    particles = _cluster((118.0, 100.0))  # 18 m north of the seeker
    p, w, s = _flat(particles, (100.0, 100.0, 0.0))
    shield = SafetyShield(CFG, threshold=0.05)
    out, replaced = shield.shield(p, w, s, torch.tensor([0]))  # north, into the cluster
    masses = [brute_mass(particles, w[0], s[0], _velocity(a, CFG)) for a in range(CFG.n_actions)]
    assert masses[0] > 0.05 and bool(replaced[0])
    chosen = int(out[0])
    assert masses[chosen] <= 0.05
    gaps = [abs(math.remainder(a * 2 * math.pi / CFG.n_headings, 2 * math.pi)) for a in range(CFG.n_headings)]
    safe_gaps = [g for a, g in enumerate(gaps) if masses[a] <= 0.05]
    assert chosen < NULL and math.isclose(gaps[chosen], min(safe_gaps), abs_tol=1e-6)


def test_a_safe_action_passes_unchanged_and_scores_pick_the_best_safe_action():
    particles = _cluster((118.0, 100.0))
    p, w, s = _flat(particles, (100.0, 100.0, 0.0))
    shield = SafetyShield(CFG, threshold=0.05)
    out, replaced = shield.shield(p, w, s, torch.tensor([12]))  # south, away
    assert int(out[0]) == 12 and not bool(replaced[0])
    scores = torch.zeros(1, CFG.n_actions)
    scores[0, 0] = 10.0  # the unsafe favourite
    scores[0, 7] = 5.0  # the best safe one
    out, _ = shield.shield(p, w, s, torch.tensor([0]), scores)
    assert int(out[0]) == 7
    unvisited = torch.full((1, CFG.n_actions), -math.inf)
    unvisited[0, 0] = 10.0  # only the unsafe action has a finite score: fall back to the heading rule
    assert int(shield.shield(p, w, s, torch.tensor([0]), unvisited)[0][0]) == int(
        shield.shield(p, w, s, torch.tensor([0]))[0][0]
    )


def test_when_nothing_is_safe_it_stays_put_or_moves_away_from_the_belief_mean():
    gen = torch.Generator().manual_seed(0)
    disc = 100.0 + (torch.rand(400, 2, generator=gen) - 0.5) * 40.0  # a 40 m square around the seeker
    particles = torch.cat((disc, torch.zeros(400, 2)), -1)
    particles[:50, :2] += torch.tensor([8.0, 0.0])  # the mean lies north of the seeker
    p, w, s = _flat(particles, (100.0, 100.0, 0.0))
    shield = SafetyShield(CFG, threshold=0.0)
    masses = [brute_mass(particles, w[0], s[0], _velocity(a, CFG)) for a in range(CFG.n_actions)]
    assert min(masses) > 0.0
    out, replaced = shield.shield(p, w, s, torch.tensor([0]))
    south = CFG.n_headings // 2  # straight away from a mean due north
    assert bool(replaced[0]) and int(out[0]) in (NULL, south)
    assert masses[int(out[0])] == min(masses[NULL], masses[south])
    mask = shield.safe_mask(p, w, s)
    assert int(mask.sum()) == 1 and bool(mask[0, int(out[0])])


def test_continuous_actions_are_replaced_by_a_safe_unit_heading_closest_in_direction():
    particles = _cluster((100.0, 121.0), spread=1.0)  # 21 m east
    p, w, s = _flat(particles, (100.0, 100.0, 0.0))
    shield = SafetyShield(CONT, threshold=0.05)
    action = torch.tensor([[0.1, 0.9]])  # mostly east
    out, replaced = shield.shield(p, w, s, action)
    assert bool(replaced[0]) and brute_mass(particles, w[0], s[0], _velocity(action[0], CONT)) > 0.05
    assert brute_mass(particles, w[0], s[0], _velocity(out[0], CONT)) <= 0.05
    assert math.isclose(float(out[0].norm()), 1.0, rel_tol=1e-5)
    slow = torch.tensor([[-0.3, 0.0]])  # safe: passes unchanged
    assert torch.equal(shield.shield(p, w, s, slow)[0], slow)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 60),
    spread=st.floats(1.0, 40.0),
    threshold=st.sampled_from([0.0, 0.01, 0.05, 0.2, 0.5]),
    continuous=st.booleans(),
)
def test_fuzz_it_never_lets_through_an_action_above_the_threshold_when_a_safe_one_exists(
    seed, n, spread, threshold, continuous
):
    cfg = CONT if continuous else CFG
    rng = np.random.default_rng(seed)
    seeker = (float(rng.uniform(60, 140)), float(rng.uniform(60, 140)), float(rng.uniform(0, 2 * math.pi)))
    pos = np.clip(np.array(seeker[:2]) + rng.normal(0, spread, (n, 2)) + rng.normal(0, 10, 2), 10, 190)
    vel = rng.normal(0, 1.0, (n, 2))
    particles = torch.tensor(np.concatenate((pos, vel), -1), dtype=torch.float32)
    weights = torch.tensor(rng.dirichlet(np.ones(n)), dtype=torch.float32)
    if continuous:
        action = torch.tensor(rng.uniform(-1.5, 1.5, (1, 2)), dtype=torch.float32)
    else:
        action = torch.tensor([int(rng.integers(cfg.n_actions))])
    p, w, s = _flat(particles, seeker, weights)
    out, replaced = SafetyShield(cfg, threshold=threshold).shield(p, w, s, action)
    own = brute_mass(particles, weights, seeker, _velocity(action[0], cfg), cfg)
    got = brute_mass(particles, weights, seeker, _velocity(out[0], cfg), cfg)
    candidates = [brute_mass(particles, weights, seeker, _velocity(a, CFG), cfg) for a in range(CFG.n_actions)]
    tol = 1e-5  # float32 sums of the weights against float64
    if own <= threshold - tol:
        assert not bool(replaced[0]) and torch.equal(out, action.reshape(out.shape))
    if min(candidates) <= threshold - tol:
        assert got <= threshold + tol


def test_under_an_env_every_executed_action_is_safe_and_the_mask_drives_action_mask():
    base = RadiolocationEnv(CFG, batch_size=[4], seed=0, emit_state=True)
    shield = SafetyShield(CFG, threshold=0.0, mask_key="action_mask")
    env = TransformedEnv(base, Compose(shield, ActionMask()))
    td = env.reset()
    assert td["action_mask"].shape == (4, CFG.n_actions) and td["action_mask"].dtype == torch.bool
    for _ in range(6):
        td = env.rand_action(td)
        assert bool(td["action_mask"].gather(-1, td["action"][:, None]).all())
        state = base.sim_state
        particles, seeker = state.particles.permute(1, 2, 0).clone(), state.seeker.clone()
        chosen = shield.shield(
            particles, torch.full((4, CFG.n_particles), 1.0 / CFG.n_particles), seeker, td["action"]
        )[0]
        assert torch.equal(chosen, td["action"])  # random actions under the mask need no replacing
        td = env.step(td)["next"]
    assert shield.decisions == 24


def test_it_reads_no_true_target_and_bad_input_is_refused():
    particles = _cluster((118.0, 100.0))
    p, w, s = _flat(particles, (100.0, 100.0, 0.0))
    td = TensorDict({"state": {"particles": p, "weights": w, "seeker": s}, "action": torch.tensor([0])}, [1])
    out = SafetyShield(CFG).inv(td)  # no ("state", "target") in the TensorDict
    assert int(out["action"][0]) != 0
    with pytest.raises(ValueError, match="SafetyShield.threshold"):
        SafetyShield(CFG, threshold=1.0)
    with pytest.raises(ValueError, match=r"SafetyShield.distance_m must be null or in \(0, domain_size_m=200\)"):
        SafetyShield(CFG, distance_m=-1.0)
    with pytest.warns(DeprecationWarning, match="now distance_m"):
        old_name = SafetyShield(CFG, safe_distance_m=20.0)
    assert old_name.config.safe_distance_m == SafetyShield(CFG, distance_m=20.0).config.safe_distance_m == 20.0
    with pytest.raises(ValueError, match="not both"):
        SafetyShield(CFG, distance_m=20.0, safe_distance_m=20.0)
    # a continuous env's mask is its candidate headings (24 and the null action), for safe_projection
    spec = SafetyShield(CONT, mask_key="action_mask").transform_observation_spec(Composite(shape=(3,)))
    assert tuple(spec["action_mask"].shape) == (3, CONT.n_headings + 1)
    with pytest.raises(KeyError, match="emit_state"):
        SafetyShield(CFG).inv(TensorDict({"action": torch.tensor([0])}, [1]))


def test_the_collision_mass_is_the_same_floats_as_the_definition_on_random_beliefs():
    """``predicted_collision_mass`` computes the squared distances per coordinate (no [B, C, N, 2]
    temporary); the floats equal the direct formula's (differences over a size-2 axis, squared
    and summed) exactly, so shielded runs and their tables do not move."""
    from bearingrl.envs.shield import predicted_collision_mass
    from bearingrl.sim.world import reflect_in_domain, seeker_step

    cfg = EnvConfig()
    gen = torch.Generator().manual_seed(5)
    for batch in (1, 7):
        particles = torch.rand(batch, 2000, 4, generator=gen) * torch.tensor([200.0, 200.0, 4.0, 4.0])
        particles[..., 2:] -= 2.0
        weights = torch.rand(batch, 2000, generator=gen)
        weights = weights / weights.sum(-1, keepdim=True)
        seeker = torch.cat([torch.rand(batch, 2, generator=gen) * 200.0, torch.rand(batch, 1, generator=gen)], -1)
        velocities = torch.randn(batch, 25, 2, generator=gen) * 5.0
        pos, _ = reflect_in_domain(particles[..., :2] + particles[..., 2:] * cfg.dt_s, particles[..., 2:], 200.0)
        moved = seeker_step(seeker.repeat_interleave(25, 0), velocities.reshape(-1, 2), cfg.dt_s, 200.0, None)
        d2 = (pos[:, None] - moved.view(batch, 25, 3)[:, :, None, :2]).square().sum(-1)
        expected = (d2 < cfg.safe_distance_m**2).float().mul(weights[:, None]).sum(-1)
        got = predicted_collision_mass(particles, weights, seeker, velocities, cfg)
        assert bool((expected > 0).any())  # some candidates do have mass nearby
        assert torch.equal(got, expected)


def test_the_projection_onto_the_recorded_safe_headings_is_the_shields_replacement_for_full_speed_headings():
    from bearingrl.envs.radiolocation import discrete_directions
    from bearingrl.envs.shield import safe_projection

    gen = torch.Generator().manual_seed(3)
    shield = SafetyShield(CONT, threshold=0.05)
    units = discrete_directions(CONT.n_headings)
    replaced_any = 0
    for _ in range(6):
        # a cluster 20-30 m north: the headings towards it are unsafe, the others safe
        particles = _cluster((120.0 + 10.0 * torch.rand(1, generator=gen).item(), 100.0))
        p, w, s = _flat(particles, (100.0, 100.0, 0.0))
        p, w, s = p.expand(CONT.n_headings, -1, -1), w.expand(CONT.n_headings, -1), s.expand(CONT.n_headings, -1)
        action = units[: CONT.n_headings]  # every heading at full speed: the mask's own verdict
        mask = shield.safe_mask(p, w, s)
        assert bool(mask[:, : CONT.n_headings].any(-1).all())  # a safe heading exists (no fallback)
        expected, replaced = shield.shield(p, w, s, action)
        got = safe_projection(action, mask)
        torch.testing.assert_close(got, expected)
        replaced_any += int(replaced.sum())
    assert replaced_any > 0  # some headings were unsafe
    null = safe_projection(torch.zeros(1, 2), torch.tensor([[False] * CONT.n_headings + [True]]))
    assert torch.equal(null, torch.zeros(1, 2))  # a safe null action stays
    only_east = torch.zeros(1, CONT.n_headings + 1, dtype=torch.bool)
    only_east[0, CONT.n_headings // 4] = True
    slow_east, north = torch.tensor([[0.0, 0.3]]), torch.tensor([[0.8, 0.1]])
    assert torch.equal(safe_projection(slow_east, only_east), slow_east)  # its heading is safe: kept as it is
    torch.testing.assert_close(safe_projection(north, only_east), units[None, CONT.n_headings // 4])
