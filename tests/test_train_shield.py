"""The safety shield during training (``task.shield``): mask mode for DQN, replace mode for any
learner, the setting in the run's config and in the exported policy, bad values refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictSequential
from train_utils import built_in_config, gym_config, radio_config, run_iterations

from bearingrl.config import EnvConfig, save_config
from bearingrl.envs.shield import MASK_KEY, SafetyShield, ShieldActions, ShieldConfig
from bearingrl.evaluation.evaluator import make_eval_env
from bearingrl.evaluation.policy_spec import prepare_policy
from bearingrl.training import policy_io
from bearingrl.training.config import config_from_saved, config_to_dict, load_train_config, resumed_config
from bearingrl.training.trainer import OffPolicyTrainer

# threshold 0: any predicted mass near the moved seeker makes an action unsafe, so the tiny
# runs (200 particles in a small world) meet unsafe actions in most batches
MASK = ("task.shield.enabled=true", "task.shield.mode=mask", "task.shield.threshold=0.0")
REPLACE = ("task.shield.enabled=true", "task.shield.mode=replace", "task.shield.threshold=0.0")


def _env_shield(env) -> SafetyShield:
    (shield,) = [t for t in env.transform.transforms if isinstance(t, SafetyShield)]
    return shield


def _state(batch):
    n = batch["state", "weights"].shape[-1]
    return (
        batch["state", "particles"].reshape(-1, n, 4),
        batch["state", "weights"].reshape(-1, n),
        batch["state", "seeker"].reshape(-1, 3),
    )


def test_dqn_with_the_mask_collects_only_actions_the_mask_allows_and_learns_finite_losses(tmp_path):
    cfg = radio_config("dqn", tmp_path, *MASK, "collector.init_random_frames=32")
    trainer = OffPolicyTrainer(cfg)
    shield = _env_shield(trainer.env)
    assert shield.mask_key == MASK_KEY and trainer.env.base_env.emit_state
    batches, metrics = [], []
    collector = iter(trainer.collector)
    for _ in range(4):  # the warm-up random batch, then three from the epsilon-greedy policy
        batches.append(next(collector))
        metrics.append(trainer.train_on_batch(batches[-1]))
    stored = trainer.buffer.storage.get(torch.arange(len(trainer.buffer)))
    trainer.close()
    assert bool(stored[MASK_KEY].gather(-1, stored["action"][:, None]).all())  # what the loss learns from
    excluded = 0
    for batch in batches:
        mask = batch[MASK_KEY].reshape(-1, cfg.env.n_actions)
        action = batch["action"].reshape(-1)
        assert bool(mask.gather(-1, action[:, None]).all()), "a collected action the mask forbids"
        # the recorded mask is the shield's own, from the particles of the same step
        assert torch.equal(mask, shield.safe_mask(*_state(batch)))
        assert torch.equal(batch["next", MASK_KEY].reshape(mask.shape), shield.safe_mask(*_state(batch["next"])))
        excluded += int((~mask).sum())
    assert excluded > 0  # the mask did forbid actions, so the check above could fail
    losses = [m["loss/loss_value"] for m in metrics if "loss/loss_value" in m]
    assert losses and all(torch.isfinite(torch.tensor(losses)))


def test_the_masked_q_policy_and_its_exploration_never_pick_a_forbidden_action(tmp_path):
    cfg = radio_config("dqn", tmp_path, *MASK, "algo.eps_init=0.5", "algo.eps_end=0.5")
    trainer = OffPolicyTrainer(cfg)
    td = trainer.env.reset()
    mask = torch.zeros_like(td[MASK_KEY])
    mask[:, 2] = True  # one allowed action per env: greedy and random choices must both be it
    mask[0, 5] = True
    td.set(MASK_KEY, mask)
    for policy in (trainer.algo.policy, trainer.algo.collection_policy):
        for _ in range(20):
            action = policy(td.clone())["action"]
            assert bool(mask.gather(-1, action[:, None]).all())
    trainer.close()


@pytest.mark.parametrize("algo", ["dqn", "td3", "csac"])
def test_in_replace_mode_the_collected_action_is_the_executed_one(algo, tmp_path):
    cfg = radio_config(algo, tmp_path, *REPLACE)
    trainer = OffPolicyTrainer(cfg)
    env_shield = _env_shield(trainer.env)
    assert any(isinstance(m, ShieldActions) for m in trainer.collector.policy.modules())
    policy_shields = [m for m in trainer.collector.policy.modules() if isinstance(m, SafetyShield)]
    collector = iter(trainer.collector)
    batches = [next(collector) for _ in range(3)]
    trainer.close()
    replaced = env_shield.interventions + sum(s.interventions for s in policy_shields)
    assert replaced > 0  # the shield had work to do
    for batch in batches:
        flat = batch["action"].reshape(-1) if algo == "dqn" else batch["action"].reshape(-1, 2)
        shielded, _ = env_shield.shield(*_state(batch), flat)
        # the env's shield would execute the recorded action (a fixed point of the rule); the
        # move away from the belief mean is recomputed over another batch shape: float32 sums
        # in another order, so continuous actions agree to 1e-5
        if algo == "dqn":
            assert torch.equal(shielded, flat)
        else:
            torch.testing.assert_close(shielded, flat, rtol=0.0, atol=1e-5)


def test_the_shield_setting_round_trips_through_the_saved_config(tmp_path):
    cfg = radio_config("dqn", tmp_path, *MASK, "task.shield.safe_distance_m=12.5")
    assert cfg.task.shield == ShieldConfig(enabled=True, mode="mask", threshold=0.0, distance_m=12.5)
    assert config_from_saved(config_to_dict(cfg)) == cfg
    path = tmp_path / "cfg.yaml"
    save_config(cfg, path)
    assert load_train_config("dqn", path) == cfg
    assert built_in_config("dqn", []).task.shield.enabled is False  # off unless asked for


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("task.shield.threshold=1.0", "ShieldConfig.threshold"),
        ("task.shield.threshold=-0.1", "ShieldConfig.threshold"),
        ("task.shield.threshold=yes", "ShieldConfig.threshold"),
        ("task.shield.mode=block", "ShieldConfig.mode"),
        ("task.shield.enabled=3", "ShieldConfig.enabled"),
        ("task.shield.distance_m=0", "ShieldConfig.distance_m"),
        ("task.shield.distance_m=100000.0", "task.shield.distance_m"),
        ("task.shield.radius=3", "radius"),
    ],
)
def test_bad_shield_values_are_refused_naming_the_field(override, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        built_in_config("dqn", ["task.shield.enabled=true", override])


def test_the_mask_with_a_continuous_learner_and_the_shield_on_gym_tasks_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"task\.shield\.mode='mask' needs a discrete-action algorithm"):
        radio_config("td3", tmp_path, *MASK)
    with pytest.raises(ValueError, match=r"task\.shield\.enabled=true applies to the radiolocation task only"):
        gym_config("dqn", tmp_path, "task.shield.enabled=true")


@pytest.mark.parametrize("extra", [MASK, REPLACE])
def test_a_shielded_runs_policy_is_loaded_and_evaluated_with_the_same_shield(extra, tmp_path):
    cfg = radio_config("dqn", tmp_path, *extra, "task.shield.safe_distance_m=12.0")
    trainer = OffPolicyTrainer(cfg)
    run_iterations(trainer, 2)
    trainer.save_checkpoint()
    trainer.close()
    out = policy_io.export_policy(trainer.run_dir, tmp_path / "policy.pt")
    for source in (trainer.run_dir, out):
        loaded = policy_io.load_policy(source)
        assert loaded.needs_state and loaded.config.task.shield == cfg.task.shield
        (shield,) = [t for t in loaded.make_transform().transforms if isinstance(t, SafetyShield)]
        assert shield.threshold == 0.0 and shield.config.safe_distance_m == 12.0
        assert shield.mask_key == (MASK_KEY if "task.shield.mode=mask" in extra else None)
        prepared = prepare_policy(str(source), cfg.env)
        assert prepared.needs_state and "shield" in prepared.description
        env, _ = make_eval_env(prepared, batch=3, seed=4)
        rollout = env.rollout(5, prepared.make_module(0))
        assert _env_shield(env).decisions == 3 * 5  # the shield judged every evaluation step
        if shield.mask_key is not None:  # the greedy action keeps to the mask at evaluation too
            mask = rollout[MASK_KEY].reshape(-1, cfg.env.n_actions)
            assert bool(mask.gather(-1, rollout["action"].reshape(-1, 1)).all())


def test_an_unshielded_run_exports_a_policy_without_a_shield(tmp_path):
    cfg = radio_config("dqn", tmp_path)
    trainer = OffPolicyTrainer(cfg)
    run_iterations(trainer, 1)
    trainer.save_checkpoint()
    trainer.close()
    loaded = policy_io.load_policy(trainer.run_dir)
    assert not loaded.needs_state
    assert not isinstance(trainer.collector.policy, TensorDictSequential) or not any(
        isinstance(m, ShieldActions) for m in trainer.collector.policy.modules()
    )
    parts = getattr(loaded.make_transform(), "transforms", [])
    assert not any(isinstance(t, SafetyShield) for t in parts)


def sensor_noise_policy_file(folder) -> str:
    """An (untrained) exported policy of the sensor-and-noise config, whose features read the
    env below them (``"sensor_type"``: ``FilterParameters``)."""
    cfg = load_train_config("sac", "sac_entropy_shield_sensor_noise")
    weights = policy_io.build_policy(cfg).state_dict()
    return str(policy_io.write_policy_file(folder / "sensor_noise.pt", config_to_dict(cfg), weights, "sensor_noise", 0))


@pytest.mark.parametrize("kind", ["env-reading-features", "plain"])
def test_a_shield_over_a_shielded_learner_runs_and_only_removes_unsafe_actions(kind, tmp_path):
    """``<spec>+shield``: a stricter shield on top of the policy's own. The sensor-noise
    config's features read the env below them (``FilterParameters``), which a transform inside
    a nested ``Compose`` could not reach; with the outer shield at a threshold of 1 (nothing is
    unsafe) the episodes are the policy's own, step for step."""
    from bearingrl.evaluation.evaluator import evaluate

    spec = (
        sensor_noise_policy_file(tmp_path) if kind == "env-reading-features" else "pretrained:sac_entropy_shield_avg5"
    )
    world = EnvConfig(n_particles=300, horizon=12, backend="fused")
    alone = evaluate(spec, world, episodes=4, seed=3, chunk_size=4, record_episode=False)
    loose = evaluate(f"{spec}+shield:threshold=0.999", world, episodes=4, seed=3, chunk_size=4, record_episode=False)
    strict = evaluate(
        f"{spec}+shield:threshold=0.001:d=25", world, episodes=4, seed=3, chunk_size=4, record_episode=False
    )
    np.testing.assert_array_equal(loose.records.tracking_error_m, alone.records.tracking_error_m)
    assert strict.records.tracking_error_m.shape == alone.records.tracking_error_m.shape


