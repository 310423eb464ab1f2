"""The greedy planner's scores as an observation feature (``envs.features.GreedyScores``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs
from train_utils import train_shipped_tiny

from bearingrl import EnvConfig
from bearingrl.envs import RadiolocationEnv
from bearingrl.envs.features import (
    GREEDY_SCORE_CLIP,
    GREEDY_SCORE_UNIT,
    FeaturesConfig,
    GreedyScores,
    make_observation_transform,
    observation_keys,
)
from bearingrl.policies.greedy import GreedyPolicy
from bearingrl.sim.emitters import flatten_beliefs


def _env(k: int, emit_state: bool, seed: int = 3, batch: int = 4) -> TransformedEnv:
    cfg = EnvConfig(n_emitters=k, n_particles=300)
    base = RadiolocationEnv(cfg, batch_size=[batch], seed=seed, emit_state=emit_state)
    return TransformedEnv(base, make_observation_transform(FeaturesConfig(greedy_scores=True), cfg))


def _reference(cfg: EnvConfig, td) -> torch.Tensor:
    """Greedy's own expected rewards for the state in ``td``, centred and scaled as the feature."""
    greedy = GreedyPolicy(cfg, samples=4, seed=0)
    state = td["state"]
    k, n = cfg.n_emitters, cfg.n_particles
    rows = greedy.expected_rewards(
        *flatten_beliefs(state["particles"], state["weights"], state["seeker"], k)
        if k > 1
        else (state["particles"], state["weights"], state["seeker"])
    )
    scores = rows.view(-1, k, rows.shape[-1]).mean(1)
    assert n == state["weights"].shape[-1]
    return ((scores - scores.mean(-1, keepdim=True)) / GREEDY_SCORE_UNIT).clamp(-GREEDY_SCORE_CLIP, GREEDY_SCORE_CLIP)


@pytest.mark.parametrize("k", [1, 2])
def test_the_feature_is_greedys_expected_rewards_centred_and_scaled_and_its_argmax_is_greedys_action(k):
    env = _env(k, emit_state=True)
    cfg = env.base_env.config
    torch.manual_seed(1)  # the rollout's random actions
    td = env.rollout(3, break_when_any_done=False)[..., -1]["next"]
    scores = td["greedy_scores"]
    assert scores.shape == (4, cfg.n_actions)
    torch.testing.assert_close(scores, _reference(cfg, td), rtol=1e-5, atol=1e-4)
    inside = (scores.abs() < GREEDY_SCORE_CLIP).all(-1)  # rows with no clipped score are centred
    assert inside.any() and torch.allclose(scores[inside].mean(-1), torch.zeros(int(inside.sum())), atol=1e-4)
    greedy = GreedyPolicy(cfg, samples=4, seed=0)
    top = scores.max(-1).values < GREEDY_SCORE_CLIP  # where the best score is not clipped, its argmax is greedy's
    assert top.any() and torch.equal(scores.argmax(-1)[top], greedy(td.clone())["action"][top])


def test_the_feature_reads_the_base_envs_state_when_the_env_does_not_emit_it():
    with_state, without = _env(2, emit_state=True), _env(2, emit_state=False)
    torch.manual_seed(0)  # the rollouts' random actions
    a = with_state.rollout(4, break_when_any_done=False)
    torch.manual_seed(0)
    b = without.rollout(4, break_when_any_done=False)
    assert "state" not in b.keys()
    torch.testing.assert_close(a["next", "greedy_scores"], b["next", "greedy_scores"], rtol=0, atol=1e-5)


