"""The batched particle filter (docs/model.md, section 4).

1. A slow, per-environment, per-particle Python reference of one simulator step, fed the same
   noise tensors as ``sim_step`` (``StepNoise`` / ``FilterNoise``), agrees with the batched
   implementation. Both run in float64 so that the only discontinuous decisions (which
   ancestor a stratified point selects, whether ESS is below the threshold) coincide; the
   tolerance 1e-9 m covers the different order of floating-point operations.
2. Statistical tracking checks at the default N = 2000, the 32 seeds batched as B = 32.
"""

import math

import pytest
import torch

from bearingrl import EnvConfig
from bearingrl.sim import SimState, StepNoise, make_simulator, sim_step
from bearingrl.sim.filter import FilterNoise, prior_from_uniforms, sample_prior

TWO_PI = 2.0 * math.pi


# ============================================================================ the reference


def _wrap_pi(a: float) -> float:
    w = (a + math.pi) % TWO_PI - math.pi
    return w + TWO_PI if w <= -math.pi else w


def _reflect(pos: float, vel: float, size: float) -> tuple[float, float]:
    if pos < 0.0:
        return -pos, -vel
    if pos > size:
        return 2.0 * size - pos, -vel
    return pos, vel


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _in_front(sn, se, h, n, e) -> bool:
    return (n - sn) * math.cos(h) + (e - se) * math.sin(h) > 0.0


