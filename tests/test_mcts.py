"""The belief-space tree planner: decisions with known answers, no privileged reads, seeding."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from bearingrl import EnvConfig, cli
from bearingrl.envs import RadiolocationEnv
from bearingrl.evaluation.policy_spec import parse_policy_spec, prepare_policy
from bearingrl.policies import MCTSPolicy, make_planner
from bearingrl.policies.mcts import sparse_entropy_norm, systematic_subsample
from bearingrl.sim import belief as belief_fns

SMALL = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=8)
NULL = SMALL.n_headings  # the null action's index


def _state_td(rows: list[tuple[torch.Tensor, tuple[float, float, float]]]) -> TensorDict:
    """The planner's inputs for ``len(rows)`` envs, each ``(particles [N, 4], seeker)``."""
    particles = torch.stack([p for p, _ in rows]).float()
    n = particles.shape[1]
    return TensorDict(
        {
            "state": {
                "particles": particles,
                "weights": torch.full((len(rows), n), 1.0 / n),
                "seeker": torch.tensor([s for _, s in rows], dtype=torch.float32),
            }
        },
        batch_size=[len(rows)],
    )


def _ring(centre, radius, n=200):
    """Still particles on a circle around ``centre``."""
    angle = torch.arange(n) * (2 * math.pi / n)
    return torch.stack(
        (centre[0] + radius * torch.cos(angle), centre[1] + radius * torch.sin(angle), torch.zeros(n), torch.zeros(n)),
        dim=-1,
    )


def _line_north_of(seeker_ne, n=200):
    """Still particles on a line straight north of the seeker, 40 to 160 m away."""
    north = seeker_ne[0] + torch.linspace(40.0, 160.0, n)
    return torch.stack((north, torch.full((n,), seeker_ne[1]), torch.zeros(n), torch.zeros(n)), dim=-1)


@pytest.mark.parametrize("backend", ["eager", "fused"])
def test_it_moves_across_a_belief_line_and_stays_put_when_the_target_hides_behind_the_null_action(backend):
    """Row 0: the belief is a line straight ahead (north); bearings along the line tell nothing,
    so the planner must move across it (a heading at least 30 degrees off the line's axis).
    Row 1: the belief is a ring 18 m around the seeker (d = 15 m, 5 m per step): every move
    brings part of the ring within d, staying put keeps it all outside; with a heavy collision
    weight the only good first action is the null action. Both rows in one batch: the search
    keeps the envs apart."""
    cfg = SMALL
    td = _state_td(
        [(_line_north_of((20.0, 100.0)), (20.0, 100.0, 0.0)), (_ring((100.0, 100.0), 18.0), (100.0, 100.0, 0.0))]
    )
    policy = MCTSPolicy(
        cfg, iterations=150, depth=2, particles=200, rollout="greedy", lambdas=(1.0, 1.0, 10.0), seed=1, backend=backend
    )
    action = policy(td)["action"]
    heading = action[0].item() * 2 * math.pi / cfg.n_headings
    assert action[0].item() != NULL and abs(math.sin(heading)) > 0.5, action
    assert action[1].item() == NULL, action


@pytest.mark.parametrize("backend", ["eager", "fused"])
def test_it_never_reads_the_true_target_and_the_same_seed_gives_the_same_decisions(backend):
    env = RadiolocationEnv(SMALL, batch_size=[3], seed=0, emit_state=True)
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set("action", torch.zeros(3, dtype=torch.int64)))["next"]
    kw = dict(iterations=12, depth=3, particles=60, backend=backend)
    policy = make_planner("mcts", SMALL, seed=5, **kw)
    assert ("state", "target") not in policy.in_keys
    first = policy(td.clone())
    poisoned = td.clone()
    poisoned["state", "target"] = torch.full_like(td["state", "target"], float("nan"))
    again = make_planner("mcts", SMALL, seed=5, **kw)(poisoned)
    assert torch.equal(first["action"], again["action"])
    assert torch.equal(first["action_value"], again["action_value"])
    without = td.clone()
    del without["state", "target"]
    assert torch.equal(make_planner("mcts", SMALL, seed=5, **kw)(without)["action"], first["action"])
    other = make_planner("mcts", SMALL, seed=6, **kw)(td.clone())
    assert not torch.equal(other["action_value"], first["action_value"])


def test_the_root_values_are_written_and_every_action_is_tried_with_enough_iterations():
    env = RadiolocationEnv(SMALL, batch_size=[2], seed=0, emit_state=True)
    td = env.reset()
    out = MCTSPolicy(SMALL, iterations=SMALL.n_actions, depth=2, particles=50, rollout="random", widening=0.0)(td)
    assert out["action"].shape == (2,) and out["action"].dtype == torch.int64
    values = out["action_value"]
    assert values.shape == (2, SMALL.n_actions) and bool(torch.isfinite(values).all())
    # Returns of depth 2 lie in [0, (1 + gamma) * (l1 + l2 + l3)].
    assert bool((values >= 0).all()) and bool((values <= 1.95 * 3 + 1e-4).all())


