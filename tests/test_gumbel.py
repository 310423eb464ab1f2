"""The Gumbel root of the tree planner (bearingrl.policies.gumbel, ``MCTSPolicy(root="gumbel")``)."""

from __future__ import annotations

import math

import pytest
import torch

from bearingrl.config import EnvConfig
from bearingrl.envs import RadiolocationEnv
from bearingrl.policies.greedy import read_belief_state
from bearingrl.policies.gumbel import C_SCALE, C_VISIT, completed_q, halving_schedule, improved_policy, sigma
from bearingrl.policies.mcts import MCTSPolicy

CFG = EnvConfig(sensor="front_back", n_particles=200, horizon=12, domain_size_m=120.0)


def state(batch: int = 4, steps: int = 3):
    env = RadiolocationEnv(CFG, batch_size=[batch], seed=2, emit_state=True)
    td = env.reset()
    for _ in range(steps):
        td = env.step(td.set("action", torch.randint(CFG.n_headings + 1, (batch,)))).get("next").clone()
    return td


@pytest.mark.parametrize("considered, simulations", [(8, 16), (8, 8), (16, 16), (4, 32), (2, 5), (1, 3), (16, 4)])
def test_sequential_halving_spends_every_simulation_evenly_within_each_phase(considered, simulations):
    schedule = halving_schedule(considered, simulations)
    assert len(schedule) == simulations
    assert all(0 <= slot < remaining for slot, remaining in schedule)
    remaining = [r for _, r in schedule]
    assert remaining == sorted(remaining, reverse=True) and remaining[0] == considered
    for r in set(remaining):  # within a phase every candidate still in the race is visited as often (but the last)
        slots = [slot for slot, rr in schedule if rr == r]
        counts = [slots.count(k) for k in range(r)]
        assert max(counts) - min(counts) <= (1 if r == remaining[-1] else 0), (r, counts)
    phases = sorted(set(remaining), reverse=True)
    assert all(b == max(2, a // 2) for a, b in zip(phases, phases[1:]))  # each phase halves the race


def test_the_improved_policy_adds_sigma_of_the_completed_values_to_the_logits():
    logits = torch.tensor([[0.0, 1.0, -1.0, 0.5]])
    q = torch.tensor([[2.0, 1.0, 0.0, 0.0]])
    visits = torch.tensor([[3.0, 1.0, 0.0, 0.0]])  # actions 2 and 3 unvisited
    done = completed_q(q, visits, logits)
    p = torch.softmax(logits, -1)[0]
    mix = (p[0] * 2.0 + p[1] * 1.0) / (p[0] + p[1])
    assert torch.allclose(done, torch.tensor([[2.0, 1.0, mix, mix]]))
    scaled = torch.tensor([[1.0, 0.0, mix - 1.0, mix - 1.0]])  # over the visited range [1, 2]
    expected = (C_VISIT + 3.0) * C_SCALE * scaled
    assert torch.allclose(sigma(done, visits), expected)
    assert torch.allclose(improved_policy(q, visits, logits), torch.softmax(logits + expected, -1))


def test_a_gumbel_root_with_as_many_simulations_as_candidates_visits_each_once():
    td = state()
    particles, weights, seeker = read_belief_state(td, "test")
    tree = MCTSPolicy(CFG, iterations=8, depth=3, particles=40, root="gumbel", considered=8)
    found = tree.search_roots(particles, weights, seeker)
    assert found.visits.sum(-1).tolist() == [8.0] * 4 and ((found.visits > 0).sum(-1) == 8).all()
    assert (found.visits.gather(1, found.action[:, None]) > 0).all()  # it decides among the visited
    assert torch.allclose(found.improved.sum(-1), torch.ones(4))


def test_a_gumbel_root_keeps_to_a_confident_prior_and_is_seeded():
    td = state()
    particles, weights, seeker = read_belief_state(td, "test")
    prior = torch.full((4, CFG.n_headings + 1), -50.0)
    prior[:, 9] = 50.0
    tree = MCTSPolicy(CFG, iterations=4, depth=3, particles=40, root="gumbel", considered=1)
    assert tree.search_roots(particles, weights, seeker, root_prior=prior).action.tolist() == [9] * 4
    a = MCTSPolicy(CFG, iterations=6, depth=3, particles=40, root="gumbel", seed=3).act(td.clone())["action"]
    b = MCTSPolicy(CFG, iterations=6, depth=3, particles=40, root="gumbel", seed=3).act(td.clone())["action"]
    assert torch.equal(a, b)


@pytest.mark.parametrize("field, value", [("root", "puct"), ("considered", 0)])
def test_bad_root_settings_name_their_field(field, value):
    with pytest.raises(ValueError, match=f"MCTSPolicy.{field}"):
        MCTSPolicy(CFG, **{field: value})


def test_halving_schedule_refuses_an_empty_budget():
    with pytest.raises(ValueError, match="simulations >= 1"):
        halving_schedule(4, 0)
    assert math.isclose(sum(1 for _ in halving_schedule(3, 7)), 7)