def reference_step(cfg: EnvConfig, seeker, target, particles, logw, velocity, noise):
    """One step for every env, one particle at a time. Inputs are nested Python lists:
    seeker [B][3], target [B][4], particles [B][N][4], logw [B][N] or None, velocity [B][2];
    noise is a dict of nested lists with the same layout as ``StepNoise``."""
    size, dt, n_part = cfg.domain_size_m, cfg.dt_s, cfg.n_particles
    sigma = math.radians(cfg.sigma_deg)
    f_sigma = math.radians(cfg.filter_sigma_deg if cfg.filter_sigma_deg is not None else cfg.sigma_deg)
    speed_max = cfg.target_speed_max_mps if cfg.target_speed_max_mps is not None else 1.25 * cfg.target_speed_mps
    out = {"seeker": [], "target": [], "z": [], "particles": [], "weights": [], "resampled": [], "reflections": 0}
    for b in range(len(seeker)):
        # --- seeker: first-order motion, heading follows travel, optional turn limit, wall stop
        sn, se, h = seeker[b]
        vn, ve = velocity[b]
        speed = math.hypot(vn, ve)
        desired = math.atan2(ve, vn)
        if cfg.max_turn_deg is None:
            new_h = desired if speed > 0 else h
            dn, de = vn * dt, ve * dt
        else:
            limit = math.radians(cfg.max_turn_deg)
            new_h = h + _clamp(_wrap_pi(desired - h), -limit, limit) if speed > 0 else h
            dn, de = math.cos(new_h) * speed * dt, math.sin(new_h) * speed * dt
        sn, se, h = _clamp(sn + dn, 0.0, size), _clamp(se + de, 0.0, size), new_h % TWO_PI
        # --- target: constant velocity, reflecting
        tn, te, tvn, tve = target[b]
        tn, tvn = _reflect(tn + tvn * dt, tvn, size)
        te, tve = _reflect(te + tve * dt, tve, size)
        # --- measurement from the new seeker to the new target
        eps = noise["observation"][b]
        if cfg.sensor == "bearing":
            z = (math.atan2(te - se, tn - sn) - h + sigma * eps) % TWO_PI
        else:
            z = float(_in_front(sn, se, h, tn, te) != (eps >= cfg.p_correct))
        # --- predict and weight every particle
        predicted, loglik = [], []
        for i in range(n_part):
            pn, pe, pvn, pve = particles[b][i]
            xi = [noise["process"][k][b][i] for k in range(4)]
            new_vn, new_ve = pvn + cfg.vel_noise_mps * xi[2], pve + cfg.vel_noise_mps * xi[3]
            new_n = pn + dt * pvn + cfg.pos_noise_m * xi[0]
            new_e = pe + dt * pve + cfg.pos_noise_m * xi[1]
            out["reflections"] += int(not 0 <= new_n <= size) + int(not 0 <= new_e <= size)
            new_n, new_vn = _reflect(new_n, new_vn, size)
            new_e, new_ve = _reflect(new_e, new_ve, size)
            predicted.append([new_n, new_e, new_vn, new_ve])
            if cfg.sensor == "bearing":
                err = _wrap_pi(z - (math.atan2(new_e - se, new_n - sn) - h))
                loglik.append(-0.5 * (err / f_sigma) ** 2)
            else:
                agree = _in_front(sn, se, h, new_n, new_e) == (z > 0.5)
                loglik.append(math.log(cfg.p_correct) if agree else math.log1p(-cfg.p_correct))
        lw = [max(loglik[i] + (0.0 if logw is None else logw[b][i]), -1e30) for i in range(n_part)]
        top = max(lw)
        lw = [x - top for x in lw]
        w = [math.exp(x) for x in lw]
        total = sum(w)
        # --- stratified resampling: point i = (i + U_i) / N picks the first particle whose CDF exceeds it
        ancestors, j, cdf = [], 0, w[0] / total
        for i in range(n_part):
            point = (i + noise["resample"][b][i]) / n_part
            while cdf <= point and j < n_part - 1:
                j += 1
                cdf += w[j] / total
            ancestors.append(j)
        resampled = [list(predicted[a]) for a in ancestors]
        if cfg.ess_fraction is None:
            new_particles, new_lw, redo = resampled, None, True
        else:
            ess = 1.0 / sum((x / total) ** 2 for x in w)
            redo = ess < cfg.ess_fraction * n_part
            new_particles, new_lw = (resampled, [0.0] * n_part) if redo else (predicted, lw)
        # --- prior injection: a chosen particle is redrawn from the prior, with the row's mean weight
        if cfg.inject_fraction > 0:
            inj = noise["inject"]
            mean_lw = None
            if new_lw is not None:
                m = max(new_lw)
                mean_lw = m + math.log(sum(math.exp(x - m) for x in new_lw)) - math.log(n_part)
            for i in range(n_part):
                if inj[0][b][i] < cfg.inject_fraction:
                    direction, speed_i = inj[3][b][i] * TWO_PI, inj[4][b][i] * speed_max
                    new_particles[i] = [
                        inj[1][b][i] * size,
                        inj[2][b][i] * size,
                        speed_i * math.cos(direction),
                        speed_i * math.sin(direction),
                    ]
                    if new_lw is not None:
                        new_lw[i] = mean_lw
        if new_lw is None:
            weights = [1.0 / n_part] * n_part
        else:
            m = max(new_lw)
            ew = [math.exp(x - m) for x in new_lw]
            weights = [x / sum(ew) for x in ew]
        out["seeker"].append([sn, se, h])
        out["target"].append([tn, te, tvn, tve])
        out["z"].append(z)
        out["particles"].append(new_particles)
        out["weights"].append(weights)
        out["resampled"].append(redo)
    return out


REFERENCE_CASES = {
    "default": dict(),
    "ess_threshold": dict(ess_fraction=0.5),
    "inject": dict(inject_fraction=0.2),
    "ess_and_inject": dict(ess_fraction=0.7, inject_fraction=0.1),
    "max_turn": dict(max_turn_deg=20.0),
    "front_back": dict(sensor="front_back", p_correct=0.8),
    "model_mismatch": dict(filter_sigma_deg=9.0, sigma_deg=3.0),
    "small_domain_reflections": dict(domain_size_m=30.0, safe_distance_m=5.0, pos_noise_m=3.0, target_speed_mps=4.0),
}


