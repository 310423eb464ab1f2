"""Belief-space expert iteration (bearingrl.expert_iteration, ``bearingrl expert-iteration``), the
policy-value network (bearingrl.policies.policy_value) and the tree that reads it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import yaml

from bearingrl.cli import main as bearingrl_main
from bearingrl.config import EnvConfig
from bearingrl.envs import RadiolocationEnv
from bearingrl.evaluation.eval_set import eval_set_path
from bearingrl.evaluation.policy_spec import PolicyError, prepare_policy
from bearingrl.expert_iteration import (
    ExItConfig,
    ExpertIteration,
    discounted_returns,
    read_log,
    search_targets,
)
from bearingrl.policies import make_planner
from bearingrl.policies.greedy import read_belief_state
from bearingrl.policies.mcts import MCTSPolicy
from bearingrl.policies.policy_value import (
    PolicyValueNet,
    belief_summary,
    heading_index,
    load_network,
    save_network,
    to_absolute,
    to_relative,
)

WORLD = {"n_particles": 200, "horizon": 12, "domain_size_m": 120.0, "backend": "eager"}


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory):
    """A validation set of suite v2's front/back world, shrunk: 4 episodes of 12 steps."""
    data = yaml.safe_load(eval_set_path("v2val_front_back").read_text())
    data.update(name="tiny_front_back", episodes=4, chunk_size=2, burn_in_steps=3)
    data["env"].update(WORLD)
    path = tmp_path_factory.mktemp("sets") / "tiny_front_back.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def tiny_settings(tiny_set, **kw) -> ExItConfig:
    base = dict(eval_set=tiny_set, rounds=2, num_envs=3, iterations=3, depth=3, particles=30, epochs=2,
                batch_size=16, val_episodes=2, hidden=[16])  # fmt: skip
    return ExItConfig(**{**base, **kw})


def config() -> EnvConfig:
    return EnvConfig(sensor="front_back", **WORLD)


def network_file(tmp_path, preferred: int | None = None, value: float = 0.0, name: str = "net.pt"):
    """A network whose logits prefer ``preferred`` by far (or are flat) and whose value is ``value``."""
    cfg = config()
    net = PolicyValueNet(cfg.n_headings + 1, (8,))
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        if preferred is not None:
            net.policy_head.bias[preferred] = 50.0
        net.value_head.bias.fill_(value)
    return save_network(tmp_path / name, net, cfg, {"made": "by a test"})


def belief_state(cfg: EnvConfig, batch: int = 3, steps: int = 4, seed: int = 0):
    env = RadiolocationEnv(cfg, batch_size=[batch], seed=seed, emit_state=True)
    td = env.reset()
    for _ in range(steps):
        td = env.step(td.set("action", torch.randint(cfg.n_headings + 1, (batch,)))).get("next").clone()
    return td


# ------------------------------------------------------------------ the targets


def test_the_policy_target_is_visits_times_softmax_of_scaled_q_over_the_visited_actions():
    q = torch.tensor([[1.0, 3.0, 2.0, 0.0], [0.5, 0.5, 0.0, 0.0]])
    visits = torch.tensor([[1.0, 4.0, 2.0, 0.0], [3.0, 1.0, 0.0, 0.0]])
    target = search_targets(q, visits, tau=0.5, zq=1.0, zn=1.0)
    scaled = torch.tensor([0.0, 1.0, 0.5])  # Q over its range among the visited
    expected = visits[0, :3] * torch.exp(scaled / 0.5)
    assert torch.allclose(target[0, :3], expected / expected.sum())
    assert target[0, 3] == 0 and target[1, 2:].eq(0).all()
    assert torch.allclose(target.sum(-1), torch.ones(2))
    assert torch.allclose(search_targets(q, visits, 0.5, zq=0.0, zn=1.0)[1], torch.tensor([0.75, 0.25, 0, 0]))
    flat_n = search_targets(q, visits, 0.5, zq=1.0, zn=0.0)[0]  # Q alone: the best visited action leads
    assert flat_n.argmax() == 1 and flat_n[3] == 0


def test_returns_are_the_discounted_sums_of_the_rewards_that_followed_with_the_tail_bootstrapped():
    gen = np.random.default_rng(0)
    rewards, tail, g = gen.normal(size=(7, 3)), gen.normal(size=3), 0.9
    out = discounted_returns(torch.as_tensor(rewards), torch.as_tensor(tail), g).numpy()
    for t in range(7):
        expected = sum(g**k * rewards[t + k] for k in range(7 - t)) + g ** (7 - t) * tail
        np.testing.assert_allclose(out[t], expected, rtol=1e-12)


