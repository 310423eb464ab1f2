"""The fused tree planner (``MCTSPolicy(backend="fused")``, ``bearingrl.kernels.tree``): the eager
tree's search with other random numbers, so the tests compare distributions and structure.

Statistics: a tree's root ``Q`` at depth 1 with round-robin visits (``widening=0``, a huge
exploration constant) is a mean of that action's one-step rewards, and at depth 3 a mean of
returns; both trees estimate the same expectation. Over 8 seeds per backend (fixed), the
difference of the two means over its standard error is a z-score; the 25 of a case are
correlated (a seed's root subsample is shared by its actions), so the bound is on their
maximum, |z| < 4.5 (two-sided 7e-6 per action, 2e-4 over 25 by Bonferroni), and on their mean,
|mean z| < 3 (the shared part). Checked to fail: the kernel's tracking term at 0.9 of its
weight (the one-step test), its discount at 0.97 of its value (the depth-3 case).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bearingrl import EnvConfig
from bearingrl.envs import RadiolocationEnv
from bearingrl.policies import GreedyPolicy, MCTSPolicy, make_planner
from bearingrl.policies.mcts import systematic_subsample

pytest.importorskip("numba")

SENSORS = ("bearing", "front_back")


def _situation(sensor: str, batch: int = 1, steps: int = 10):
    """A belief some greedy steps into an episode (the filter has narrowed it)."""
    cfg = EnvConfig(sensor=sensor, n_particles=1000)
    env = RadiolocationEnv(cfg, batch_size=[batch], seed=0, emit_state=True)
    td = env.reset()
    greedy = GreedyPolicy(cfg)
    for _ in range(steps):
        td = env.step(greedy(td))["next"]
    return cfg, td


@pytest.mark.parametrize("sensor", SENSORS)
def test_one_belief_step_has_the_eager_steps_mean_reward(sensor):
    """The kernel's simulation step (``kernels.tree._simulate``) against ``MCTSPolicy.simulate``:
    4,000 draws each from one belief, two actions; means within 4.5 standard errors."""
    from bearingrl.kernels import tree as kernel

    cfg, td = _situation(sensor)
    policy = MCTSPolicy(cfg, backend="fused", seed=0)
    belief = systematic_subsample(td["state", "particles"], td["state", "weights"], 200, torch.tensor([0.3]))
    seeker = td["state", "seeker"]
    fused = policy._fused
    tree, _, _, _, scratch, shared = kernel.make_scratch(fused.settings, 200, cfg.n_actions, cfg.bins)
    tree[0][:, 0] = belief[:, 0].numpy()
    moved = np.empty(3, np.float32)
    draws = 4000
    for action in (0, 7):
        _, _, eager = policy.simulate(
            belief.expand(4, draws, 200).contiguous(),
            seeker.expand(draws, 3).contiguous(),
            torch.full((draws,), action),
        )
        got = np.array(
            [
                kernel._simulate(
                    tree[0],
                    0,
                    seeker[0].numpy(),
                    action,
                    kernel.call_key(7, 0, c),
                    (fused.velocities, fused.fp, fused.ip, fused.lam),
                    scratch,
                    shared,
                    -1,
                    moved,
                )  # fmt: skip
                for c in range(draws)
            ]
        )
        se = (eager.var().item() / draws + got.var() / draws) ** 0.5
        assert abs(eager.mean().item() - got.mean()) < 4.5 * se, (action, eager.mean().item(), got.mean(), se)
        step = policy.simulate(belief, seeker, torch.tensor([action]))[1][0]
        torch.testing.assert_close(torch.from_numpy(moved), step)  # the same seeker move


@pytest.mark.parametrize(
    "sensor, depth, common",
    [("bearing", 1, False), ("front_back", 1, False), ("front_back", 3, False), ("bearing", 1, True)],
)
def test_the_root_values_estimate_what_the_eager_trees_estimate(sensor, depth, common):
    """``common``: the fused tree with common random numbers estimates the same means."""
    cfg, td = _situation(sensor)
    a_n = cfg.n_actions
    means, errors = [], []
    for backend in ("eager", "fused"):
        q = torch.stack(
            [
                MCTSPolicy(
                    cfg,
                    iterations=8 * a_n,
                    depth=depth,
                    widening=0.0,
                    exploration=1e6,
                    backend=backend,
                    seed=seed,
                    common_numbers=common and backend == "fused",
                )(td.clone())["action_value"][0]
                for seed in range(8)
            ]
        )
        assert bool(torch.isfinite(q).all())  # round robin: every action visited
        means.append(q.mean(0))
        errors.append(q.std(0) / 8**0.5)
    z = (means[0] - means[1]) / (errors[0] ** 2 + errors[1] ** 2).sqrt()
    assert z.abs().max() < 4.5 and abs(z.mean()) < 3.0, z


def test_a_root_prior_decides_which_actions_the_search_widens_to():
    """Progressive widening with ``iterations=3`` tries the root's two best-ranked actions (N = 0:
    one allowed, N = 1 and 2: two): with a learned prior, exactly those, on both backends."""
    cfg, td = _situation("front_back", batch=2, steps=3)
    prior = torch.randn(2, cfg.n_actions, generator=torch.Generator().manual_seed(0))
    top2 = prior.topk(2, dim=-1).indices.sort(-1).values
    for backend in ("eager", "fused"):
        tree = MCTSPolicy(cfg, iterations=3, depth=4, backend=backend, seed=1)
        out = tree.act(td.clone(), root_prior=prior)
        visited = torch.isfinite(out["action_value"])
        assert torch.equal(visited.nonzero()[:, 1].view(2, 2), top2), backend
        assert bool(((out["action"][:, None] == top2).any(-1)).all())


@pytest.mark.parametrize("sensor", SENSORS)
def test_with_common_numbers_two_actions_that_move_alike_get_the_same_value(sensor):
    """Common random numbers key the ``j``-th visit of every action of a node alike: give action 1
    action 0's velocity and, at depth 1 with round-robin visits, the two root values are equal to
    the last bit (each is a mean over the same draws); with independent draws they differ."""
    cfg, td = _situation(sensor, batch=2)
    a_n = cfg.n_actions
    q = {}
    for common in (False, True):
        tree = MCTSPolicy(
            cfg, iterations=4 * a_n, depth=1, widening=0.0, exploration=1e6, backend="fused", seed=5,
            common_numbers=common,
        )  # fmt: skip
        tree._fused.velocities = tree._fused.velocities.copy()
        tree._fused.velocities[1] = tree._fused.velocities[0]
        q[common] = tree(td.clone())["action_value"]
        assert bool(torch.isfinite(q[common]).all())
    assert torch.equal(q[True][:, 0], q[True][:, 1]), q[True][:, :2]
    assert not torch.equal(q[False][:, 0], q[False][:, 1]), q[False][:, :2]
    assert not torch.equal(q[True][:, 0], q[True][:, 2])  # other actions still differ


def test_common_numbers_run_only_on_the_fused_backend():
    with pytest.raises(ValueError, match="MCTSPolicy.common_numbers"):
        MCTSPolicy(EnvConfig(), common_numbers=True)
    tree = make_planner("mcts", EnvConfig(), backend="fused", common_numbers=True)
    assert "common_numbers=True" in repr(tree)


def test_the_visits_of_the_root_add_up_to_the_iterations_and_the_decision_is_the_most_visited():
    cfg, td = _situation("bearing", batch=3, steps=2)
    tree = MCTSPolicy(cfg, iterations=30, depth=5, backend="fused", seed=2)
    found = tree.search_roots(td["state", "particles"], td["state", "weights"], td["state", "seeker"])
    assert torch.equal(found.visits.sum(-1), torch.full((3,), 30.0))
    assert torch.equal(found.visits.argmax(-1), found.action) or bool(
        (found.visits.gather(1, found.action[:, None])[:, 0] == found.visits.amax(-1)).all()
    )


@pytest.mark.parametrize(
    "params, words",
    [
        ({"backend": "numba"}, "MCTSPolicy.backend must be one of"),
        ({"root": "gumbel"}, "root='gumbel'"),
    ],
)
def test_what_the_fused_tree_cannot_run_is_refused_naming_the_field(params, words):
    with pytest.raises(ValueError, match=words):
        MCTSPolicy(EnvConfig(), **{"backend": "fused", **params})


def test_several_emitters_and_a_network_are_refused_before_any_search():
    with pytest.raises(ValueError, match="n_emitters=2"):
        MCTSPolicy(EnvConfig(n_emitters=2), backend="fused")
    tree = make_planner("mcts", EnvConfig(), backend="fused")

    class Net:
        n_actions = EnvConfig().n_actions

    with pytest.raises(ValueError, match="policy-value network"):
        tree.use_network(Net(), "a network")
    assert "backend='fused'" in repr(tree)


def test_the_decisions_do_not_depend_on_the_number_of_threads():
    """The envs of a batch are searched on ``torch.get_num_threads()`` of numba's threads, each
    search with arrays of its own: one thread or two, the same numbers; torch's own thread count
    stays what it was."""
    cfg, td = _situation("front_back", batch=4, steps=2)
    found = []
    threads = torch.get_num_threads()
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            out = MCTSPolicy(cfg, iterations=12, depth=4, backend="fused", seed=3)(td.clone())
            found.append((out["action"], out["action_value"]))
            assert torch.get_num_threads() == n  # numba's threads are not torch's (no shared OpenMP)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(found[0][0], found[1][0]) and torch.equal(found[0][1], found[1][1])


def test_the_tree_kernel_is_compiled_in_every_process_not_loaded_from_the_disk_cache():
    """A copy loaded from numba's disk cache rounded a ``Q`` differently in its last bits from a
    compiled one (after which the episodes parted), so none of the tree's functions is cached."""
    from numba.core.dispatcher import Dispatcher

    from bearingrl.kernels import tree as kernel

    dispatchers = [f for f in vars(kernel).values() if isinstance(f, Dispatcher) and f.__module__ == kernel.__name__]
    assert len(dispatchers) >= 8
    assert all(type(f._cache).__name__ == "NullCache" for f in dispatchers), [f.__name__ for f in dispatchers]
