"""Domain randomization (``EnvConfig.randomize``): every env of a batch draws its own world at
each episode start, the batched step equals stepping each env alone with its own scalar
config, the draws follow their ranges, resume is exact, the policy can read the filter's own
settings (``features.filter_params``), and bad ranges fail before any work."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from train_utils import radio_config, run_iterations

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.envs.features import FeaturesConfig, make_observation_transform
from bearingrl.sim import make_simulator
from bearingrl.sim.simulator import sim_step
from bearingrl.training.trainer import OffPolicyTrainer

RANGES = {"sigma_deg": [3.0, 12.0], "target_speed_mps": [1.0, 2.8], "filter_sigma_ratio": [0.8, 1.25]}
SMALL = dict(n_particles=300, bins=20, obs_bins=10, horizon=6)


def _env(batch: int = 6, seed: int = 0, **changes) -> RadiolocationEnv:
    cfg = EnvConfig(**{**SMALL, "randomize": dict(RANGES), **changes})
    return RadiolocationEnv(cfg, batch_size=[batch], seed=seed)


def test_each_env_draws_its_own_world_within_the_ranges_and_the_target_moves_at_its_speed():
    env = _env(batch=8)
    env.reset()
    ep = env._episode
    sigma = torch.rad2deg(ep.sigma_rad)
    ratio = ep.filter_sigma_rad / ep.sigma_rad
    for values, (low, high) in ((sigma, RANGES["sigma_deg"]), (ratio, RANGES["filter_sigma_ratio"])):
        assert bool(((values >= low - 1e-4) & (values <= high + 1e-4)).all())
        assert len(set(values.tolist())) == 8  # eight envs, eight worlds
    speed = torch.linalg.vector_norm(env.sim_state.target[:, 2:], dim=-1)
    torch.testing.assert_close(speed, ep.target_speed_mps)  # the true target moves at its drawn speed
    torch.testing.assert_close(ep.speed_max_mps, 1.25 * ep.target_speed_mps)  # the prior's range follows it
    prior_speed = torch.linalg.vector_norm(env.sim_state.particles[2:], dim=0)  # [B, N]
    assert bool((prior_speed <= ep.speed_max_mps[:, None] + 1e-4).all())
    assert bool((prior_speed.amax(-1) > 0.9 * ep.speed_max_mps).all())  # each row's prior spans its own range


def test_the_draws_are_uniform_over_their_ranges():
    env = _env(batch=2000, n_particles=4, bins=4, obs_bins=2)
    env.reset()
    sigma = torch.rad2deg(env._episode.sigma_rad).double()
    low, high = RANGES["sigma_deg"]
    # uniform on [3, 12]: mean 7.5, std 9 / sqrt(12) = 2.6; the mean of 2000 is within 4 standard errors
    assert abs(float(sigma.mean()) - 7.5) < 4 * (high - low) / math.sqrt(12 * 2000)
    assert abs(float(sigma.std()) - (high - low) / math.sqrt(12)) < 0.1
    below = float((sigma < (low + high) / 2).double().mean())
    assert abs(below - 0.5) < 4 * 0.5 / math.sqrt(2000)


def test_the_batched_step_equals_each_env_stepped_alone_with_its_own_config():
    env = _env(batch=4)
    env.reset()
    state, ep = env.sim_state, env._episode
    velocity = torch.tensor([[5.0, 0.0], [0.0, -5.0], [3.0, 4.0], [0.0, 0.0]])
    noise = env.simulator.draw_noise(4, torch.Generator().manual_seed(5), "cpu")
    batched, z = sim_step(state, velocity, noise, env.simulator.params, env.simulator.sensor)
    assert len(set(z.tolist())) == 4
    for b in range(4):
        alone_cfg = replace(
            env.config,
            randomize=None,
            sigma_deg=math.degrees(float(ep.sigma_rad[b])),
            filter_sigma_deg=math.degrees(float(ep.filter_sigma_rad[b])),
            target_speed_mps=float(ep.target_speed_mps[b]),
        )
        alone = make_simulator(alone_cfg)
        row = state.where(torch.zeros(4, dtype=torch.bool), state)  # a copy
        one = type(state)(row.seeker[b : b + 1], row.target[b : b + 1], row.particles[:, b : b + 1], None)
        row_noise = type(noise)(
            noise.observation[b : b + 1],
            type(noise.filter)(noise.filter.process[:, b : b + 1], noise.filter.resample[b : b + 1], None),
        )
        got, z_b = sim_step(one, velocity[b : b + 1], row_noise, alone.params, alone.sensor)
        torch.testing.assert_close(z_b, z[b : b + 1], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(got.particles[:, 0], batched.particles[:, b], rtol=1e-5, atol=1e-4)


def test_a_partial_reset_draws_new_worlds_only_for_the_envs_that_start_an_episode():
    env = _env(batch=6)
    env.reset()
    before = [t.clone() for t in env._episode.as_tuple()]
    mask = torch.tensor([True, False, True, False, False, True])
    env.reset(TensorDict({"_reset": mask[:, None]}, batch_size=[6]))
    after = env._episode.as_tuple()
    for old, new in zip(before, after, strict=True):
        torch.testing.assert_close(new[~mask], old[~mask])
    assert bool((after[0][mask] != before[0][mask]).all())


def test_the_same_seed_draws_the_same_worlds_and_a_snapshot_resumes_them_exactly():
    first, second = _env(seed=3), _env(seed=3)
    first.reset()
    second.reset()
    torch.testing.assert_close(first._episode.sigma_rad, second._episode.sigma_rad)
    snapshot = first.get_resume_snapshot()
    action = TensorDict({"action": torch.zeros(6, dtype=torch.int64)}, batch_size=[6])
    expected = first.step(action.clone())["next", "belief"]
    third = _env(seed=99)
    third.reset()
    third.restore_resume_snapshot(snapshot)
    torch.testing.assert_close(third._episode.sigma_rad, second._episode.sigma_rad)
    torch.testing.assert_close(third.step(action.clone())["next", "belief"], expected)
    plain = RadiolocationEnv(EnvConfig(**SMALL), batch_size=[6])
    plain.reset()
    with pytest.raises(ValueError, match="randomize"):
        plain.restore_resume_snapshot(snapshot)


def test_the_filter_params_feature_reads_the_filters_own_settings_of_each_episode():
    env = _env(batch=5)
    features = FeaturesConfig(filter_params=True)
    wrapped = TransformedEnv(env, make_observation_transform(features, env.config))
    td = wrapped.reset()
    ep = env._episode
    expected = torch.stack((torch.rad2deg(ep.filter_sigma_rad) / 10.0, ep.speed_max_mps / 5.0, torch.zeros(5)), -1)
    torch.testing.assert_close(td["filter_params"], expected)
    assert "filter_params" in wrapped.observation_spec.keys()
    fixed = TransformedEnv(
        RadiolocationEnv(EnvConfig(**SMALL, sigma_deg=10.0), batch_size=[3]),
        make_observation_transform(features, env.config),
    )
    out = fixed.rollout(3)
    torch.testing.assert_close(out["filter_params"][..., 0], torch.ones(3, 3))  # 10 deg / 10, every step
    torch.testing.assert_close(out["filter_params"][..., 1], torch.full((3, 3), 1.25 * 1.7 / 5.0))
    torch.testing.assert_close(out["filter_params"][..., 2], torch.zeros(3, 3))  # the bearing sensor
    boolean = TransformedEnv(
        RadiolocationEnv(EnvConfig(**SMALL, sensor="front_back"), batch_size=[3]),
        make_observation_transform(features, env.config),
    )
    torch.testing.assert_close(boolean.rollout(2)["filter_params"][..., 2], torch.ones(3, 2))


def _mixed_env(batch: int, prob: float = 0.3, seed: int = 0, **changes) -> RadiolocationEnv:
    cfg = EnvConfig(**{**SMALL, "randomize": {"front_back_prob": [prob, prob]}, **changes})
    return RadiolocationEnv(cfg, batch_size=[batch], seed=seed)


def test_the_sensor_mix_gives_the_boolean_sensor_to_its_share_of_the_episodes():
    env = _mixed_env(batch=2000, n_particles=4, bins=4, obs_bins=2)
    env.reset()
    share = float(env._episode.front_back.mean())
    assert abs(share - 0.3) < 4 * math.sqrt(0.3 * 0.7 / 2000)
    torch.testing.assert_close(env.filter_parameters[:, 2], env._episode.front_back)
    env.step(TensorDict({"action": torch.zeros(2000, dtype=torch.int64)}, batch_size=[2000]))
    fb = env._episode.front_back > 0.5
    measured = env.simulator.sensor.sample(env.sim_state.seeker, env.sim_state.target, torch.Generator().manual_seed(1))
    assert set(measured[fb].unique().tolist()) <= {0.0, 1.0}
    assert len(set(measured[~fb].tolist())) == int((~fb).sum())  # bearings: continuous values


def test_each_row_of_the_mixed_sensor_measures_and_weighs_as_its_own_sensor():
    env = _mixed_env(batch=6, prob=0.5, seed=2)
    env.reset()
    fb = env._episode.front_back > 0.5
    assert 0 < int(fb.sum()) < 6
    sensor, state = env.simulator.sensor, env.sim_state
    noise = torch.randn(6, generator=torch.Generator().manual_seed(4))
    z = sensor.measure(state.seeker, state.target, noise)
    loglik = sensor.log_likelihood(z, state.seeker, state.particles)
    bearing = make_simulator(replace(env.config, randomize=None)).sensor
    boolean = make_simulator(replace(env.config, randomize=None, sensor="front_back")).sensor
    uniform = 0.5 * (1.0 + torch.erf(noise / math.sqrt(2.0)))
    for b in range(6):
        one, row = (boolean, uniform) if fb[b] else (bearing, noise)
        args = (state.seeker[b : b + 1], state.target[b : b + 1])
        z_b = one.measure(*args, row[b : b + 1])
        torch.testing.assert_close(z[b : b + 1], z_b)
        torch.testing.assert_close(
            loglik[b : b + 1], one.log_likelihood(z_b, state.seeker[b : b + 1], state.particles[:, b : b + 1])
        )


def test_the_sensor_type_feature_is_the_episodes_sensor_alone():
    env = _mixed_env(batch=40, prob=0.5, seed=3)
    wrapped = TransformedEnv(env, make_observation_transform(FeaturesConfig(sensor_type=True), env.config))
    td = wrapped.reset()
    assert td["sensor_type"].shape == (40, 1)
    torch.testing.assert_close(td["sensor_type"][:, 0], env._episode.front_back)
    assert 0 < int(env._episode.front_back.sum()) < 40
    out = wrapped.rollout(3, break_when_any_done=False)
    torch.testing.assert_close(out["next", "sensor_type"][..., 0], env._episode.front_back[:, None].expand(40, 3))


def test_the_normal_noise_becomes_a_uniform_for_the_boolean_rows():
    # the boolean sensor is wrong where the uniform is >= p_correct: a share 1 - p of the draws
    noise = torch.randn(20000, generator=torch.Generator().manual_seed(0))
    uniform = 0.5 * (1.0 + torch.erf(noise / math.sqrt(2.0)))
    wrong = float((uniform >= 0.9).double().mean())
    assert abs(wrong - 0.1) < 4 * math.sqrt(0.1 * 0.9 / 20000)
    assert abs(float(uniform.mean()) - 0.5) < 4 * math.sqrt(1 / 12 / 20000)


def test_a_snapshot_from_before_the_sensor_mix_resumes_with_the_bearing_sensor():
    env = _env(batch=6)
    env.reset()
    snapshot = env.get_resume_snapshot()
    snapshot["episode_params"] = {"values": snapshot["episode_params"]["values"][:4]}  # the old 4-row layout
    other = _env(batch=6, seed=7)
    other.reset()
    other.restore_resume_snapshot(snapshot)
    torch.testing.assert_close(other._episode.sigma_rad, env._episode.sigma_rad)
    torch.testing.assert_close(other._episode.front_back, torch.zeros(6))


@pytest.mark.parametrize(
    "changes, field",
    [
        (dict(randomize={"sigma": [3, 12]}), "EnvConfig.randomize"),
        (dict(randomize={}), "EnvConfig.randomize"),
        (dict(randomize={"sigma_deg": [12, 3]}), "EnvConfig.randomize.sigma_deg"),
        (dict(randomize={"sigma_deg": [3, 120]}), "EnvConfig.randomize.sigma_deg"),
        (dict(randomize={"target_speed_mps": [1.0]}), "EnvConfig.randomize.target_speed_mps"),
        (dict(randomize={"sigma_deg": [3, 12]}, backend="fused"), "EnvConfig.backend"),
        (dict(randomize={"sigma_deg": [3, 12]}, sensor="front_back"), "EnvConfig.randomize"),
        (dict(randomize={"front_back_prob": [0.5, 0.5]}, sensor="front_back"), "EnvConfig.randomize"),
        (dict(randomize={"front_back_prob": [0.2, 1.5]}), "EnvConfig.randomize.front_back_prob"),
        (dict(randomize={"filter_sigma_ratio": [0.5, 2]}, filter_sigma_deg=5.0), "EnvConfig.filter_sigma_deg"),
        (
            dict(randomize={"sigma_deg": [3, 60], "filter_sigma_ratio": [1, 2]}),
            "EnvConfig.randomize.filter_sigma_ratio",
        ),
        (dict(randomize={"target_speed_mps": [1, 3]}, target_start=[50, 50, 1, 0]), "EnvConfig.target_start"),
        (dict(randomize={"target_speed_mps": [1, 3]}, target_speed_max_mps=2.0), "EnvConfig.target_speed_max_mps"),
    ],
)
def test_bad_ranges_name_the_field_before_any_env_is_built(changes, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        EnvConfig(**changes)


def test_a_randomized_run_trains_records_its_ranges_and_resumes_exactly(tmp_path):
    extra = (
        "env.randomize={sigma_deg: [3, 12], target_speed_mps: [1.0, 2.8]}",
        "task.features.mean_cov=true",
        "task.features.filter_params=true",
        "model.grid_encoder=none",
    )
    straight = OffPolicyTrainer(radio_config("dqn", tmp_path, *extra, name="straight"))
    expected = run_iterations(straight, 4)[2:]
    straight.close()
    saved = (tmp_path / "straight" / "config.yaml").read_text()
    assert "randomize" in saved and "sigma_deg:" in saved and "filter_params: true" in saved
    assert "filter_params" in straight.algo.layout.vector_keys

    killed = OffPolicyTrainer(radio_config("dqn", tmp_path, *extra, name="killed"))
    run_iterations(killed, 2)
    path = killed.save_checkpoint()
    killed.close()
    resumed = OffPolicyTrainer(resume=path)
    try:
        got = run_iterations(resumed, 2)
    finally:
        resumed.close()
    for want, have in zip(expected, got, strict=True):
        keys = [k for k in want if k.startswith(("loss/", "train/")) and k != "train/buffer_size"]
        assert any(k.startswith("loss/") for k in keys)
        assert {k: want[k] for k in keys} == {k: have.get(k) for k in keys}