# ------------------------------------------------------------------ the network


def test_the_summary_is_the_same_for_a_belief_turned_with_the_seeker():
    cfg = config()
    td = belief_state(cfg)
    particles, weights, seeker = read_belief_state(td, "test")
    centre = cfg.domain_size_m / 2
    seeker = seeker.clone()
    seeker[:, :2] = centre  # at the centre the walls turn with the belief too
    summary = belief_summary(particles, weights, seeker, cfg)
    turn = math.pi / 2  # a quarter turn clockwise (east of north) of everything about the centre
    rot = torch.tensor([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    turned = particles.clone()
    turned[..., :2] = (particles[..., :2] - centre) @ rot.T + centre
    turned[..., 2:] = particles[..., 2:] @ rot.T
    turned_seeker = seeker.clone()
    turned_seeker[:, 2] = seeker[:, 2] + turn
    assert torch.allclose(belief_summary(turned, weights, turned_seeker, cfg), summary, atol=1e-4)
    # the belief mean's offset along the heading, by hand
    mean = (particles[..., :2] * weights[..., None]).sum(-2) - seeker[:, :2]
    forward = mean[:, 0] * seeker[:, 2].cos() + mean[:, 1] * seeker[:, 2].sin()
    assert torch.allclose(summary[:, 0], forward / cfg.domain_size_m, atol=1e-5)


def test_relative_scores_turn_with_the_heading_and_back():
    seeker = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, math.radians(90)], [0.0, 0.0, math.radians(355)]])
    relative = torch.zeros(3, 25)
    relative[:, 0] = 1.0  # straight ahead
    relative[:, 6] = 0.5  # 90 degrees to the right
    relative[:, 24] = 0.25  # the null action
    absolute = to_absolute(relative, seeker)
    assert absolute.argmax(-1).tolist() == [0, 6, 0]  # 355 degrees is nearest heading 0 (360)
    assert absolute[:, 24].tolist() == [0.25] * 3 and absolute[1, 12] == 0.5
    assert torch.equal(to_relative(absolute, seeker), relative)


def test_a_network_file_round_trips_and_bad_files_are_named(tmp_path):
    path = network_file(tmp_path, preferred=3, value=2.0)
    net, payload = load_network(path, n_actions=config().n_headings + 1)
    assert payload["info"] == {"made": "by a test"} and net.policy_head.bias[3] == 50.0
    with pytest.raises(ValueError, match="scores 25 actions, the env has 9"):
        load_network(path, n_actions=9)
    with pytest.raises(ValueError, match="no such file"):
        load_network(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="junk.pt.*not a readable network"):
        load_network(tmp_path / "junk.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a policy-value network"):
        load_network(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="PolicyValueNet.hidden"):
        PolicyValueNet(25, (0,))


def test_pvnet_acts_on_its_logits_and_its_fingerprint_follows_the_file(tmp_path):
    cfg = config()
    path = network_file(tmp_path, preferred=5)
    prepared = prepare_policy(f"pvnet:file={path}", cfg)
    state = belief_state(cfg)
    td = prepared.make_module(0)(state.clone())
    expected = (5 + heading_index(state["state", "seeker"], cfg.n_headings)) % cfg.n_headings  # 5 to the right
    assert torch.equal(td["action"], expected) and td["action_value"].shape == (3, 25)
    network_file(tmp_path, preferred=6)  # the same path, other weights
    assert prepare_policy(f"pvnet:file={path}", cfg).fingerprint != prepared.fingerprint
    with pytest.raises(PolicyError, match="no such file"):
        prepare_policy(f"pvnet:file={tmp_path / 'missing.pt'}", cfg)
    with pytest.raises(ValueError, match="discrete"):
        make_planner("pvnet", EnvConfig(action_space="continuous", **WORLD), file=str(path))


# ------------------------------------------------------------------ the tree with a network


def test_the_networks_logits_rank_the_roots_actions(tmp_path):
    cfg = config()
    tree = MCTSPolicy(cfg, iterations=1, depth=2, particles=30, net=str(network_file(tmp_path, preferred=7)))
    state = belief_state(cfg)
    expected = (7 + heading_index(state["state", "seeker"], cfg.n_headings)) % cfg.n_headings
    assert torch.equal(tree.act(state.clone())["action"], expected)  # one simulation: the top-ranked action
    greedy_ranked = MCTSPolicy(cfg, iterations=1, depth=2, particles=30, net_prior=False,
                               net=str(network_file(tmp_path, preferred=7)))  # fmt: skip
    plain = MCTSPolicy(cfg, iterations=1, depth=2, particles=30)
    assert torch.equal(greedy_ranked.act(state.clone())["action"], plain.act(state.clone())["action"])