@pytest.mark.parametrize("case", list(REFERENCE_CASES))
def test_batched_step_matches_a_per_particle_reference_fed_the_same_noise(case):
    batch, n, steps = 4, 48, 6
    cfg = EnvConfig(n_particles=n, **REFERENCE_CASES[case])
    sim = make_simulator(cfg)
    params, sensor = sim.params, sim.sensor
    gen = torch.Generator().manual_seed(11)
    state = sim.initial_state(batch, gen, "cpu")
    state = SimState(
        state.seeker.double(),
        state.target.double(),
        state.particles.double(),
        None if state.logw is None else state.logw.double(),
    )
    ref_seeker, ref_target = state.seeker.tolist(), state.target.tolist()
    ref_particles = state.particles.permute(1, 2, 0).tolist()
    ref_logw = None if state.logw is None else state.logw.tolist()
    resampled_flags, reflections = [], 0
    for _ in range(steps):
        angle = torch.rand(batch, generator=gen, dtype=torch.float64) * TWO_PI
        velocity = cfg.seeker_speed_mps * torch.stack((torch.cos(angle), torch.sin(angle)), -1)
        velocity[0] = 0.0  # env 0 takes the null action
        inject = torch.rand(5, batch, n, generator=gen, dtype=torch.float64) if cfg.inject_fraction > 0 else None
        obs_noise = (
            torch.randn(batch, generator=gen, dtype=torch.float64)
            if cfg.sensor == "bearing"
            else torch.rand(batch, generator=gen, dtype=torch.float64)
        )
        noise = StepNoise(
            obs_noise,
            FilterNoise(
                torch.randn(4, batch, n, generator=gen, dtype=torch.float64),
                torch.rand(batch, n, generator=gen, dtype=torch.float64),
                inject,
            ),
        )
        state, z = sim_step(state, velocity, noise, params, sensor)
        ref = reference_step(
            cfg,
            ref_seeker,
            ref_target,
            ref_particles,
            ref_logw,
            velocity.tolist(),
            {
                "observation": noise.observation.tolist(),
                "process": noise.filter.process.tolist(),
                "resample": noise.filter.resample.tolist(),
                "inject": None if inject is None else inject.tolist(),
            },
        )
        f64 = dict(dtype=torch.float64)
        torch.testing.assert_close(state.seeker, torch.tensor(ref["seeker"], **f64), atol=1e-9, rtol=0)
        torch.testing.assert_close(state.target, torch.tensor(ref["target"], **f64), atol=1e-9, rtol=0)
        torch.testing.assert_close(z, torch.tensor(ref["z"], **f64), atol=1e-9, rtol=0)
        torch.testing.assert_close(
            state.particles.permute(1, 2, 0), torch.tensor(ref["particles"], **f64), atol=1e-9, rtol=0
        )
        weights = torch.full((batch, n), 1.0 / n, **f64) if state.logw is None else torch.softmax(state.logw, -1)
        # 1e-6 relative: the library takes log(N) in float32 for the injected particles' weight
        torch.testing.assert_close(weights, torch.tensor(ref["weights"], **f64), atol=1e-12, rtol=1e-6)
        ref_seeker, ref_target, ref_particles = ref["seeker"], ref["target"], ref["particles"]
        ref_logw = None if state.logw is None else [[math.log(w) for w in row] for row in ref["weights"]]
        resampled_flags += ref["resampled"]
        reflections += ref["reflections"]
    if cfg.ess_fraction is not None:  # both branches of the ESS gate were exercised
        assert any(resampled_flags) and not all(resampled_flags)
    if case == "small_domain_reflections":
        assert reflections > 10


def test_prior_covers_the_domain_with_speeds_up_to_the_maximum():
    cfg = EnvConfig(n_particles=20000)
    params = make_simulator(cfg).params.filter
    p = sample_prior(2, params, torch.Generator().manual_seed(0))
    assert p.shape == (4, 2, 20000)
    assert p[0].min() >= 0 and p[0].max() <= 200 and p[1].min() >= 0 and p[1].max() <= 200
    speed = torch.hypot(p[2], p[3])
    assert speed.max().item() <= 1.25 * 1.7 + 1e-5
    # uniform: means 100 m and speed_max / 2 within 5 standard errors
    assert abs(p[0].mean().item() - 100.0) < 5 * 200 / math.sqrt(12 * 40000)
    assert abs(speed.mean().item() - 2.125 / 2) < 5 * 2.125 / math.sqrt(12 * 40000)
    torch.testing.assert_close(prior_from_uniforms(torch.zeros(4, 1), params), torch.zeros(4, 1))