def test_continuous_envs_get_the_chosen_heading_as_a_unit_vector():
    cfg = EnvConfig(n_particles=200, bins=20, obs_bins=10, action_space="continuous")
    env = RadiolocationEnv(cfg, batch_size=[2], seed=0, emit_state=True)
    out = MCTSPolicy(cfg, iterations=8, depth=2, particles=40)(env.reset())
    norm = out["action"].norm(dim=-1)
    assert out["action"].shape == (2, 2) and bool((((norm - 1).abs() < 1e-5) | (norm == 0)).all())
    env.step(out)


def test_sparse_entropy_equals_the_histogram_entropy():
    gen = torch.Generator().manual_seed(0)
    particles = torch.rand(4, 3, 300, generator=gen) * 200.0
    particles[:2, 1, :150] = 50.0  # many particles in one cell
    weights = torch.softmax(torch.randn(3, 5, 300, generator=gen) * 3, -1)
    got = sparse_entropy_norm(belief_fns.bin_index(particles, 200.0, 20), 20, weights)
    for x in range(5):
        want = belief_fns.entropy_norm(belief_fns.histogram(particles, 200.0, 20, weights[:, x].contiguous()))
        torch.testing.assert_close(got[:, x], want, atol=1e-5, rtol=0)


def test_systematic_subsample_draws_every_particle_floor_or_ceil_of_n_times_its_weight():
    gen = torch.Generator().manual_seed(1)
    particles = torch.rand(2, 1000, 4, generator=gen) * 100
    particles[..., 0] = torch.arange(1000.0)  # each particle carries its index
    weights = torch.softmax(torch.randn(2, 1000, generator=gen) * 2, -1)
    sub = systematic_subsample(particles, weights, 500, torch.rand(2, generator=gen))
    assert sub.shape == (4, 2, 500)
    for row in range(2):
        counts = torch.bincount(sub[0, row].long(), minlength=1000).float()
        expected = 500 * weights[row]
        # Systematic resampling: floor or ceil of n w_i (1e-3 for float32 rounding of the CDF).
        assert bool((counts - expected).abs().max() < 1.0 + 1e-3)
        torch.testing.assert_close(sub[1:, row], particles[row, sub[0, row].long(), 1:].T)


@pytest.mark.parametrize(
    "params, field",
    [
        ({"iterations": 0}, "iterations"),
        ({"depth": 0}, "depth"),
        ({"particles": -1}, "particles"),
        ({"discount": 0.0}, "discount"),
        ({"discount": 1.5}, "discount"),
        ({"exploration": -1.0}, "exploration"),
        ({"branches": 0}, "branches"),
        ({"rollout": "smart"}, "rollout"),
    ],
)
def test_bad_parameters_raise_a_value_error_naming_the_field(params, field):
    with pytest.raises(ValueError, match=f"MCTSPolicy.{field}"):
        MCTSPolicy(SMALL, **params)


def test_specs_build_the_planner_and_unknown_parameters_are_listed():
    prepared = prepare_policy(parse_policy_spec("mcts:iterations=7:depth=3:particles=50:rollout=random"), SMALL)
    module = prepared.make_module(0)
    assert prepared.needs_state and (module.iterations, module.depth, module.n_particles) == (7, 3, 50)
    with pytest.raises(ValueError, match="iterations"):
        make_planner("mcts", SMALL, iters=3)


def test_compare_runs_the_tree_planner_and_shielded_policies(tmp_path, capsys):
    argv = [
        "compare",
        "--policies",
        "greedy:K=1,mcts:iterations=4:depth=2:particles=40,random+shield,mcts:iterations=4:depth=2:particles=40+shield",
        "--episodes",
        "2",
        "--chunk-size",
        "2",
        "--out",
        str(tmp_path),
        "--latency-batches",
        "",
        "--no-figures",
        "--no-progress",
        *("--set", "n_particles=200", "--set", "bins=20", "--set", "obs_bins=10", "--set", "horizon=22"),
    ]
    assert cli.main(argv) == 0
    rows = (tmp_path / "table.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == [
        "greedy:K=1",
        "mcts:iterations=4:depth=2:particles=40",
        "random+shield",
        "mcts:iterations=4:depth=2:particles=40+shield",
    ]


def test_compare_help_lists_the_planner_parameters(capsys):
    with pytest.raises(SystemExit):
        cli.main(["compare", "--help"])
    text = capsys.readouterr().out
    for word in ("mcts", "iterations", "depth", "rollout", "samples", "+shield", "threshold"):
        assert word in text, word


def test_the_planner_benchmark_prints_one_row_per_spec(tmp_path, capsys):
    out = tmp_path / "latency.md"
    argv = ["bench", "planners", "--policies", "greedy:K=1,mcts:iterations=2:depth=1:particles=30"]
    assert cli.main([*argv, "--batch", "1,2", "--reps", "1", "--warmup", "0", "--out", str(out)]) == 0
    rows = [line for line in out.read_text().splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == ["greedy:K=1", "mcts:iterations=2:depth=1:particles=30"]
    assert all(len(r.split("|")) == 7 for r in rows)  # the name and two cells per batch size