def test_a_simulation_ends_at_the_trees_edge_with_the_networks_value(tmp_path, monkeypatch):
    cfg = config()
    td = belief_state(cfg)
    particles, weights, seeker = read_belief_state(td, "test")
    q = {}
    for value in (0.0, 10.0):
        tree = MCTSPolicy(cfg, iterations=1, depth=5, particles=30, discount=0.9, seed=4,
                          net=str(network_file(tmp_path, preferred=2, value=value, name=f"v{value}.pt")))  # fmt: skip
        monkeypatch.setattr(tree, "rollout_action", lambda *a: pytest.fail("a rollout past the tree's edge"))
        values, visits = tree.search(particles, weights, seeker)
        q[value] = values.gather(1, visits.argmax(-1, keepdim=True))[:, 0]  # the one visited action
    # one simulation: the root's edge is the tree's edge, so Q = r + gamma V(child)
    assert torch.allclose(q[10.0] - q[0.0], torch.full((3,), 9.0), atol=1e-4)


def test_a_tree_with_a_network_of_another_action_count_is_refused(tmp_path):
    cfg = EnvConfig(sensor="front_back", n_headings=8, **WORLD)
    with pytest.raises(ValueError, match="scores 25 actions, the env has 9"):
        MCTSPolicy(cfg, net=str(network_file(tmp_path)))
    with pytest.raises(PolicyError, match="no such file"):
        prepare_policy(f"mcts:net={tmp_path / 'missing.pt'}", cfg)


# ------------------------------------------------------------------ the loop


def test_the_loop_writes_a_network_per_round_and_its_curve(tiny_set, tmp_path):
    loop = ExpertIteration(tiny_settings(tiny_set), tmp_path / "run")
    net = loop.run(log=lambda line: None)
    rows = read_log(tmp_path / "run")
    assert [r["round"] for r in rows] == ["1", "2"] and [r["guided"] for r in rows] == ["False", "True"]
    assert all(int(r["targets"]) == 3 * 12 for r in rows) and rows[1]["targets_fitted"] == str(2 * 3 * 12)
    for r in rows:
        greedy, net_m, delta = float(r["val_greedy_m"]), float(r["val_net_m"]), float(r["val_net_delta_m"])
        assert math.isclose(net_m - greedy, delta, rel_tol=1e-4, abs_tol=1e-4)
        assert float(r["val_net_delta_low"]) <= delta <= float(r["val_net_delta_high"])
    assert (tmp_path / "run" / "net_r1.pt").is_file() and (tmp_path / "run" / "net_r2.pt").is_file()
    a, _ = load_network(net)
    b, _ = load_network(tmp_path / "run" / "net_r2.pt")
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


def test_a_killed_loop_resumes_at_its_last_round_with_the_same_numbers(tiny_set, tmp_path, monkeypatch):
    whole = ExpertIteration(tiny_settings(tiny_set), tmp_path / "whole")
    whole.run(log=lambda line: None)
    part = ExpertIteration(tiny_settings(tiny_set), tmp_path / "part")
    search = ExpertIteration.search

    def killed_in_round_2(self, r, net):
        if r == 1:
            raise KeyboardInterrupt
        return search(self, r, net)

    monkeypatch.setattr(ExpertIteration, "search", killed_in_round_2)
    with pytest.raises(KeyboardInterrupt):
        part.run(log=lambda line: None)
    monkeypatch.setattr(ExpertIteration, "search", search)
    assert len(read_log(tmp_path / "part")) == 1
    with pytest.raises(ValueError, match="--resume"):
        ExpertIteration(tiny_settings(tiny_set), tmp_path / "part")
    with pytest.raises(ValueError, match="other settings.*epochs"):
        ExpertIteration(tiny_settings(tiny_set, epochs=3), tmp_path / "part", resume=True)
    ExpertIteration(tiny_settings(tiny_set), tmp_path / "part", resume=True).run(log=lambda line: None)
    for w, p in zip(read_log(tmp_path / "whole"), read_log(tmp_path / "part")):
        assert {k: v for k, v in w.items() if k != "seconds"} == {k: v for k, v in p.items() if k != "seconds"}
    a = torch.load(tmp_path / "whole" / "net.pt", weights_only=True)["weights"]
    b = torch.load(tmp_path / "part" / "net.pt", weights_only=True)["weights"]
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize(
    "field, value",
    [("rounds", 0), ("discount", 1.0), ("tau", 0.0), ("zq", -1), ("hidden", [0]), ("shield", "yes"), ("epochs", 1.5)],
)
def test_bad_settings_name_their_field(field, value):
    with pytest.raises(ValueError, match=f"ExItConfig.{field}"):
        ExItConfig(**{field: value})