def test_the_feature_leaves_the_episode_alone_and_does_not_depend_on_what_came_before():
    cfg = EnvConfig(n_particles=300)
    plain = RadiolocationEnv(cfg, batch_size=[4], seed=5)
    featured = _env(1, emit_state=False, seed=5)
    torch.manual_seed(0)
    actions = torch.randint(cfg.n_actions, (6, 4))
    obs_plain, obs_feat = plain.reset(), featured.reset()
    for t in range(6):
        obs_plain = plain.step(obs_plain.set("action", actions[t]))["next"]
        obs_feat = featured.step(obs_feat.set("action", actions[t]))["next"]
    assert torch.equal(obs_plain["belief"], obs_feat["belief"])  # the env's noise stream is not touched
    again = featured.transform[0]._call(obs_feat.clone())
    assert torch.equal(again["greedy_scores"], obs_feat["greedy_scores"])  # a function of the belief


def test_the_feature_passes_torchrls_spec_check_and_the_network_reads_it():
    check_env_specs(_env(2, emit_state=False))
    grid, vectors = observation_keys(FeaturesConfig(mean_cov=True, greedy_scores=True))
    assert vectors[-1] == "greedy_scores" and "greedy_scores" not in observation_keys(FeaturesConfig())[1]
    assert GreedyScores(EnvConfig(n_headings=8)).width == 9


def test_the_feature_switch_must_be_a_bool():
    with pytest.raises(ValueError, match="FeaturesConfig.greedy_scores must be true or false"):
        FeaturesConfig(greedy_scores=1)


def test_a_policy_trained_on_the_scores_exports_and_is_evaluated_with_them(tmp_path):
    from bearingrl.cli import main as cli_main
    from bearingrl.evaluation import evaluate, load_eval_set
    from bearingrl.evaluation.policy_spec import parse_policy_spec, prepare_policy

    run = train_shipped_tiny("sac_greedy_scores_two_targets", tmp_path / "runs", "gs")
    exported = run / "policy_avg2.pt"
    assert cli_main(["export", str(run), str(exported), "--average", "2"]) == 0
    policy = torch.load(exported, weights_only=False)
    assert policy["config"]["task"]["features"]["greedy_scores"] is True
    eval_set = load_eval_set("v2val_two_targets", {"n_particles": 100}).with_overrides(episodes=2, chunk_size=2)
    prepared = prepare_policy(parse_policy_spec(str(exported)), eval_set.env)
    assert any(isinstance(t, GreedyScores) for t in prepared.make_transform())  # the evaluation env computes them
    result = evaluate(prepared, eval_set)
    assert np.isfinite(result.records.tracking_error_m).all()


def test_per_emitter_scores_are_each_emitters_own_centred_and_their_mean_is_the_joint_feature():
    cfg = EnvConfig(n_emitters=2, n_particles=300)
    base = RadiolocationEnv(cfg, batch_size=[3], seed=4, emit_state=True)
    features = FeaturesConfig(greedy_scores=True, greedy_scores_per_emitter=True)
    torch.manual_seed(2)  # the rollout's random actions
    td = TransformedEnv(base, make_observation_transform(features, cfg)).rollout(2, break_when_any_done=False)
    per = td[..., -1]["next", "greedy_scores"].view(3, 2, cfg.n_actions)
    state = td[..., -1]["next", "state"]
    greedy = GreedyPolicy(cfg, samples=4, seed=0)
    rows = greedy.expected_rewards(*flatten_beliefs(state["particles"], state["weights"], state["seeker"], 2))
    rows = rows.view(3, 2, cfg.n_actions)
    want = ((rows - rows.mean(-1, keepdim=True)) / GREEDY_SCORE_UNIT).clamp(-GREEDY_SCORE_CLIP, GREEDY_SCORE_CLIP)
    torch.testing.assert_close(per, want, rtol=1e-5, atol=1e-4)
    inside = (per.abs() < GREEDY_SCORE_CLIP).all(-1).all(-1)
    joint = _reference(cfg, td[..., -1]["next"])
    assert inside.any()
    torch.testing.assert_close(per.mean(1)[inside], joint[inside], rtol=1e-5, atol=1e-4)  # the mean's centring commutes
    with pytest.raises(ValueError, match="greedy_scores_per_emitter needs greedy_scores: true"):
        FeaturesConfig(greedy_scores_per_emitter=True)
