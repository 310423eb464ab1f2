"""The fused simulator backend (issue 5): agreement with the eager reference on the same
random numbers, tracking over seeds, the counter-based generator's statistics, seeding, the
fast math it uses, and its fallbacks."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("numba")

from backend_utils import assert_curves_agree, tracking_curves  # noqa: E402
from numba import njit  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from bearingrl import EnvConfig, RadiolocationEnv  # noqa: E402
from bearingrl.kernels import fastmath  # noqa: E402
from bearingrl.kernels.step import FusedStep, draw_step_key, materialise_noise  # noqa: E402
from bearingrl.sim import make_simulator  # noqa: E402
from bearingrl.sim.sensors import BearingSensor  # noqa: E402
from bearingrl.sim.simulator import Simulator, step_and_summarise, step_table, summarise  # noqa: E402

CASES = {
    "bearing": {},
    "front_back": dict(sensor="front_back"),
    "ess": dict(ess_fraction=0.5),
    "inject_lambdas": dict(inject_fraction=0.05, lambda_entropy=0.5, lambda_tracking=2.0, lambda_collision=3.0),
    "ess_inject_turn_front_back": dict(ess_fraction=0.7, inject_fraction=0.05, max_turn_deg=30.0, sensor="front_back"),
    "separate_obs_bins": dict(bins=40, obs_bins=15, domain_size_m=150.0, safe_distance_m=10.0),
    "dir_omni": dict(sensor="dir_omni"),
    "dir_omni_mismatch_ess": dict(sensor="dir_omni", sensor_params={"filter_noise_db": 3.0}, ess_fraction=0.5),
    "rss": dict(sensor="rss"),
    "rss_mismatch": dict(sensor="rss", sensor_params={"filter_path_loss_exponent": 2.5, "filter_shadowing_db": 6.0}),
}
# the measurement's tolerance: radians (bearing), or dB (the antenna sensors: a float32 gain table
# against the reference's float64 pattern)
Z_ATOL = {"dir_omni": 1e-4, "rss": 1e-4}
VELOCITY = torch.tensor([[5.0, 0.0], [0.0, -5.0], [0.0, 0.0], [3.0, 4.0], [-4.0, 3.0], [0.0, 5.0]])


def _angle_diff(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a - b + math.pi, 2 * math.pi) - math.pi


@pytest.mark.parametrize("case", list(CASES))
def test_fused_step_matches_eager_on_the_same_noise(case):
    """Each of 8 steps from the reference's state: the fused step with key k equals the eager
    ``step_and_summarise`` fed ``materialise_noise(k)``. Tolerances: float32 rounding, and a
    resampled particle may pick the neighbouring ancestor where a CDF value moved by an ulp
    (below 1% of particles; the summaries then move by at most that share)."""
    cfg = EnvConfig(n_particles=300, **CASES[case])
    sim = make_simulator(cfg)
    step = FusedStep(sim.params, sim.sensor)
    gen = torch.Generator().manual_seed(1)
    batch = VELOCITY.shape[0]
    state = sim.initial_state(batch, gen, "cpu")
    kept_rows = resampled_rows = 0
    for _ in range(8):
        key = draw_step_key(gen)
        noise = materialise_noise(key, batch, sim.params, sim.sensor)
        ref_state, ref_z, ref = step_and_summarise(state, VELOCITY, noise, sim.params, sim.sensor)
        got_state, got_z, got = step.step_with_key(state, VELOCITY, key)
        torch.testing.assert_close(got_state.seeker, ref_state.seeker, atol=1e-5, rtol=0)
        torch.testing.assert_close(got_state.target, ref_state.target, atol=1e-5, rtol=0)
        assert _angle_diff(got_z, ref_z).abs().max() < Z_ATOL.get(cfg.sensor, 1e-5)
        moved = ~torch.isclose(got_state.particles, ref_state.particles, atol=1e-3, rtol=0).all(0)  # [B, N]
        assert moved.float().mean() < 0.01
        # The summaries agree to rounding with the eager summaries of the fused particles ...
        own = summarise(got_state, sim.params)
        torch.testing.assert_close(got.mean, own.mean, atol=1e-3, rtol=1e-5)
        torch.testing.assert_close(got.tracking_error_m, own.tracking_error_m, atol=1e-3, rtol=1e-5)
        torch.testing.assert_close(got.entropy_norm, own.entropy_norm, atol=1e-5, rtol=0)
        torch.testing.assert_close(got.collision_fraction, own.collision_fraction, atol=1e-6, rtol=0)
        torch.testing.assert_close(got.belief, own.belief, atol=1e-6, rtol=0)
        assert torch.equal(got.near_collision, ref.near_collision)
        # The env's per-step table, written by the kernel, is step_table of its state and summary.
        torch.testing.assert_close(got.table, step_table(got_state, got, sim.params), atol=2e-6, rtol=1e-6)
        # ... and with the reference's up to what the few moved particles can shift.
        share = moved.float().mean(-1)  # [B]
        span = cfg.domain_size_m * math.sqrt(2.0)
        assert ((got.mean[:, :2] - ref.mean[:, :2]).norm(dim=-1) <= share * span + 1e-3).all()
        assert ((got.collision_fraction - ref.collision_fraction).abs() <= share + 1e-6).all()
        assert ((got.belief - ref.belief).abs().flatten(1).sum(-1) <= 2 * share + 1e-5).all()
        assert got.belief.shape == ref.belief.shape and got.mean.shape == ref.mean.shape
        if ref_state.logw is None:
            assert got_state.logw is None
        else:
            resampled = (ref_state.logw == 0).all(-1)
            resampled_rows += int(resampled.sum())
            kept_rows += int((~resampled).sum())
            torch.testing.assert_close(got_state.logw, ref_state.logw, atol=1e-3, rtol=1e-4)
        state = ref_state
    if cfg.ess_fraction is not None:  # both branches of the ESS gate were exercised
        assert kept_rows > 0 and resampled_rows > 0


def test_fused_backend_tracks_like_eager_over_seeds():
    """Tracking-error curves of both backends agree within their 95% CIs (32 envs, 60 steps)."""
    eager, fast = tracking_curves("eager"), tracking_curves("fused")
    for lo, hi in ((5, 20), (40, 60)):  # while converging, and converged
        assert_curves_agree(eager, fast, lo, hi)


def _noise(key: int, batch: int = 4, n: int = 50_000):
    sim = make_simulator(EnvConfig(n_particles=n, inject_fraction=0.1))
    return materialise_noise(key, batch, sim.params, sim.sensor)


def _ks_statistic(x: np.ndarray, cdf) -> float:
    x = np.sort(x)
    n = x.size
    f = cdf(x)
    return float(max((np.arange(1, n + 1) / n - f).max(), (f - np.arange(n) / n).max()))


@pytest.mark.parametrize("key", [12345, 2**62 + 7])
def test_counter_rng_normals_pass_basic_statistical_checks(key):
    """800k process-noise normals per key. Tolerances are 5 standard errors of each statistic
    (mean 1/sqrt(n), std 1/sqrt(2n), kurtosis sqrt(24/n), correlation 1/sqrt(n)), and the
    KS bound is the 0.1% critical value 1.95/sqrt(n): a correct generator fails none of them
    by chance (the keys are fixed, so the test is deterministic)."""
    process = _noise(key).filter.process.double().numpy()  # [4, B, N]
    x = process.ravel()
    n = x.size
    se = 1.0 / math.sqrt(n)
    assert abs(x.mean()) < 5 * se
    assert abs(x.std() - 1.0) < 5 * math.sqrt(0.5) * se
    kurtosis = ((x - x.mean()) ** 4).mean() / x.var() ** 2
    assert abs(kurtosis - 3.0) < 5 * math.sqrt(24.0) * se
    lag1 = np.mean([np.corrcoef(row[:-1], row[1:])[0, 1] for row in process.reshape(-1, process.shape[-1])])
    assert abs(lag1) < 5 * se
    streams = np.corrcoef(process.reshape(4, -1))  # between the four noise components
    assert np.abs(streams - np.eye(4)).max() < 5 * 2 * se
    envs = np.corrcoef(process[0])  # between envs
    assert np.abs(envs - np.eye(envs.shape[0])).max() < 5 * 4 * se
    erf = np.vectorize(math.erf)
    sub = x[::8]  # KS on 100k draws keeps the sort fast
    d = _ks_statistic(sub, lambda v: 0.5 * (1.0 + erf(v / math.sqrt(2.0))))
    assert d < 1.95 / math.sqrt(sub.size)
    assert np.abs(x).max() < 6.0  # Box-Muller from 23-bit uniforms caps at 5.77


@pytest.mark.parametrize("key", [12345, 2**62 + 7])
def test_counter_rng_uniforms_pass_basic_statistical_checks(key):
    """Resampling and injection uniforms: in [0, 1), mean 1/2 and variance 1/12 within 5
    standard errors, lag-1 correlation within 5/sqrt(n), KS below the 0.1% critical value."""
    noise = _noise(key)
    for u in (noise.filter.resample.double().numpy(), noise.filter.inject.double().numpy()):
        x = u.ravel()
        n = x.size
        assert x.min() >= 0.0 and x.max() < 1.0
        assert abs(x.mean() - 0.5) < 5 * math.sqrt(1 / 12 / n)
        assert abs(x.var() - 1 / 12) < 5 * math.sqrt(1 / 180 / n)
        assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 5 / math.sqrt(n)
        sub = x[:: max(1, n // 100_000)]
        assert _ks_statistic(sub, lambda v: v) < 1.95 / math.sqrt(sub.size)


def test_materialised_noise_depends_on_the_key_only():
    a, b, c = _noise(3, n=1000), _noise(3, n=1000), _noise(4, n=1000)
    assert torch.equal(a.filter.process, b.filter.process) and torch.equal(a.observation, b.observation)
    assert not torch.equal(a.filter.process, c.filter.process)
    # an env's numbers do not depend on the batch size around it
    d = _noise(3, batch=2, n=1000)
    assert torch.equal(d.filter.process, a.filter.process[:, :2])


def _fixed_action_rollout(env: RadiolocationEnv, steps: int) -> torch.Tensor:
    td = env.reset()
    out = []
    for t in range(steps):
        td["action"] = torch.full(env.batch_size, t % env.config.n_actions, dtype=torch.int64)
        td = env.step(td)["next"]
        out.append(torch.cat([td["belief"].flatten(1), td["seeker"], td["info", "tracking_error"]], -1))
    return torch.stack(out)


def test_same_seed_gives_identical_results_and_set_seed_reproduces():
    cfg = EnvConfig(n_particles=200, backend="fused")
    first = _fixed_action_rollout(RadiolocationEnv(cfg, batch_size=[3], seed=5), 12)
    second_env = RadiolocationEnv(cfg, batch_size=[3], seed=5)
    assert torch.equal(first, _fixed_action_rollout(second_env, 12))
    assert not torch.equal(first, _fixed_action_rollout(RadiolocationEnv(cfg, batch_size=[3], seed=6), 12))
    second_env.set_seed(5)
    assert torch.equal(first, _fixed_action_rollout(second_env, 12))


@pytest.mark.parametrize("extra", [{}, dict(sensor="front_back", ess_fraction=0.5, inject_fraction=0.02)])
def test_env_with_fused_backend_passes_check_env_specs(extra):
    env = RadiolocationEnv(EnvConfig(n_particles=128, backend="fused", **extra), batch_size=[4], emit_state=True)
    check_env_specs(env, seed=1)
    rollout = env.rollout(5, break_when_any_done=False)
    assert rollout.batch_size == torch.Size([4, 5])
    assert torch.isfinite(rollout["next", "reward"]).all()
    unbatched = RadiolocationEnv(EnvConfig(n_particles=64, backend="fused"), batch_size=[])
    check_env_specs(unbatched, seed=2)


@njit(cache=False)
def _eval_fast_math(x_pos, x_neg, u, y, x, out):
    for i in range(x_pos.shape[0]):
        out[0, i] = fastmath.fast_log(x_pos[i])
        out[1, i] = fastmath.fast_exp(x_neg[i])
        c, s = fastmath.fast_sincos_2pi(u[i])
        out[2, i] = c
        out[3, i] = s
        out[4, i] = fastmath.fast_abs_atan2(y[i], x[i])


def test_fast_math_is_accurate_to_a_few_float32_ulps():
    rng = np.random.default_rng(0)
    n = 200_000
    x_pos = np.exp(rng.uniform(-20, 5, n)).astype(np.float32)
    x_neg = rng.uniform(-39.0, 0.0, n).astype(np.float32)
    u = rng.uniform(0.0, 1.0, n).astype(np.float32)
    y, x = rng.normal(size=(2, n)).astype(np.float32)
    out = np.empty((5, n), dtype=np.float32)
    _eval_fast_math(x_pos, x_neg, u, y, x, out)
    f64 = np.float64
    log_ref = np.log(x_pos.astype(f64))
    assert (np.abs(out[0] - log_ref) / (1.0 + np.abs(log_ref))).max() < 3e-7  # a few ulps of the result
    assert (np.abs(out[1] - np.exp(x_neg.astype(f64))) / np.exp(x_neg.astype(f64))).max() < 5e-7
    assert np.abs(out[2] - np.cos(2 * np.pi * u.astype(f64))).max() < 5e-7
    assert np.abs(out[3] - np.sin(2 * np.pi * u.astype(f64))).max() < 5e-7
    assert np.abs(out[4] - np.abs(np.arctan2(y.astype(f64), x.astype(f64)))).max() < 1e-6


def _hide_numba(monkeypatch) -> None:
    """Make ``import numba`` fail, as on an install without it (the kernels are imported afresh)."""
    for name in [m for m in sys.modules if m.startswith("bearingrl.kernels.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "numba", None)


def test_fused_falls_back_to_compiled_with_a_warning_where_it_cannot_run(monkeypatch, tmp_path):
    class OtherSensor(BearingSensor):  # a sensor the kernel does not know
        pass

    params = make_simulator(EnvConfig(n_particles=64)).params
    with pytest.warns(RuntimeWarning, match=r"^Simulator\(backend='fused'\) falls back to 'compiled': .*front_back"):
        assert Simulator(params, OtherSensor(0.1), backend="fused")._fused_step(torch.device("cpu")) is None
    off_grid = tmp_path / "p.csv"  # an antenna pattern with a row between the kernels' table entries
    off_grid.write_text("angle_deg,gain_dbi\n0,3\n90.05,0\n180,-20\n270,0\n", encoding="utf-8")
    cfg = EnvConfig(n_particles=64, sensor="dir_omni", sensor_params={"pattern": str(off_grid)}, backend="fused")
    with pytest.warns(RuntimeWarning, match=r"0\.1 degree grid; .*p\.csv has a row at 90\.05 degrees"):
        assert make_simulator(cfg)._fused_step(torch.device("cpu")) is None
    with pytest.warns(RuntimeWarning, match="CPU-only"):
        assert make_simulator(EnvConfig(n_particles=64, backend="fused"))._fused_step(torch.device("cuda")) is None
    _hide_numba(monkeypatch)
    with pytest.warns(RuntimeWarning, match="numba is not importable"):
        assert make_simulator(EnvConfig(n_particles=64, backend="fused"))._fused_step(torch.device("cpu")) is None


def test_step_runs_on_the_configured_backend():
    """``Simulator.step`` on the fused backend is the fused step: the state and measurements of
    ``step_and_summarise`` from the same generator state, not the eager reference's."""
    cfg = dict(n_particles=200, ess_fraction=0.5)
    fused_sim, eager_sim = make_simulator(EnvConfig(backend="fused", **cfg)), make_simulator(EnvConfig(**cfg))
    state = fused_sim.initial_state(VELOCITY.shape[0], torch.Generator().manual_seed(0), "cpu")
    stepped, z = fused_sim.step(state, VELOCITY, torch.Generator().manual_seed(1))
    summarised, z_summarised, _ = fused_sim.step_and_summarise(state, VELOCITY, torch.Generator().manual_seed(1))
    for got, want in ((stepped.particles, summarised.particles), (stepped.logw, summarised.logw), (z, z_summarised)):
        assert torch.equal(got, want)
    eager_state, _ = eager_sim.step(state, VELOCITY, torch.Generator().manual_seed(1))
    assert not torch.equal(stepped.particles, eager_state.particles)  # other random numbers


def test_fused_config_value_is_accepted():
    assert EnvConfig(backend="fused").backend == "fused"
    with pytest.raises(ValueError, match="'eager', 'compiled', 'fused'"):
        EnvConfig(backend="numba")


def test_fused_step_reads_the_state_it_is_given():
    """In-place edits of a state, and copies of it, are seen by the next step."""
    import copy

    sim = make_simulator(EnvConfig(n_particles=200, backend="fused"))
    gen = torch.Generator().manual_seed(0)
    state = sim.initial_state(2, gen, "cpu")
    velocity = torch.zeros(2, 2)
    state, _, _ = sim.step_and_summarise(state, velocity, gen)
    edited = copy.deepcopy(state)
    edited.particles[0:2] = 50.0  # every particle at (50, 50), at rest
    edited.particles[2:4] = 0.0
    _, _, summary = sim.step_and_summarise(edited, velocity, gen)
    assert (summary.mean[:, :2] - 50.0).abs().max() < 5.0  # 1 m process noise, then selection
    state.particles[0:2] = 150.0
    state.particles[2:4] = 0.0
    _, _, summary = sim.step_and_summarise(state, velocity, gen)
    assert (summary.mean[:, :2] - 150.0).abs().max() < 5.0