def test_the_command_refuses_bad_flags_in_one_line_before_any_work(tmp_path, capsys):
    assert bearingrl_main(["expert-iteration", "--name", "x", "--tau", "-1", "--run-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--tau" in err and not any(tmp_path.iterdir())
    too_many = ["expert-iteration", "--name", "x", "--val-episodes", "5000", "--run-dir", str(tmp_path)]
    assert bearingrl_main(too_many) == 2
    assert "val_episodes must be in [0, 1000]" in capsys.readouterr().err and not any(tmp_path.iterdir())


def test_the_particle_encoder_reads_the_weighted_belief_in_any_order(tmp_path):
    cfg = config()
    particles, weights, seeker = read_belief_state(belief_state(cfg), "test")
    torch.manual_seed(0)
    net = PolicyValueNet(25, (16,), particle_width=8)
    logits, value = net.evaluate(particles, weights, seeker, cfg)
    order = torch.randperm(particles.shape[1])
    shuffled = net.evaluate(particles[:, order], weights[:, order], seeker, cfg)
    assert torch.allclose(shuffled[0], logits, atol=1e-5) and torch.allclose(shuffled[1], value, atol=1e-5)
    # a particle of weight 2w reads as two of weight w
    doubled_p = torch.cat((particles, particles[:, :1]), 1)
    doubled_w = torch.cat((weights, weights[:, :1]), 1)
    doubled_w[:, 0] /= 2
    doubled_w[:, -1] /= 2
    assert torch.allclose(net.evaluate(doubled_p, doubled_w, seeker, cfg)[0], logits, atol=1e-5)
    path = save_network(tmp_path / "p.pt", net, cfg, {})
    assert load_network(path)[0].particle_width == 8
    assert MCTSPolicy(cfg, iterations=2, depth=2, particles=30, net=str(path)).act(belief_state(cfg))[
        "action"
    ].shape == (3,)


def test_a_loop_with_the_particle_encoder_fits_on_the_resampled_points(tiny_set, tmp_path):
    loop = ExpertIteration(tiny_settings(tiny_set, rounds=1, particle_width=8, train_particles=16), tmp_path / "p")
    loop.run(log=lambda line: None)
    points = loop.state["data"][0]["points"]
    assert points.shape == (3 * 12, 16, 4) and torch.isfinite(points).all()
    assert load_network(tmp_path / "p" / "net.pt")[0].particle_width == 8


def test_a_loop_with_the_gumbel_root_trains_on_its_improved_policy(tiny_set, tmp_path):
    settings = tiny_settings(tiny_set, rounds=2, root="gumbel", considered=4, iterations=4)
    loop = ExpertIteration(settings, tmp_path / "g")
    loop.run(log=lambda line: None)
    target = loop.state["data"][0]["policy"]
    assert torch.allclose(target.sum(-1), torch.ones(len(target))) and (target > 0).all()  # softmax: every action
    assert "root=gumbel:considered=4" in settings.tree_spec("x.pt")


def test_pooled_searches_sum_the_visits_and_weigh_the_values_by_them():
    from bearingrl.expert_iteration import pooled_search

    cfg = config()
    particles, weights, seeker = read_belief_state(belief_state(cfg), "test")
    trees = [MCTSPolicy(cfg, iterations=4, depth=2, particles=30, seed=k) for k in range(3)]
    pooled = pooled_search(trees, particles, weights, seeker)
    alone = [MCTSPolicy(cfg, iterations=4, depth=2, particles=30, seed=k).search_roots(particles, weights, seeker)
             for k in range(3)]  # fmt: skip
    visits = sum(a.visits for a in alone)
    assert torch.equal(pooled.visits, visits) and pooled.visits.sum(-1).tolist() == [12.0] * 3
    q = sum(a.q * a.visits for a in alone) / visits.clamp_min(1.0)
    assert (
        torch.allclose(pooled.q, q)
        and (visits.gather(1, pooled.action[:, None]) == visits.amax(-1, keepdim=True)).all()
    )
    with pytest.raises(ValueError, match="search_repeats"):
        ExItConfig(search_repeats=2, root="gumbel")
