"""Random and greedy planners: the policy interface, a Collector, and decisions with known answers."""

from __future__ import annotations

import inspect
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from bearingrl import EnvConfig
from bearingrl.envs import RadiolocationEnv, discrete_directions
from bearingrl.policies import GreedyPolicy, RandomPolicy, make_planner
from bearingrl.sim import belief as belief_fns
from bearingrl.sim import lookahead as lookahead_module
from bearingrl.sim.belief import entropy_norm

SMALL = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=8)


def _state_td(particles: torch.Tensor, seeker: tuple[float, float, float]) -> TensorDict:
    """A TensorDict with the greedy's inputs for one env: ``particles [N, 4]``."""
    n = particles.shape[0]
    return TensorDict(
        {
            "state": {
                "particles": particles[None].float(),
                "weights": torch.full((1, n), 1.0 / n),
                "seeker": torch.tensor([seeker], dtype=torch.float32),
            }
        },
        batch_size=[1],
    )


def _moved(seeker_ne, action, n_headings=24, speed=5.0):
    return torch.tensor(seeker_ne) + speed * discrete_directions(n_headings)[action]


# ----------------------------------------------------------------------------- random


def test_random_policy_writes_valid_discrete_actions_and_is_seeded():
    env = RadiolocationEnv(SMALL, batch_size=[64], seed=0)
    td = env.reset()
    a = RandomPolicy(SMALL, seed=3)(td.clone())["action"]
    b = RandomPolicy(SMALL, seed=3)(td.clone())["action"]
    assert a.shape == (64,) and a.dtype == torch.int64
    assert int(a.min()) >= 0 and int(a.max()) <= SMALL.n_headings
    assert torch.equal(a, b)
    assert not torch.equal(a, RandomPolicy(SMALL, seed=4)(td.clone())["action"])


def test_random_policy_writes_valid_continuous_actions_on_an_unbatched_env():
    cfg = EnvConfig(n_particles=200, bins=20, obs_bins=10, action_space="continuous")
    env = RadiolocationEnv(cfg, batch_size=(), seed=0)
    td = RandomPolicy(cfg, seed=0)(env.reset())
    assert td["action"].shape == (2,) and bool(td["action"].abs().max() <= 1.0)
    env.step(td)


@pytest.mark.parametrize("name", ["random", "greedy"])
def test_planners_run_under_a_torchrl_collector_for_two_iterations(name):
    env = RadiolocationEnv(SMALL, batch_size=[2], seed=0, emit_state=(name == "greedy"))
    policy = make_planner(name, SMALL, seed=0, **({"samples": 2} if name == "greedy" else {}))
    collector = Collector(env, policy, frames_per_batch=8, total_frames=16, auto_register_policy_transforms=False)
    try:
        batches = list(collector)
    finally:
        collector.shutdown()
    assert len(batches) == 2
    for batch in batches:
        assert batch.batch_size == (2, 4)
        assert batch["action"].dtype == torch.int64
        assert int(batch["action"].min()) >= 0 and int(batch["action"].max()) < SMALL.n_actions


# ----------------------------------------------------------------------------- greedy: known answers


def test_greedy_steps_away_from_a_belief_that_would_be_a_near_collision():
    # All belief mass 17 m north of the seeker: headings within +-45 deg of north end within
    # d = 15 m of it; east, south, west and staying keep the seeker safe.
    torch.manual_seed(0)
    n = 400
    cluster = torch.zeros(n, 4)
    cluster[:, 0] = 117.0 + 0.3 * torch.randn(n)
    cluster[:, 1] = 100.0 + 0.3 * torch.randn(n)
    td = _state_td(cluster, (100.0, 100.0, 0.0))
    collision_only = GreedyPolicy(EnvConfig(n_particles=n), samples=2, lambdas=(0.0, 0.0, 1.0))
    rewards = collision_only.expected_rewards(td["state", "particles"], td["state", "weights"], td["state", "seeker"])[
        0
    ]
    # (Process noise of 1 m spreads the predicted cluster, so a little mass stays outside d.)
    for into_cluster in (0, 1, 2, 22, 23):  # 0, 15, 30, 330, 345 deg: 12-13 m from the cluster
        assert rewards[into_cluster] < 0.1
    for safe in (6, 12, 18, 24):  # east, south, west, null
        assert rewards[safe] > 0.95
    for policy in (collision_only, GreedyPolicy(EnvConfig(n_particles=n), samples=2)):
        action = int(policy(td.clone())["action"])
        distance = torch.linalg.vector_norm(_moved([100.0, 100.0], action) - torch.tensor([117.0, 100.0]))
        assert distance > 15.0, f"action {action} ends {distance:.1f} m from the belief"


