"""DQN, DDPG, TD3 and SAC: they build from the env's specs, train, and compute the targets they should."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type
from train_utils import gym_config, radio_config, run_iterations

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.algorithms import (
    ALGORITHMS,
    DQN,
    SAC,
    TD3,
    DQNConfig,
    ModelConfig,
    ObservationLayout,
    SACConfig,
    TD3Config,
)
from bearingrl.algorithms.networks import ObservationNet
from bearingrl.envs.features import (
    FEATURE_NAMES,
    EgocentricBelief,
    FeaturesConfig,
    make_observation_transform,
    mean_cov_features,
    observation_keys,
)
from bearingrl.training.trainer import OffPolicyTrainer

SMALL_ENV = dict(n_particles=200, bins=20, obs_bins=10, horizon=10)


def _finite_losses(metrics: list[dict[str, float]]) -> dict[str, float]:
    losses = {k: v for m in metrics for k, v in m.items() if k.startswith("loss/")}
    assert losses, "no gradient update ran"
    assert all(math.isfinite(v) for v in losses.values()), losses
    return losses


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_two_collector_iterations_on_the_radiolocation_env_give_finite_losses(algo, tmp_path):
    trainer = OffPolicyTrainer(radio_config(algo, tmp_path))
    try:
        metrics = run_iterations(trainer, 2)
    finally:
        trainer.close()
    losses = _finite_losses(metrics)
    assert ("loss/loss_actor" in losses) == (algo != "dqn")
    assert trainer.frames == 64
    assert math.isfinite(metrics[-1]["train/exploration"])


@pytest.mark.parametrize(
    "extra",
    [
        ["model.grid_encoder=mlp"],
        ["task.features.egocentric=true", "task.features.frame_stack=3", "task.features.mean_cov=false"],
        ["algo.noise=ou", "buffer.prioritized=true"],
        ["model.grid_encoder=none", "task.features.mean_cov=true", "task.reward_loc=2.5", "task.reward_scale=4.0"],
        ["model.grid_encoder=set", "task.features.particle_set=8", "model.set_hidden=[8]"],
    ],
    ids=["mlp-encoder", "egocentric-framestack", "ou-noise-prioritized", "no-grid-affine-reward", "particle-set"],
)
@pytest.mark.parametrize("algo", ["dqn", "td3"])
def test_encoders_features_and_options_train(algo, extra, tmp_path):
    if algo == "dqn" and "algo.noise=ou" in extra:
        extra = ["buffer.prioritized=true", "algo.double_dqn=false", "algo.target_update=soft"]
    trainer = OffPolicyTrainer(radio_config(algo, tmp_path, *extra))
    try:
        _finite_losses(run_iterations(trainer, 2))
    finally:
        trainer.close()


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_the_same_code_trains_on_pendulum_or_cartpole(algo, tmp_path):
    trainer = OffPolicyTrainer(gym_config(algo, tmp_path))
    try:
        _finite_losses(run_iterations(trainer, 2))
        assert trainer.algo.layout.grid_key is None and trainer.algo.layout.vector_keys == ("observation",)
    finally:
        trainer.close()


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_an_algorithm_refuses_the_other_action_space(algo):
    other = "continuous" if ALGORITHMS[algo].action_space == "discrete" else "discrete"
    env = RadiolocationEnv(EnvConfig(action_space=other, **SMALL_ENV), batch_size=[2])
    layout = ObservationLayout.from_spec(env.observation_spec_unbatched, "belief", ["seeker"])
    cls = ALGORITHMS[algo]
    with pytest.raises(ValueError, match="action space"):
        cls(cls.config_class(), ModelConfig(), layout, env.action_spec_unbatched)


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_updates_reach_the_collection_policy(algo, tmp_path):
    """The loss's parameters are the policy's own: an update changes what the collector runs."""
    trainer = OffPolicyTrainer(radio_config(algo, tmp_path))
    try:
        before = [p.detach().clone() for p in trainer.algo.policy.parameters()]
        run_iterations(trainer, 2)
        after = list(trainer.algo.policy.parameters())
        assert any(not torch.equal(a, b) for a, b in zip(after, before))
    finally:
        trainer.close()


# --------------------------------------------------------------------------- reference targets


def _net(module) -> ObservationNet:
    return next(m for m in module.modules() if isinstance(m, ObservationNet))


def _batch(env, policy, steps: int = 4) -> TensorDict:
    with torch.no_grad():
        return env.rollout(steps, policy).reshape(-1)


def _env(action_space: str, b: int = 4):
    cfg = EnvConfig(action_space=action_space, **SMALL_ENV)
    return TransformedEnv(RadiolocationEnv(cfg, batch_size=[b], seed=3), InitTracker())


def _perturb(params) -> None:
    """Make online and target networks differ (they start equal)."""
    gen = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for p in params.values(True, True):
            p.add_(0.1 * torch.randn(p.shape, generator=gen))


@pytest.mark.parametrize("double_dqn", [False, True], ids=["dqn", "double-dqn"])
def test_dqn_target_computed_by_hand_equals_torchrl_loss(double_dqn):
    """y = r + gamma (1 - terminated) Q_target(s', a*), a* = argmax Q_target (DQN) or argmax Q_online (double)."""
    env = _env("discrete")
    layout = ObservationLayout.from_spec(env.observation_spec_unbatched, "belief", ["seeker"])
    gamma = 0.9
    algo = DQN(
        DQNConfig(gamma=gamma, double_dqn=double_dqn),
        ModelConfig(hidden=[16], embedding_dim=8),
        layout,
        env.action_spec_unbatched,
    )
    batch = _batch(env, algo.collection_policy)
    batch["next", "terminated"][:3] = True  # the bootstrap must stop at termination
    batch["next", "truncated"][3:6] = True  # ... but not at a time limit
    batch["next", "done"] = batch["next", "terminated"] | batch["next", "truncated"]
    _perturb(algo.loss.value_network_params)
    net = _net(algo.loss.value_network)
    with torch.no_grad():
        q_online_next = net(batch["next", "belief"], batch["next", "seeker"])
        with algo.loss.target_value_network_params.to_module(algo.loss.value_network):
            q_target_next = net(batch["next", "belief"], batch["next", "seeker"])
        a_star = (q_online_next if double_dqn else q_target_next).argmax(-1, keepdim=True)
        next_value = q_target_next.gather(-1, a_star).squeeze(-1)
        not_terminated = (~batch["next", "terminated"]).squeeze(-1).float()
        target = batch["next", "reward"].squeeze(-1) + gamma * not_terminated * next_value
        pred = net(batch["belief"], batch["seeker"]).gather(-1, batch["action"].unsqueeze(-1)).squeeze(-1)
    out = algo.loss(batch)
    torch.testing.assert_close(batch["td_error"].squeeze(-1), (pred - target).pow(2), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["loss"].detach(), (pred - target).pow(2).mean(), rtol=1e-5, atol=1e-6)


def test_td3_target_computed_by_hand_equals_torchrl_loss():
    """y = r + gamma (1 - terminated) min_i Q_target_i(s', clip(pi_target(s') + clip(eps, -c, c), -1, 1)),
    eps ~ N(0, sigma^2); sigma and c are fractions of the action half-range (1 here)."""
    env = _env("continuous")
    layout = ObservationLayout.from_spec(env.observation_spec_unbatched, "belief", ["seeker"])
    gamma, sigma, clip = 0.95, 0.3, 0.4
    cfg = TD3Config(gamma=gamma, policy_noise=sigma, noise_clip=clip, loss_function="l2")
    algo = TD3(cfg, ModelConfig(hidden=[16], embedding_dim=8), layout, env.action_spec_unbatched)
    batch = _batch(env, algo.collection_policy)
    batch["next", "terminated"][:3] = True
    batch["next", "done"] = batch["next", "terminated"] | batch["next", "truncated"]
    loss = algo.loss
    _perturb(loss.actor_network_params)
    _perturb(loss.qvalue_network_params)
    actor, critic = _net(loss.actor_network), _net(loss.qvalue_network)
    obs_next = (batch["next", "belief"], batch["next", "seeker"])
    torch.manual_seed(11)
    eps = (torch.randn_like(batch["action"]) * sigma).clamp(-clip, clip)  # the loss draws its noise first
    with torch.no_grad():
        with loss.target_actor_network_params.to_module(loss.actor_network):
            next_action = (torch.tanh(actor(*obs_next)) + eps).clamp(-1.0, 1.0)
        q_next = []
        for i in range(cfg.num_qvalue_nets):
            with loss.target_qvalue_network_params[i].to_module(loss.qvalue_network):
                q_next.append(critic(*obs_next, next_action).squeeze(-1))
        not_terminated = (~batch["next", "terminated"]).squeeze(-1).float()
        target = batch["next", "reward"].squeeze(-1) + gamma * not_terminated * torch.stack(q_next).min(0).values
    torch.manual_seed(11)
    _, meta = loss.value_loss(batch)
    torch.testing.assert_close(meta["target_value"], target, rtol=1e-5, atol=1e-5)


def test_td3_updates_the_actor_every_policy_delay_updates():
    env = _env("continuous")
    layout = ObservationLayout.from_spec(env.observation_spec_unbatched, "belief", ["seeker"])
    algo = TD3(TD3Config(policy_delay=3), ModelConfig(hidden=[16], embedding_dim=8), layout, env.action_spec_unbatched)
    batch = _batch(env, algo.collection_policy)
    had_actor = ["loss_actor" in algo.update(batch.clone()) for _ in range(6)]
    assert had_actor == [False, False, True, False, False, True]


def _sac(env, mask_key=None, **cfg):
    layout = ObservationLayout.from_spec(env.observation_spec_unbatched, "belief", ["seeker"])
    return SAC(
        SACConfig(**cfg),
        ModelConfig(hidden=[16], embedding_dim=8),
        layout,
        env.action_spec_unbatched,
        action_mask_key=mask_key,
    )


def test_sac_target_computed_by_hand_equals_torchrl_loss():
    """y = r + gamma (1 - terminated) sum_a pi(a|s') [min_i Q_target_i(s', a) - alpha log pi(a|s')],
    the exact expectation over the discrete actions; td_error = max_i |Q_i(s, a) - y|."""
    env = _env("discrete")
    gamma, alpha = 0.9, 0.3
    algo = _sac(env, gamma=gamma, alpha_init=alpha)
    batch = _batch(env, algo.collection_policy)
    batch["next", "terminated"][:3] = True
    batch["next", "done"] = batch["next", "terminated"] | batch["next", "truncated"]
    loss = algo.loss
    _perturb(loss.actor_network_params)
    _perturb(loss.qvalue_network_params)
    actor, critic = _net(loss.actor_network), _net(loss.qvalue_network)
    obs, obs_next = (batch["belief"], batch["seeker"]), (batch["next", "belief"], batch["next", "seeker"])
    with torch.no_grad():
        log_pi = torch.log_softmax(actor(*obs_next), -1)
        q_next, q_now = [], []
        for i in range(2):
            with loss.target_qvalue_network_params[i].to_module(loss.qvalue_network):
                q_next.append(critic(*obs_next))
            with loss.qvalue_network_params[i].to_module(loss.qvalue_network):
                q_now.append(critic(*obs).gather(-1, batch["action"].unsqueeze(-1)).squeeze(-1))
        soft_value = (log_pi.exp() * (torch.stack(q_next).min(0).values - alpha * log_pi)).sum(-1)
        not_terminated = (~batch["next", "terminated"]).squeeze(-1).float()
        target = batch["next", "reward"].squeeze(-1) + gamma * not_terminated * soft_value
        expected = (torch.stack(q_now) - target).abs().max(0).values
    _, meta = loss.qvalue_loss(batch)
    torch.testing.assert_close(meta["td_error"].squeeze(-1), expected, rtol=1e-5, atol=1e-5)


def test_sac_acts_by_argmax_when_deterministic_and_samples_when_collecting():
    env = _env("discrete")
    algo = _sac(env)
    _perturb(algo.loss.actor_network_params)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = algo.policy(td.clone())
        assert torch.equal(greedy["action"], greedy["logits"].argmax(-1))
        assert torch.equal(algo.collection_policy(td.clone())["action"], greedy["action"])
    torch.manual_seed(0)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        drawn = torch.stack([algo.collection_policy(td.clone())["action"] for _ in range(200)])
    assert len(torch.unique(drawn[:, 0])) > 1  # it explores
    # ... in proportion to the policy: the most likely action of env 0 is drawn most often
    probs = torch.softmax(greedy["logits"][0], -1)
    counts = torch.bincount(drawn[:, 0], minlength=probs.numel()).float() / 200
    assert float((counts - probs).abs().max()) < 0.1


def test_sac_with_the_shield_mask_never_takes_an_unsafe_action_and_its_losses_stay_finite():
    env = _env("discrete")
    algo = _sac(env, mask_key="action_mask")
    n = int(env.action_spec_unbatched.space.n)
    gen = torch.Generator().manual_seed(5)
    batch = _batch(env, lambda td: td.set("action", env.action_spec.rand()))
    for key in ("action_mask", ("next", "action_mask")):
        mask = torch.rand(batch.shape[0], n, generator=gen) < 0.3
        mask[:, 0] = True  # at least one safe action
        batch.set(key, mask)
    _perturb(algo.loss.actor_network_params)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        chosen = algo.policy(batch.clone())["action"]
    assert bool(batch["action_mask"].gather(-1, chosen.unsqueeze(-1)).all())
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for _ in range(20):
            drawn = algo.collection_policy(batch.clone())["action"]
            assert bool(batch["action_mask"].gather(-1, drawn.unsqueeze(-1)).all())
    metrics = algo.update(batch.clone())
    assert all(math.isfinite(v) for v in metrics.values()), metrics


# --------------------------------------------------------------------------- observation features


def test_feature_transforms_pass_check_env_specs():
    cfg = EnvConfig(**SMALL_ENV)
    feats = FeaturesConfig(mean_cov=True, egocentric=True, frame_stack=2)
    env = TransformedEnv(
        RadiolocationEnv(cfg, batch_size=[3], seed=0), Compose(InitTracker(), make_observation_transform(feats, cfg))
    )
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["belief_ego"].shape == (3, 3, 2, 10, 10)
    assert td["belief_features"].shape == (3, 3, 2 * len(FEATURE_NAMES))
    assert observation_keys(feats) == ("belief_ego", ["seeker", "belief_features"])


def test_mean_cov_features_match_a_direct_computation():
    gen = torch.Generator().manual_seed(0)
    particles = torch.rand(2, 500, 4, generator=gen) * torch.tensor([200.0, 200.0, 2.0, 2.0])
    seeker = torch.tensor([[0.5, 0.5, 1.0, 0.0], [0.1, 0.9, 0.0, 1.0]])  # heading east, heading north
    f = mean_cov_features(particles, None, seeker, 200.0, 2.0)
    mean = particles.mean(1)
    std = particles.std(1, unbiased=False)
    torch.testing.assert_close(f[:, 0:2], mean[:, :2] / 200.0)
    torch.testing.assert_close(f[:, 4:6], std[:, :2] / 200.0)
    corr = torch.stack([torch.corrcoef(p[:, :2].T)[0, 1] for p in particles])
    torch.testing.assert_close(f[:, 6], corr, rtol=1e-4, atol=1e-4)
    rel = mean[:, :2] / 200.0 - seeker[:, :2]
    torch.testing.assert_close(f[0, 9:], torch.stack([rel[0, 1], -rel[0, 0]]))  # east = forward, south = right
    torch.testing.assert_close(f[1, 9:], torch.stack([rel[1, 0], rel[1, 1]]))  # north = forward, east = right


@pytest.mark.parametrize(
    "sin_h, cos_h, row, col", [(1.0, 0.0, 6, 4), (0.0, 1.0, 5, 6)], ids=["heading-east", "heading-north"]
)
def test_egocentric_histogram_puts_the_heading_up(sin_h, cos_h, row, col):
    """Mass 0.35 L east (and 0.05 L north) of a seeker at the centre: ahead and slightly left when
    heading east, to the right when heading north. Output cells are 0.2 L wide over [-L, L]."""
    belief = torch.zeros(1, 10, 10)
    belief[0, 5, 8] = 1.0  # centred 0.05 L north and 0.35 L east of the domain centre
    out = EgocentricBelief(10)._call(
        TensorDict({"belief": belief, "seeker": torch.tensor([[0.5, 0.5, sin_h, cos_h]])}, [1])
    )
    ego = out["belief_ego"][0]
    assert float(ego.sum()) == pytest.approx(1.0)
    assert divmod(int(ego.argmax()), 10) == (row, col)


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_without_a_grid_encoder_the_networks_and_buffer_read_only_vector_keys(algo, tmp_path):
    cfg = radio_config(algo, tmp_path, "model.grid_encoder=none", "task.features.mean_cov=true")
    trainer = OffPolicyTrainer(cfg)
    try:
        assert trainer.algo.layout.grid_key is None
        assert trainer.algo.layout.in_keys == ["seeker", "belief_features"]
        assert all(m.encoder is None for m in trainer.algo.loss.modules() if isinstance(m, ObservationNet))
        run_iterations(trainer, 2)
        stored = trainer.buffer.sample(4)
        assert "belief" not in stored.keys() and ("next", "belief") not in stored.keys(True)
    finally:
        trainer.close()


def test_the_deterministic_policy_ignores_exploration():
    env = _env("discrete")
    layout = ObservationLayout.from_spec(env.observation_spec_unbatched, "belief", ["seeker"])
    algo = DQN(DQNConfig(eps_init=1.0), ModelConfig(hidden=[16], embedding_dim=8), layout, env.action_spec_unbatched)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = algo.policy(td.clone())["action"]
        explored = algo.collection_policy(td.clone())["action"]
    assert torch.equal(greedy, explored)


def test_ddpg_and_td3_share_one_actor_critic_base():
    """The actor, its exploration, the two optimiser groups and the noise level are said once."""
    from bearingrl.algorithms.actor_critic import ActorCritic
    from bearingrl.algorithms.ddpg import DDPG
    from bearingrl.algorithms.td3 import TD3

    for cls in (DDPG, TD3):
        assert issubclass(cls, ActorCritic)
        own = set(vars(cls))
        assert not own & {"make_policy", "make_exploration", "parameter_groups", "exploration_level"}, cls


def test_continuous_sac_acts_with_its_squashed_mean_and_explores_by_sampling(tmp_path):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    trainer = OffPolicyTrainer(radio_config("csac", tmp_path))
    try:
        td = trainer.env.reset()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            first = trainer.algo.policy(td.clone())["action"]
            again = trainer.algo.policy(td.clone())["action"]
        assert torch.equal(first, again)  # deterministic: the tanh of the mean, onto the bounds
        loc = trainer.algo.policy(td.clone())["loc"]
        torch.testing.assert_close(first, loc.tanh())  # the action bounds are [-1, 1]
        with set_exploration_type(ExplorationType.RANDOM):
            draws = torch.stack([trainer.algo.collection_policy(td.clone())["action"] for _ in range(8)])
        assert draws.abs().max() <= 1.0 and draws.std(0).min() > 0  # samples, inside the bounds
        assert trainer.algo.exploration_level == pytest.approx(trainer.algo.cfg.alpha_init)
    finally:
        trainer.close()