def test_configs_and_policy_files_that_name_the_shields_distance_safe_distance_m_still_load(tmp_path):
    new = load_train_config("sac", "sac_entropy_shield")
    assert new.task.shield.distance_m == 18.0
    saved = config_to_dict(new)
    saved["task"]["shield"] = {
        ("safe_distance_m" if k == "distance_m" else k): v for k, v in saved["task"]["shield"].items()
    }
    assert "distance_m" not in saved["task"]["shield"]
    assert config_from_saved(saved) == new  # a policy file written before the rename
    # a user's delta with the old name over a shipped file with the new one, and an override
    delta = tmp_path / "mine.yaml"
    delta.write_text("base: sac_entropy_shield\ntask:\n  shield:\n    safe_distance_m: 21.0\n", encoding="utf-8")
    assert load_train_config("sac", delta).task.shield.distance_m == 21.0
    assert (
        load_train_config("sac", "sac_entropy_shield", ["task.shield.safe_distance_m=22"]).task.shield.distance_m == 22
    )
    assert resumed_config(saved, ["task.shield.distance_m=18.0"]) == new  # restating, in the new name
    both = tmp_path / "both.yaml"
    both.write_text("task:\n  shield:\n    safe_distance_m: 21.0\n    distance_m: 21.0\n", encoding="utf-8")
    with pytest.raises(ValueError, match="give distance_m only"):
        load_train_config("sac", both)
    assert new.env.safe_distance_m == 15.0  # the world's d keeps its name: the reward's and the metrics'


