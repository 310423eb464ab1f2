"""Greedy as the actor's prior: the discrete SAC's logits around greedy's scores
(``algo.greedy_prior_scale``), the continuous SAC's mean around greedy's heading
(``algo.greedy_prior_speed``)."""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import InteractionType, set_interaction_type
from train_utils import train_shipped_tiny

from bearingrl.algorithms.csac import GreedyPriorMean
from bearingrl.sim.world import discrete_directions
from bearingrl.training.config import load_train_config
from bearingrl.training.factory import make_algorithm
from bearingrl.training.tasks import task_of


def _algorithm(algo: str, config: str, *overrides: str):
    cfg = load_train_config(algo, config, ["env.n_particles=200", *overrides])
    env = task_of(cfg).make_env(cfg, seed=0, num_envs=3)
    return make_algorithm(cfg, env), env


def _zero_head(policy) -> None:
    """The actor network's last layer set to zero: it writes nothing but the prior."""
    last = [m for m in policy.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()


def _observations(env, steps: int = 3):
    torch.manual_seed(0)  # the rollout's random actions
    return env.rollout(steps, break_when_any_done=False)[..., -1]["next"].clone()


def test_the_discrete_prior_adds_greedys_scores_times_the_scale_to_the_logits():
    algo, env = _algorithm("sac", "sac_greedy_prior_two_targets")
    td = _observations(env)
    logits = algo.policy(td.clone())["logits"]
    _zero_head(algo.policy)
    prior = algo.policy(td.clone())
    scale = algo.cfg.greedy_prior_scale
    safe = td["action_mask"]
    torch.testing.assert_close(prior["logits"][safe], scale * td["greedy_scores"][safe])
    best = td["greedy_scores"].masked_fill(~safe, -1e9).argmax(-1)
    assert torch.equal(prior["action"], best)  # with nothing learned the policy is greedy's ranking
    assert not torch.allclose(logits, prior["logits"])  # an untrained network adds its own logits


def test_the_continuous_prior_is_greedys_heading_at_the_prior_speed():
    algo, env = _algorithm("csac", "csac_greedy_prior_project")
    td = _observations(env)
    _zero_head(algo.policy)
    with set_interaction_type(InteractionType.DETERMINISTIC):
        action = algo.policy(td.clone())["action"]
    speed = algo.cfg.greedy_prior_speed
    want = speed * discrete_directions(env.base_env.config.n_headings)[td["greedy_scores"].argmax(-1)]
    torch.testing.assert_close(action, want, rtol=0, atol=1e-5)


def test_the_prior_mean_inverts_the_squashing_onto_any_bounds():
    low, high = torch.tensor([-2.0, -1.0]), torch.tensor([2.0, 3.0])
    prior = GreedyPriorMean(9, 0.5, low, high)
    scores = torch.eye(9)  # row i: action i best
    squashed = low + (high - low) * (torch.tanh(prior(scores)) + 1) / 2
    torch.testing.assert_close(squashed, 0.5 * discrete_directions(8), rtol=0, atol=1e-6)
    assert prior.state_dict() == {}  # derived from the config, not stored with the weights
    with pytest.raises(ValueError, match="inside the action bounds"):
        GreedyPriorMean(9, 0.5, torch.tensor([-2.0, 0.0]), high)  # headings with e < 0 below the bound


PRIOR_CONFIGS = [("sac", "sac_greedy_prior_two_targets"), ("csac", "csac_greedy_prior_project")]


@pytest.mark.parametrize("algo, config", PRIOR_CONFIGS)
def test_the_network_still_learns_around_the_prior(algo, config):
    learner, env = _algorithm(algo, config)
    td = _observations(env)
    out = learner.policy(td.clone())
    value = out["logits"].logsumexp(-1).sum() if algo == "sac" else out["loc"].sum()
    value.backward()
    head = [m for m in learner.policy.modules() if isinstance(m, torch.nn.Linear)][-1]
    assert head.weight.grad is not None and head.weight.grad.abs().sum() > 0


@pytest.mark.parametrize(
    "algo, config, override, match",
    [
        ("sac", "sac_entropy_shield_two_targets", "algo.greedy_prior_scale=1.0", "needs .*greedy_scores: true"),
        (
            "sac",
            "sac_greedy_scores_per_emitter_two_targets",
            "algo.greedy_prior_scale=1.0",
            "greedy_scores_per_emitter: false",
        ),
        ("csac", "csac_entropy_shield_project", "algo.greedy_prior_speed=0.9", "algo.greedy_prior_speed=0.9 reads"),
        ("csac", "csac_greedy_prior_project", "algo.greedy_prior_speed=1.0", r"greedy_prior_speed.*in \[0, 0.99\]"),
        ("sac", "sac_greedy_prior_two_targets", "algo.greedy_prior_scale=-1", r"greedy_prior_scale.*in \[0, 100\]"),
    ],
)
def test_a_prior_without_the_scores_or_out_of_range_is_refused_naming_the_field(algo, config, override, match):
    with pytest.raises(ValueError, match=match):
        load_train_config(algo, config, [override])


def test_a_policy_trained_around_the_prior_exports_and_loads_with_it(tmp_path):
    from bearingrl.cli import main as cli_main
    from bearingrl.training.policy_io import load_policy

    run = train_shipped_tiny("csac_greedy_prior_project", tmp_path / "runs", "gp", algo="csac")
    exported = run / "policy.pt"
    assert cli_main(["export", str(run), str(exported)]) == 0
    loaded = load_policy(exported)
    assert loaded.config.algo.greedy_prior_speed == 0.95
    prior = [m for m in loaded.policy.modules() if isinstance(m, GreedyPriorMean)]
    assert len(prior) == 1  # rebuilt from the saved config