# ============================================================================ tracking quality


def _orbit_velocity(seeker: torch.Tensor, centre: torch.Tensor, radius: float, speed: float) -> torch.Tensor:
    """Velocity ``[B, 2]`` that moves the seeker to the next point of a circle around ``centre``
    (one ``speed`` step along the circle from its current angle), capped at ``speed``."""
    d = seeker[:, :2] - centre
    phi = torch.atan2(d[:, 1], d[:, 0]) + speed / radius
    goal = centre + radius * torch.stack((torch.cos(phi), torch.sin(phi)), -1)
    v = goal - seeker[:, :2]
    return v * (speed / v.norm(dim=-1, keepdim=True).clamp(min=speed))


def test_stationary_target_is_tracked_within_5_m_at_step_60_by_a_circling_seeker():
    """32 seeds (batched): target at rest somewhere in [50, 150]^2, the seeker flies a 40 m
    circle whose centre is 10 m from the target; the filter does not know the target is at
    rest (default prior speeds up to 2.1 m/s). Needed: error < 5 m at step 60 in >= 70 % of
    seeds; measured with this seed: about 90 % (median error about 2 m)."""
    cfg = EnvConfig()  # default N = 2000, sigma = 5 deg
    sim = make_simulator(cfg)
    gen = torch.Generator().manual_seed(2024)
    batch = 32
    state = sim.initial_state(batch, gen, "cpu")
    target_pos = 50.0 + 100.0 * torch.rand(batch, 2, generator=gen)
    a = torch.rand(batch, 2, generator=gen) * TWO_PI
    centre = target_pos + 10.0 * torch.stack((torch.cos(a[:, 0]), torch.sin(a[:, 0])), -1)
    seeker_pos = centre + 40.0 * torch.stack((torch.cos(a[:, 1]), torch.sin(a[:, 1])), -1)
    state = SimState(
        seeker=torch.cat((seeker_pos, torch.zeros(batch, 1)), -1),
        target=torch.cat((target_pos, torch.zeros(batch, 2)), -1),
        particles=state.particles,
        logw=state.logw,
    )
    for _ in range(60):
        state, _ = sim.step(state, _orbit_velocity(state.seeker, centre, 40.0, cfg.seeker_speed_mps), gen)
    error = sim.summarise(state).tracking_error_m
    assert bool(torch.isfinite(error).all())
    torch.testing.assert_close(state.target[:, :2], target_pos)  # it really stayed put
    share = (error < 5.0).float().mean().item()
    assert share >= 0.7, f"only {share:.0%} of seeds within 5 m; errors {sorted(error.tolist())}"


def test_moving_target_is_tracked_within_10_m_median_by_an_oracle_orbiting_seeker():
    """Default settings (random starts, target 1.7 m/s reflecting at walls). The test-only
    oracle knows the true target and steers onto a 40 m orbit around it (30-50 m once it has
    caught up; walls may squeeze it). Needed: median error over steps 40-100 and 32 seeds
    below 10 m; measured with this seed: about 3 m."""
    cfg = EnvConfig()
    sim = make_simulator(cfg)
    gen = torch.Generator().manual_seed(7)
    state = sim.initial_state(32, gen, "cpu")
    errors, distances = [], []
    for step in range(1, cfg.horizon + 1):
        next_target = state.target[:, :2] + cfg.dt_s * state.target[:, 2:]
        state, _ = sim.step(state, _orbit_velocity(state.seeker, next_target, 40.0, cfg.seeker_speed_mps), gen)
        if step >= 40:
            errors.append(sim.summarise(state).tracking_error_m)
            distances.append((state.seeker[:, :2] - state.target[:, :2]).norm(dim=-1))
    errors = torch.stack(errors)
    assert bool(torch.isfinite(errors).all())
    # the oracle does orbit: most of the time between 30 and 50 m
    distances = torch.stack(distances)
    assert ((distances > 30) & (distances < 50)).float().mean().item() > 0.8
    median = errors.median().item()
    assert median < 10.0, f"median tracking error {median:.1f} m"