def test_greedy_moves_across_the_line_of_sight_when_range_is_unknown():
    # The target is somewhere 30..90 m due north: every particle has the same bearing, so
    # moving along the line of sight (or staying) teaches nothing, moving across it does.
    torch.manual_seed(1)
    n = 600
    line = torch.zeros(n, 4)
    line[:, 0] = 130.0 + 60.0 * torch.rand(n)
    line[:, 1] = 100.0 + 0.2 * torch.randn(n)
    td = _state_td(line, (100.0, 100.0, 0.0))
    cfg = EnvConfig(n_particles=n)
    policy = GreedyPolicy(cfg, samples=16, seed=0, lambdas=(1.0, 0.0, 0.0))
    rewards = policy.expected_rewards(td["state", "particles"], td["state", "weights"], td["state", "seeker"])[0]
    # The differences are small (one 5 m step, 4 m bins) but systematic: the same K
    # hypothetical targets and noise draws are used for every action.
    across = min(float(rewards[6]), float(rewards[18]))  # east, west
    for along in (0, 12, 24):  # north, south, null
        assert across > float(rewards[along]) + 2e-3
    assert int(rewards.argmax()) in (4, 5, 6, 7, 8, 16, 17, 18, 19, 20)
    assert int(GreedyPolicy(cfg, samples=16, seed=0)(td.clone())["action"]) in (4, 5, 6, 7, 8, 16, 17, 18, 19, 20)


# ----------------------------------------------------------------------------- greedy: pieces and interface


def test_greedy_branch_histograms_equal_the_simulators_histogram():
    torch.manual_seed(2)
    cfg = EnvConfig(n_particles=300, bins=20, obs_bins=10)
    policy = GreedyPolicy(cfg)
    predicted = torch.rand(4, 2, 300) * cfg.domain_size_m
    post = torch.softmax(torch.randn(2, 5, 300), -1)
    ours = policy._branch_histograms(predicted.clone(), post).view(2, 5, 20, 20)
    for j in range(5):
        ref = belief_fns.histogram(predicted, cfg.domain_size_m, cfg.bins, post[:, j].contiguous())
        assert torch.allclose(ours[:, j], ref, atol=1e-6)


def test_entropy_norm_equals_one_minus_the_histograms_entropy_over_log_m():
    """The one ``entropy_norm`` (the planner's and the simulator's) against the definition,
    H_n = 1 - H(b) / log M with H = -sum p log p (0 log 0 = 0), computed here in float64."""
    hist = torch.softmax(torch.randn(7, 20, 20) * 3, -1).flatten(1)
    hist = (hist / hist.sum(-1, keepdim=True)).view(7, 20, 20)
    hist[0] = 0.0
    hist[0, 3, 4] = 1.0  # all mass in one bin: H_n = 1
    hist[1] = 1.0 / 400  # uniform: H_n = 0
    p = hist.double().flatten(1)
    plogp = torch.where(p > 0, p * p.clamp_min(1e-300).log(), torch.zeros_like(p))
    expected = 1.0 + plogp.sum(-1) / math.log(400)
    assert torch.allclose(entropy_norm(hist.clone()).double(), expected, atol=1e-5)
    assert math.isclose(float(entropy_norm(hist.clone())[0]), 1.0)
    assert abs(float(entropy_norm(hist.clone())[1])) < 1e-5
    greedy_source = inspect.getsource(lookahead_module)  # the greedy planner's scoring
    assert "belief_fns.entropy_norm(" in greedy_source and "def entropy_norm" not in greedy_source  # one definition


