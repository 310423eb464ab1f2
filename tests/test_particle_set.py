"""The particle-set observation and its DeepSets encoder: which particles are drawn, in which
frame they are written, and that a network reading them is order-invariant and trains."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv
from train_utils import radio_config, run_iterations

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.algorithms import ModelConfig
from bearingrl.algorithms.networks import SetEncoder
from bearingrl.envs.features import (
    FeaturesConfig,
    make_observation_transform,
    observation_keys,
    particle_set_features,
    systematic_subsample,
)
from bearingrl.training import policy_io
from bearingrl.training.trainer import OffPolicyTrainer


def test_uniform_weights_give_evenly_strided_indices():
    idx = systematic_subsample(None, n_particles=100, m=4, batch=3)
    assert idx.shape == (3, 4)
    assert idx[0].tolist() == [12, 37, 62, 87]
    assert torch.equal(idx[0], idx[2])


def test_each_particle_is_drawn_floor_or_ceil_of_m_times_its_weight():
    # systematic resampling's guarantee: particle i appears floor(M w_i) or ceil(M w_i) times
    gen = torch.Generator().manual_seed(3)
    weights = torch.rand(5, 40, generator=gen).pow(3)
    weights = weights / weights.sum(-1, keepdim=True)
    m = 1000
    idx = systematic_subsample(weights, 40, m, 5)
    counts = torch.zeros(5, 40).scatter_add_(1, idx, torch.ones(5, m))
    expected = m * weights
    assert bool((counts >= expected.floor() - 1e-6).all() and (counts <= expected.ceil() + 1e-6).all())


def test_all_draws_land_on_the_only_weighted_particle():
    weights = torch.zeros(2, 10)
    weights[0, 7] = 1.0
    weights[1, 0] = 1.0
    idx = systematic_subsample(weights, 10, 6, 2)
    assert idx[0].tolist() == [7] * 6 and idx[1].tolist() == [0] * 6


@pytest.mark.parametrize(
    "heading_deg, particle, expected",
    [
        (0.0, (150.0, 100.0, 1.0, 0.0), (0.25, 0.0, 0.5, 0.0)),  # north of a north-facing seeker: ahead
        (90.0, (150.0, 100.0, 1.0, 0.0), (0.0, -0.25, 0.0, -0.5)),  # north of an east-facing one: left
        (90.0, (100.0, 150.0, 0.0, 2.0), (0.25, 0.0, 1.0, 0.0)),  # east of an east-facing one: ahead
    ],
)
def test_particles_are_written_in_the_seekers_frame(heading_deg, particle, expected):
    h = torch.tensor(heading_deg).deg2rad()
    seeker = torch.tensor([[0.5, 0.5, float(h.sin()), float(h.cos())]])  # at the centre of a 200 m domain
    out = particle_set_features(torch.tensor([[particle]]), seeker, domain_size_m=200.0, speed_ref=2.0)
    assert out[0, 0].tolist() == pytest.approx(expected, abs=1e-6)


def _env(m: int, batch: int = 3) -> TransformedEnv:
    cfg = EnvConfig(n_particles=300, bins=20, obs_bins=10, horizon=10)
    features = FeaturesConfig(particle_set=m)
    return TransformedEnv(RadiolocationEnv(cfg, batch_size=[batch], seed=5), make_observation_transform(features, cfg))


def test_the_env_emits_a_set_of_the_filters_own_particles():
    env = _env(16)
    assert observation_keys(FeaturesConfig(particle_set=16))[0] == "particle_set"
    assert tuple(env.observation_spec["particle_set"].shape) == (3, 16, 4)
    td = env.rollout(4, break_when_any_done=False)
    assert td["next", "particle_set"].shape == (3, 4, 16, 4)
    base = env.base_env
    state = base.sim_state
    particles = state.particles.permute(1, 2, 0)  # [B, N, 4]
    weights = None if state.logw is None else torch.softmax(state.logw, -1)
    last = td["next", "particle_set"][:, -1]
    seeker = td["next", "seeker"][:, -1]
    all_feats = particle_set_features(particles, seeker, base.config.domain_size_m, env.transform[0].speed_ref)
    for b in range(3):  # every element is one of that env's particles, seen from its seeker
        dist = (last[b].unsqueeze(1) - all_feats[b].unsqueeze(0)).norm(dim=-1)
        assert float(dist.min(-1).values.max()) < 1e-5
    if weights is None:  # a strided draw of equal-weight particles has the belief's mean offset, roughly
        assert torch.allclose(last.mean(1)[:, :2], all_feats.mean(1)[:, :2], atol=0.05)


def test_the_set_encoder_ignores_the_order_of_the_particles():
    torch.manual_seed(0)
    enc = SetEncoder((12, 4), ModelConfig(grid_encoder="set", set_hidden=[8], embedding_dim=6))
    x = torch.randn(5, 12, 4)
    perm = torch.randperm(12)
    assert enc(x).shape == (5, 6)
    assert torch.allclose(enc(x), enc(x[:, perm]), atol=1e-6)
    assert not torch.allclose(enc(x[:1]), enc(x[1:2]))


@pytest.mark.parametrize(
    "extra, match",
    [
        (["model.grid_encoder=set"], r"model\.grid_encoder='set' reads a particle set.*task\.features\.particle_set"),
        (["task.features.particle_set=8"], r"task\.features\.particle_set=8 needs model\.grid_encoder='set'"),
        (["task.features.particle_set=2000", "model.grid_encoder=set"], r"FeaturesConfig\.particle_set.*\[1, 1024\]"),
        (["task.features.particle_set=-1", "model.grid_encoder=set"], r"FeaturesConfig\.particle_set"),
        (
            ["task.features.particle_set=8", "model.grid_encoder=set", "task.features.egocentric=true"],
            r"egocentric must be false",
        ),
        (
            ["task.features.particle_set=8", "model.grid_encoder=set", "task.features.frame_stack=2"],
            r"needs frame_stack = 1",
        ),
        (["model.set_hidden=[0]"], r"ModelConfig\.set_hidden"),
    ],
)
def test_bad_particle_set_settings_are_refused_naming_the_field(extra, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        radio_config("dqn", tmp_path, *extra)


def test_a_set_encoder_run_is_exported_and_reloaded_to_the_same_actions(tmp_path):
    cfg = radio_config(
        "dqn", tmp_path, "model.grid_encoder=set", "task.features.particle_set=8", "model.set_hidden=[8]"
    )
    trainer = OffPolicyTrainer(cfg)
    try:
        run_iterations(trainer, 2)
        trainer.save_checkpoint()
        assert trainer.algo.layout.grid_key == "particle_set"
        assert trainer.algo.layout.grid_shape == (8, 4)
    finally:
        trainer.close()
    out = policy_io.export_policy(trainer.run_dir, tmp_path / "policy.pt")
    loaded = policy_io.load_policy(out)
    env = TransformedEnv(RadiolocationEnv(cfg.env, batch_size=[4], seed=9), loaded.make_transform())
    td = env.reset()
    with torch.no_grad():
        a1 = loaded.policy(td.clone())["action"]
        a2 = trainer.algo.policy(td.clone())["action"]
    assert torch.equal(a1, a2)
