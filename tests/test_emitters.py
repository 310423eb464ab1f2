"""Several emitters (``EnvConfig.n_emitters``; docs/model.md, section 9): the rows layout, the
joined step outputs, the planners over the joint objective, the shield and the features.

Statistical checks use fixed seeds and margins of several standard errors (noted at each).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ActionMask, Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs
from train_utils import train_shipped_tiny

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.config import to_dict
from bearingrl.envs import SafetyShield
from bearingrl.envs.features import BeliefMeanCovariance, FeaturesConfig, make_observation_transform
from bearingrl.envs.shield import predicted_collision_mass
from bearingrl.policies.greedy import GreedyPolicy
from bearingrl.policies.mcts import MCTSPolicy
from bearingrl.sim import step_table, summarise
from bearingrl.sim.belief import belief_mean
from bearingrl.sim.emitters import join_near_collision, join_table

SMALL = dict(n_particles=300, bins=20, obs_bins=10, horizon=12)


def _k2(**changes) -> EnvConfig:
    return EnvConfig(**{**SMALL, "n_emitters": 2, **changes})


def _random_steps(env, steps, seed=0):
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(steps):
        td["action"] = torch.randint(0, env.config.n_actions, env.batch_size, generator=gen)
        td = env.step(td)["next"]
    return td


@pytest.mark.parametrize("batch_size", [[], [3]])
@pytest.mark.parametrize("emit_state", [False, True])
def test_check_env_specs_passes_with_two_emitters(batch_size, emit_state):
    env = RadiolocationEnv(_k2(), batch_size=batch_size, seed=0, emit_state=emit_state)
    check_env_specs(env)
    td = env.reset()
    assert td["belief"].shape == (*batch_size, 2, 10, 10)
    if emit_state:
        assert td["state", "particles"].shape == (*batch_size, 2, 300, 4)
        assert td["state", "target"].shape == (*batch_size, 2, 4)
        assert td["state", "seeker"].shape == (*batch_size, 3)


def test_one_emitter_is_the_default_and_leaves_saved_configs_unchanged():
    assert EnvConfig().n_emitters == 1
    assert "n_emitters" not in to_dict(EnvConfig())
    assert to_dict(EnvConfig(n_emitters=3))["n_emitters"] == 3
    a = _random_steps(RadiolocationEnv(EnvConfig(**SMALL), batch_size=[2], seed=4), 5)
    b = _random_steps(RadiolocationEnv(EnvConfig(**SMALL, n_emitters=1), batch_size=[2], seed=4), 5)
    assert torch.equal(a["belief"], b["belief"]) and torch.equal(a["reward"], b["reward"])


@pytest.mark.parametrize("backend", ["eager", "fused"])
def test_an_envs_emitter_rows_share_one_seeker_bit_for_bit_and_have_their_own_targets(backend):
    env = RadiolocationEnv(_k2(n_emitters=3, backend=backend), batch_size=[4], seed=2, emit_state=True)
    td = _random_steps(env, 8)
    rows = env.sim_state.seeker.view(4, 3, 3)
    assert torch.equal(rows[:, 1], rows[:, 0]) and torch.equal(rows[:, 2], rows[:, 0])
    assert torch.equal(td["state", "seeker"], rows[:, 0])
    targets = td["state", "target"]
    assert not torch.equal(targets[:, 0], targets[:, 1])


def test_the_step_outputs_are_the_means_over_emitters_and_a_near_collision_is_any_emitter():
    cfg = _k2(safe_distance_m=60.0)  # a wide d, so that near collisions happen in a short run
    env = RadiolocationEnv(cfg, batch_size=[6], seed=1, emit_state=True)
    gen = torch.Generator().manual_seed(0)
    td, seen_near = env.reset(), []
    for _ in range(10):
        td["action"] = torch.randint(0, cfg.n_actions, (6,), generator=gen)
        td = env.step(td)["next"]
        state = env.sim_state
        summary = summarise(state, env.simulator.params)
        rows = step_table(state, summary, env.simulator.params).view(6, 2, -1)
        torch.testing.assert_close(td["reward"][:, 0], rows[:, :, 5].mean(1))
        torch.testing.assert_close(td["reward_terms", "entropy"][:, 0], rows[:, :, 0].mean(1))
        torch.testing.assert_close(td["reward_terms", "collision"][:, 0], rows[:, :, 2].mean(1))
        # each emitter's error is its own belief mean against its own target
        mean = belief_mean(td["state", "particles"].reshape(12, -1, 4).permute(2, 0, 1))
        own = (mean[:, :2] - td["state", "target"].reshape(12, 4)[:, :2]).norm(dim=-1).view(6, 2)
        torch.testing.assert_close(td["info", "tracking_error_emitters"], own, rtol=1e-4, atol=1e-3)
        torch.testing.assert_close(td["info", "tracking_error"][:, 0], own.mean(1), rtol=1e-4, atol=1e-3)
        true_d = (state.target[:, :2] - state.seeker[:, :2]).norm(dim=-1).view(6, 2)
        assert torch.equal(td["info", "near_collision"][:, 0], (true_d < 60.0).any(1))
        seen_near.append((true_d < 60.0).any(1) & ~(true_d < 60.0).all(1))
    assert bool(torch.stack(seen_near).any())  # the any-rule was exercised where the emitters disagree


def test_joining_is_the_identity_for_one_emitter():
    table = torch.rand(5, 10)
    near = torch.rand(5) < 0.5
    assert join_table(table, 1) is table and join_near_collision(near, 1) is near


def test_a_partial_reset_restarts_every_emitter_of_the_masked_env_only():
    env = RadiolocationEnv(_k2(), batch_size=[3], seed=0, emit_state=True)
    td = _random_steps(env, 4)
    before = env.sim_state.target.clone()
    td["_reset"] = torch.tensor([[False], [True], [False]])
    env.reset(td)
    after = env.sim_state.target.view(3, 2, 4)
    assert torch.equal(after[0], before.view(3, 2, 4)[0]) and torch.equal(after[2], before.view(3, 2, 4)[2])
    assert not torch.equal(after[1], before.view(3, 2, 4)[1])
    assert env.step_counts.tolist() == [4, 0, 4]


def test_a_resume_snapshot_continues_a_two_emitter_episode_exactly():
    env = RadiolocationEnv(_k2(), batch_size=[2], seed=3)
    _random_steps(env, 3)
    snap = env.get_resume_snapshot()
    twin = RadiolocationEnv(_k2(), batch_size=[2], seed=99)
    twin.reset()
    twin.restore_resume_snapshot(snap)
    action = torch.tensor([3, 7])
    a = env.step(TensorDict({"action": action}, batch_size=[2]))
    b = twin.step(TensorDict({"action": action}, batch_size=[2]))
    assert torch.equal(a["next", "belief"], b["next", "belief"])
    assert torch.equal(env.sim_state.target, twin.sim_state.target)


def test_greedy_over_the_joint_objective_tracks_the_emitters_better_than_random():
    cfg = EnvConfig(n_emitters=2, backend="fused")  # 2,000 particles: with a few hundred the filter starves
    env = RadiolocationEnv(cfg, batch_size=[32], seed=5, emit_state=True)
    greedy = GreedyPolicy(cfg, seed=0)

    def run(act):
        env.set_seed(5)
        td, errors = env.reset(), []
        gen = torch.Generator().manual_seed(1)
        for t in range(cfg.horizon):
            td = env.step(act(td, gen))["next"]
            if t >= 20:  # after the evaluation's burn-in
                errors.append(td["info", "tracking_error"][:, 0])
        return torch.stack(errors).mean(0)  # [32]: each env's mean over emitters and steps

    planned = run(lambda td, gen: greedy(td))
    random = run(lambda td, gen: td.set("action", torch.randint(0, cfg.n_actions, (32,), generator=gen)))
    diff = (planned - random).double()  # paired: the same episodes' starts and noise
    assert diff.mean() + 3 * diff.std() / 32**0.5 < 0, (planned.mean(), random.mean())


def test_a_tree_step_keeps_each_emitters_particles_in_its_own_block_and_averages_the_reward():
    cfg = _k2()
    tree = MCTSPolicy(cfg, iterations=4, depth=2, particles=50, seed=0)
    gen = torch.Generator().manual_seed(0)
    left = torch.stack((torch.rand(3, 50, generator=gen) * 40 + 20, torch.rand(3, 50, generator=gen) * 40 + 20))
    right = left + 120.0
    velocity = torch.zeros(2, 3, 50)
    node = torch.cat((torch.cat((left, velocity)), torch.cat((right, velocity))), -1)  # [4, 3, 2 * 50]
    seeker = torch.tensor([[100.0, 100.0, 0.0]]).expand(3, 3).contiguous()
    child, moved, reward = tree.simulate(node, seeker, torch.tensor([0, 6, 24]))
    assert child.shape == (4, 3, 100) and reward.shape == (3,)
    assert bool((child[:2, :, :50] < 70.0).all()) and bool((child[:2, :, 50:] > 130.0).all())
    one = MCTSPolicy(EnvConfig(**SMALL), iterations=4, depth=2, particles=50, seed=0)
    rewards = [one.simulate(node[:, :, 50 * k : 50 * k + 50], seeker, torch.tensor([0, 6, 24]))[2] for k in range(2)]
    # each emitter's reward is in eq. 10's range and the joint one lies between them (their mean)
    low, high = torch.minimum(*rewards), torch.maximum(*rewards)
    assert bool(((reward >= low - 0.05) & (reward <= high + 0.05)).all())
    chosen = tree(_random_steps(RadiolocationEnv(cfg, batch_size=[2], seed=0, emit_state=True), 2))["action"]
    assert chosen.shape == (2,) and bool(((chosen >= 0) & (chosen < cfg.n_actions)).all())


def test_greedy_scores_an_action_by_the_mean_of_each_emitters_expected_reward():
    cfg = _k2()
    env = RadiolocationEnv(cfg, batch_size=[3], seed=0, emit_state=True)
    td = _random_steps(env, 3)
    greedy = GreedyPolicy(cfg, samples=8, seed=11)
    p, w, s = td["state", "particles"], td["state", "weights"], td["state", "seeker"]
    joint = greedy.joint_rewards(p, w, s)
    greedy.set_seed(11)
    rows = greedy.expected_rewards(p.reshape(6, -1, 4), w.reshape(6, -1), s.repeat_interleave(2, 0))
    torch.testing.assert_close(joint, rows.view(3, 2, -1).mean(1))
    chosen = greedy.set_seed(11) or greedy(td.clone())["action"]
    assert torch.equal(chosen, joint.argmax(-1))


def test_the_shield_bounds_the_expected_number_of_emitters_within_d_for_every_executed_action():
    cfg = _k2(horizon=20)
    base = RadiolocationEnv(cfg, batch_size=[6], seed=0, emit_state=True)
    shield = SafetyShield(cfg, threshold=0.02, mask_key="action_mask")
    env = TransformedEnv(base, Compose(shield, ActionMask()))
    td = env.reset()
    velocities = shield.unit_directions * cfg.seeker_speed_mps
    for _ in range(12):
        td = env.rand_action(td)
        p, w, s = td["state", "particles"], td["state", "weights"], td["state", "seeker"]
        per_emitter = torch.stack(
            [predicted_collision_mass(p[:, k], w[:, k], s, velocities.expand(6, -1, -1), cfg) for k in range(2)]
        ).sum(0)  # [6, A]
        chosen = per_emitter.gather(1, td["action"][:, None])[:, 0]
        any_safe = (per_emitter <= 0.02).any(-1)
        assert bool((chosen[any_safe] <= 0.02 + 1e-6).all())
        td = env.step(td)["next"]


def test_belief_features_stack_each_emitters_eleven_and_unsupported_features_are_refused():
    cfg = _k2()
    env = TransformedEnv(RadiolocationEnv(cfg, batch_size=[2], seed=0, emit_state=True), BeliefMeanCovariance(cfg))
    td = _random_steps(env, 3)
    assert td["belief_features"].shape == (2, 22)
    one = EnvConfig(**SMALL)
    single = BeliefMeanCovariance(one)
    for k in range(2):
        view = td.select("seeker").clone()
        view["state", "particles"] = td["state", "particles"][:, k]
        view["state", "weights"] = td["state", "weights"][:, k]
        alone = single._call(view)["belief_features"]
        torch.testing.assert_close(alone, td["belief_features"][:, 11 * k : 11 * k + 11])
    for name, value in (("egocentric", True), ("particle_set", 16), ("frame_stack", 2)):
        with pytest.raises(ValueError, match=f"FeaturesConfig.{name} must be"):
            make_observation_transform(FeaturesConfig(**{name: value}), cfg)


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"n_emitters": 0}, "EnvConfig.n_emitters"),
        ({"n_emitters": 5}, "EnvConfig.n_emitters"),
        ({"n_emitters": 2, "target_start": [50.0, 50.0, 0.0, 0.0]}, "EnvConfig.target_start"),
        ({"n_emitters": 2, "randomize": {"sigma_deg": [2.0, 8.0]}}, "EnvConfig.randomize"),
    ],
)
def test_bad_emitter_settings_are_refused_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        EnvConfig(**changes)


def test_the_tree_and_pvnet_refuse_a_one_belief_network_with_several_emitters(tmp_path):
    from bearingrl.policies.policy_value import NetworkPolicy

    with pytest.raises(ValueError, match="MCTSPolicy.net reads one belief"):
        MCTSPolicy(_k2(), net=str(tmp_path / "net.pt"))
    with pytest.raises(ValueError, match="pvnet reads one belief; the env has n_emitters=2"):
        NetworkPolicy(_k2(), file=str(tmp_path / "net.pt"))


def test_the_gymnasium_door_stacks_the_beliefs_and_sizes_the_features_by_k():
    import gymnasium

    import bearingrl  # noqa: F401  (registers the env)

    env = gymnasium.make("bearingrl/Radiolocation-v0", n_emitters=3, mean_cov=True, n_particles=200)
    try:
        obs, _ = env.reset(seed=0)
        assert env.observation_space["belief"].shape == (3, 25, 25) and obs["belief"].shape == (3, 25, 25)
        assert obs["belief_features"].shape == (33,)
        assert env.observation_space.contains(env.step(env.action_space.sample())[0])
    finally:
        env.close()


def test_the_privileged_orbit_circles_the_emitter_tracked_worst():
    from bearingrl.policies.orbit import OrbitReference

    cfg = _k2()
    env = RadiolocationEnv(cfg, batch_size=[4], seed=0, emit_state=True)
    td = _random_steps(env, 3)
    errors = td["info", "tracking_error_emitters"]
    worst = errors.argmax(-1)
    chosen = OrbitReference(cfg, radius_m=22.0)(td.clone())["action"]
    single = td.clone()
    single["state", "target"] = td["state", "target"][torch.arange(4), worst]
    one = OrbitReference(EnvConfig(**SMALL), radius_m=22.0)(single.exclude(("info", "tracking_error_emitters")))
    assert torch.equal(chosen, one["action"])
    errors_swapped = td.clone()
    errors_swapped["info", "tracking_error_emitters"] = errors.flip(-1)
    other = OrbitReference(cfg, radius_m=22.0)(errors_swapped)["action"]
    assert not torch.equal(other, chosen)  # the other emitter's circle: another heading somewhere


def test_an_evaluation_of_a_two_emitter_set_scores_the_mean_over_emitters_and_records_the_episode():
    from bearingrl.evaluation import evaluate, load_eval_set

    eval_set = load_eval_set("v2val_two_targets", {"n_particles": 300}).with_overrides(episodes=4, chunk_size=2)
    result = evaluate("greedy", eval_set, record_episode=True)
    errors = result.records.tracking_error_m  # [episodes, steps], the env's mean over emitters
    assert errors.shape == (4, eval_set.env.horizon) and np.isfinite(errors).all()
    assert np.isnan(result.records.pcrb_position_mse).all()  # the bearing PCRB is one emitter's
    assert result.episode["frames"][0]["particles"].shape == (300, 4)  # the first emitter's belief


def test_a_policy_trained_with_two_emitters_is_refused_in_a_one_emitter_world_naming_both(tmp_path):
    from bearingrl.evaluation.policy_spec import PolicyError, parse_policy_spec, prepare_policy

    run = train_shipped_tiny("sac_entropy_shield_two_targets", tmp_path / "runs", "k2")
    spec = parse_policy_spec(str(run))
    assert prepare_policy(spec, EnvConfig(n_particles=100, n_emitters=2)).env_config.n_emitters == 2
    with pytest.raises(PolicyError, match="trained with n_emitters=2, the world has n_emitters=1"):
        prepare_policy(spec, EnvConfig(n_particles=100))