def test_greedy_result_does_not_depend_on_chunking():
    env = RadiolocationEnv(SMALL, batch_size=[3], seed=0, emit_state=True)
    td = env.reset()
    args = (td["state", "particles"], td["state", "weights"], td["state", "seeker"])
    whole = GreedyPolicy(SMALL, samples=3, seed=5).expected_rewards(*args)
    chunked = GreedyPolicy(SMALL, samples=3, seed=5, max_branch_elements=1).expected_rewards(*args)
    assert torch.allclose(whole, chunked, atol=1e-6)


def test_greedy_is_seeded_and_batched_over_envs():
    env = RadiolocationEnv(SMALL, batch_size=[4], seed=0, emit_state=True)
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set("action", torch.tensor([0, 6, 12, 18])))["next"]
    a = GreedyPolicy(SMALL, samples=2, seed=1)(td.clone())["action"]
    b = GreedyPolicy(SMALL, samples=2, seed=1)(td.clone())["action"]
    assert a.shape == (4,) and a.dtype == torch.int64 and torch.equal(a, b)


def test_greedy_reads_no_true_target():
    assert ("state", "target") not in GreedyPolicy(SMALL).in_keys


def test_greedy_without_the_state_keys_says_how_to_get_them():
    env = RadiolocationEnv(SMALL, batch_size=[1], seed=0)
    with pytest.raises(KeyError, match="emit_state=True"):
        GreedyPolicy(SMALL)(env.reset())


def test_greedy_in_a_continuous_env_writes_unit_heading_vectors():
    cfg = EnvConfig(n_particles=200, bins=20, obs_bins=10, action_space="continuous")
    env = RadiolocationEnv(cfg, batch_size=[2], seed=0, emit_state=True)
    td = GreedyPolicy(cfg, samples=1)(env.reset())
    norms = torch.linalg.vector_norm(td["action"], dim=-1)
    assert td["action"].shape == (2, 2)
    assert bool(((norms - 1.0).abs() < 1e-5).logical_or(norms == 0).all())
    env.step(td)


def test_make_planner_rejects_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="valid planners"):
        make_planner("smart", SMALL)
    with pytest.raises(ValueError, match="valid parameters"):
        make_planner("greedy", SMALL, depth=2)
    assert make_planner("greedy", SMALL, K=3).samples == 3
    with pytest.raises(ValueError, match="samples"):
        GreedyPolicy(SMALL, samples=0)


@pytest.mark.parametrize(
    "changes",
    [{"sensor": "front_back"}, {"ess_fraction": 0.5}, {"max_turn_deg": 30.0}, {"filter_sigma_deg": 8.0}],
    ids=["front_back", "weighted-particles", "max-turn", "model-mismatch"],
)
def test_greedy_runs_on_every_world_variant(changes):
    cfg = EnvConfig(n_particles=200, bins=20, obs_bins=10, **changes)
    env = RadiolocationEnv(cfg, batch_size=[2], seed=0, emit_state=True)
    td = env.reset()
    policy = GreedyPolicy(cfg, samples=2)
    for _ in range(3):
        td = env.step(policy(td))["next"]
    rewards = policy.expected_rewards(td["state", "particles"], td["state", "weights"], td["state", "seeker"])
    assert rewards.shape == (2, cfg.n_actions) and bool(torch.isfinite(rewards).all())


@pytest.mark.slow
def test_compiled_greedy_gives_the_eager_numbers():
    env = RadiolocationEnv(SMALL, batch_size=[2], seed=0, emit_state=True)
    td = env.reset()
    args = (td["state", "particles"], td["state", "weights"], td["state", "seeker"])
    eager = GreedyPolicy(SMALL, samples=2, seed=3).expected_rewards(*args)
    compiled = GreedyPolicy(SMALL, samples=2, seed=3, backend="compiled").expected_rewards(*args)
    assert torch.allclose(eager, compiled, atol=1e-5)