PROJECT = (
    "task.shield.enabled=true",
    "task.shield.mode=project",
    "task.shield.threshold=0.0",
    "model.extra_keys=[action_mask]",
)


def test_in_project_mode_the_buffer_holds_executed_actions_and_the_safe_headings_and_the_critics_see_what_runs(
    tmp_path,
):
    cfg = radio_config("csac", tmp_path, *PROJECT, "collector.init_random_frames=32")
    trainer = OffPolicyTrainer(cfg)
    shield = _env_shield(trainer.env)
    assert shield.mask_key == MASK_KEY and trainer.algo.action_mask_key == MASK_KEY
    assert any(isinstance(m, ShieldActions) for m in trainer.collector.policy.modules())
    collector = iter(trainer.collector)
    batches, metrics = [], []
    for _ in range(3):
        batches.append(next(collector))
        metrics.append(trainer.train_on_batch(batches[-1]))
    stored = trainer.buffer.storage.get(torch.arange(len(trainer.buffer)))
    trainer.close()
    assert stored[MASK_KEY].shape[-1] == cfg.env.n_headings + 1  # the loss reads the recorded headings
    for batch in batches:
        mask = batch[MASK_KEY].reshape(-1, cfg.env.n_headings + 1)
        assert torch.equal(mask, shield.safe_mask(*_state(batch)))
        flat = batch["action"].reshape(-1, 2)
        shielded, _ = shield.shield(*_state(batch), flat)
        torch.testing.assert_close(shielded, flat, rtol=0.0, atol=1e-5)  # the recorded action is the executed one
    assert all(np.isfinite(m["loss/loss_qvalue"]) for m in metrics if "loss/loss_qvalue" in m)
    # the critics read an action through its projection onto the recorded safe set, straight through
    from bearingrl.envs.shield import safe_projection

    critic = trainer.algo.loss.qvalue_network
    state = stored[:64].clone()
    action = (torch.rand(64, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1).requires_grad_(True)
    target = safe_projection(action.detach(), state[MASK_KEY])
    moved = (target != action.detach()).any(-1)
    assert bool(moved.any()) and not bool(moved.all())  # some proposals the shield replaces, some it keeps
    with trainer.algo.loss.qvalue_network_params[0].to_module(critic):
        value = critic(state.clone().set("action", action))["state_action_value"]
        projected = critic(state.clone().set("action", target))["state_action_value"]
    torch.testing.assert_close(value, projected)
    (grad,) = torch.autograd.grad(value.sum(), action)
    assert bool((grad.abs().sum(-1) > 0).all())  # the gradient reaches every proposal, replaced or not


def test_the_project_modes_penalty_is_zero_for_safe_actions_and_its_gradient_reaches_the_actor_only(tmp_path):
    cfg = radio_config("csac", tmp_path, *PROJECT, "algo.safety_weight=1.0")
    trainer = OffPolicyTrainer(cfg)
    td = trainer.env.reset()
    trainer.close()
    algo = trainer.algo
    batch = td.clone()
    batch.set(MASK_KEY, torch.ones_like(td[MASK_KEY]))  # everything safe: nothing to pay
    penalty, logged = algo.extra_actor_loss(batch)
    assert float(penalty.detach()) == 0.0 and logged["unsafe_share"] == 0.0
    only = torch.zeros_like(td[MASK_KEY])
    only[..., cfg.env.n_headings] = True  # only the null action is safe: any move pays |a|^2
    batch.set(MASK_KEY, only)
    penalty, logged = algo.extra_actor_loss(batch)
    with torch.no_grad():
        from tensordict.nn import InteractionType, set_interaction_type

        with set_interaction_type(InteractionType.DETERMINISTIC):
            action = algo.policy(batch.clone())["action"]
    torch.testing.assert_close(penalty, cfg.algo.safety_weight * action.square().sum(-1).mean())
    assert logged["unsafe_share"] == 1.0
    for p in algo.loss.parameters():
        p.grad = None
    penalty.backward()
    actor = {id(p) for p in algo.loss.actor_network_params.values(True, True)}
    touched = {id(p) for p in algo.loss.parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    assert touched and touched <= actor


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_ddpg_and_td3_in_project_mode_value_the_projected_action_and_their_actors_learn_through_it(algo, tmp_path):
    from bearingrl.envs.shield import safe_projection

    cfg = radio_config(algo, tmp_path, *PROJECT, "collector.init_random_frames=32")
    trainer = OffPolicyTrainer(cfg)
    assert trainer.algo.action_mask_key == MASK_KEY
    collector = iter(trainer.collector)
    metrics = [trainer.train_on_batch(next(collector)) for _ in range(3)]
    stored = trainer.buffer.storage.get(torch.arange(len(trainer.buffer)))
    trainer.close()
    assert all(np.isfinite(m["loss/loss_value"]) for m in metrics if "loss/loss_value" in m)
    loss = trainer.algo.loss
    state = stored[:64].clone()
    action = (torch.rand(64, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1).requires_grad_(True)
    target = safe_projection(action.detach(), state[MASK_KEY])
    assert bool((target != action.detach()).any(-1).any())
    network, params = (
        (loss.value_network, loss.value_network_params)
        if algo == "ddpg"
        else (loss.qvalue_network, loss.qvalue_network_params[0])
    )
    with params.to_module(network):
        value = network(state.clone().set("action", action))["state_action_value"]
        projected = network(state.clone().set("action", target))["state_action_value"]
    torch.testing.assert_close(value, projected)
    (grad,) = torch.autograd.grad(value.sum(), action)
    assert bool((grad.abs().sum(-1) > 0).all())  # the actor's gradient reaches every proposal


@pytest.mark.parametrize("algo", ["dqn", "sac"])
def test_project_mode_is_refused_for_a_learner_that_does_not_learn_through_the_shield(algo, tmp_path):
    with pytest.raises(ValueError, match="task.shield.mode='project' needs a continuous learner"):
        radio_config(algo, tmp_path, "task.shield.enabled=true", "task.shield.mode=project")
