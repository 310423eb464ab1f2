"""The tree planner with a learned prior at its root (``mcts...+prior:<learned spec>``), and the
eq. 10 weights of a planner spec (``l1``/``l2``/``l3``)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from bearingrl import EnvConfig, cli
from bearingrl.envs import RadiolocationEnv
from bearingrl.evaluation.policy_spec import PolicyError, parse_policy_spec, prepare_policy
from bearingrl.policies import MCTSPolicy, make_planner
from bearingrl.policies.guided import PriorGuidedTree

SMALL = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=8)
PRIOR = "pretrained:sac_entropy_shield_front_back_avg5"


class FixedScores(torch.nn.Module):
    """Scores ``table [B, A]`` whatever the observation."""

    def __init__(self, table: torch.Tensor):
        super().__init__()
        self.table = table

    def forward(self, seeker: torch.Tensor) -> torch.Tensor:
        return self.table.clone()


def _prior(table: torch.Tensor, key: str = "logits") -> TensorDictModule:
    return TensorDictModule(FixedScores(table), in_keys=[("state", "seeker")], out_keys=[key])


def _state(batch: int, seed: int = 0) -> TensorDict:
    env = RadiolocationEnv(SMALL, batch_size=[batch], seed=seed, emit_state=True)
    td = env.reset()
    for _ in range(2):
        td = env.step(td.set("action", torch.zeros(batch, dtype=torch.int64)))["next"]
    return td


@pytest.mark.parametrize("key", ["logits", "action_value"])
def test_a_one_iteration_tree_takes_the_prior_s_best_action_where_alone_it_takes_another(key):
    """With one iteration progressive widening lets the root try its best-ranked action only, so
    the decision is whatever ranks the root: greedy's estimate alone, the prior's scores when
    guided. The prior favours, in every env, an action the tree alone does not take."""
    td = _state(6)
    plain = MCTSPolicy(SMALL, iterations=1, depth=2, particles=50, seed=3)(td.clone())["action"]
    wanted = (plain + 1 + torch.arange(6)) % SMALL.n_actions
    table = torch.nn.functional.one_hot(wanted, SMALL.n_actions).float() * 5.0
    tree = MCTSPolicy(SMALL, iterations=1, depth=2, particles=50, seed=3)
    out = PriorGuidedTree(_prior(table, key), tree)(td.clone())
    assert torch.equal(out["action"], wanted)
    assert torch.isfinite(out["action_value"].gather(1, wanted[:, None])).all()
    assert "logits" not in out.keys()  # the prior's output stays out of the env's TensorDict


def test_the_tree_overrules_the_prior_where_its_look_ahead_says_otherwise():
    """The prior only orders the search. The belief is a ring 18 m around the seeker (d = 15 m,
    5 m a step): every move brings part of it within d, staying put keeps it all outside, so
    with a heavy collision weight the null action is the only good one. The prior ranks heading
    0 first and the null action second: the guided tree still stays put."""
    angle = torch.arange(200) * (2 * torch.pi / 200)
    ring = torch.stack(
        (100 + 18 * torch.cos(angle), 100 + 18 * torch.sin(angle), torch.zeros(200), torch.zeros(200)), -1
    )
    td = TensorDict(
        {
            "state": {
                "particles": ring[None],
                "weights": torch.full((1, 200), 1 / 200),
                "seeker": torch.tensor([[100.0, 100.0, 0.0]]),
            }
        },
        batch_size=[1],
    )
    null = SMALL.n_headings
    table = torch.zeros(1, SMALL.n_actions)
    table[0, 0], table[0, null] = 10.0, 5.0
    tree = MCTSPolicy(SMALL, iterations=150, depth=2, particles=200, lambdas=(1.0, 1.0, 10.0), seed=1)
    out = PriorGuidedTree(_prior(table), tree)(td)
    assert out["action"].item() == null
    assert out["action_value"][0, null] > out["action_value"][0, 0]


def test_a_prior_without_scores_or_of_another_width_is_refused_by_name():
    td = _state(2)
    tree = MCTSPolicy(SMALL, iterations=2, depth=2, particles=40)
    with pytest.raises(ValueError, match="logits"):
        PriorGuidedTree(_prior(torch.zeros(2, SMALL.n_actions), key="action"), tree)(td.clone())
    with pytest.raises(ValueError, match="n_headings"):
        PriorGuidedTree(_prior(torch.zeros(2, 5)), tree)(td.clone())
    with pytest.raises(ValueError, match="MCTSPolicy"):
        PriorGuidedTree(_prior(torch.zeros(2, 5)), make_planner("greedy", SMALL))
    with pytest.raises(ValueError, match="root_prior"):
        tree.search(torch.zeros(2, 200, 4), torch.full((2, 200), 1 / 200), torch.zeros(2, 3), torch.zeros(3, 4))


@pytest.mark.parametrize(
    "text, message",
    [
        ("greedy+prior:" + PRIOR, "mcts"),
        ("mcts:iterations=3+prior:greedy", "learned"),
        ("mcts:iterations=3+prior:", "needs"),
        ("+prior:" + PRIOR, "needs"),
    ],
)
def test_bad_guided_specs_are_refused_before_any_work(text, message):
    with pytest.raises(ValueError, match=message):
        parse_policy_spec(text)


def test_a_guided_spec_builds_the_tree_over_the_learned_policy_s_env():
    spec = parse_policy_spec("mcts:iterations=3:depth=2:seed=2+prior:" + PRIOR)
    assert spec.kind == "guided" and spec.params == {"prior": PRIOR}
    world = EnvConfig(sensor="front_back")
    prepared = prepare_policy(spec, world)
    learned = prepare_policy(PRIOR, world)
    module = prepared.make_module(5)
    assert isinstance(module, PriorGuidedTree) and (module.tree.iterations, module.tree.depth) == (3, 2)
    assert prepared.needs_state and prepared.make_transform is not None
    assert prepared.env_config == learned.env_config
    assert prepared.fingerprint != learned.fingerprint and "ranked by" in prepared.description
    with pytest.raises(PolicyError, match="depth"):
        prepare_policy("mcts:depth=0+prior:" + PRIOR, world)


def test_compare_runs_a_guided_tree_end_to_end(tmp_path):
    spec = "mcts:iterations=3:depth=2:particles=40+prior:" + PRIOR
    argv = ["compare", "--eval-set", "front_back", "--policies", f"greedy:K=1,{spec}", "--episodes", "2"]
    argv += ["--chunk-size", "2", "--out", str(tmp_path), "--latency-batches", "", "--no-figures", "--no-progress"]
    argv += ["--set", "horizon=22"]
    assert cli.main(argv) == 0
    rows = (tmp_path / "table.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["greedy:K=1", spec]


# ---------------------------------------------------------------- eq. 10's weights in a spec


def test_l1_l2_l3_set_one_weight_each_and_the_others_stay_the_config_s():
    cfg = EnvConfig(lambda_entropy=2.0)
    assert make_planner("mcts", cfg, iterations=2, l2=5).lambdas == (2.0, 5.0, 1.0)
    assert make_planner("greedy", cfg, l3=0).lambdas == (2.0, 1.0, 0.0)
    prepared = prepare_policy("mcts:iterations=2:l1=3:l3=4", cfg)
    assert prepared.make_module(0).lambdas == (3.0, 1.0, 4.0)
    assert prepared.fingerprint != prepare_policy("mcts:iterations=2", cfg).fingerprint


@pytest.mark.parametrize(
    "name, params, message",
    [
        ("mcts", {"l2": "x"}, "l1, l2, l3"),
        ("mcts", {"l1": float("inf")}, "l1, l2, l3"),
        ("mcts", {"l1": 2e6}, "l1, l2, l3"),
        ("mcts", {"l1": 1, "lambdas": (1, 1, 1)}, "not both"),
        ("greedy", {"lambdas": (1, 1)}, "three numbers"),
        ("orbit", {"l1": 2}, "weights"),
        ("mcts", {"l4": 2}, "l3"),
    ],
)
def test_bad_weights_are_refused_by_name(name, params, message):
    with pytest.raises(ValueError, match=message):
        make_planner(name, SMALL, **params)


def test_compare_help_names_the_prior_and_the_weights(capsys):
    with pytest.raises(SystemExit):
        cli.main(["compare", "--help"])
    text = capsys.readouterr().out
    for word in ("+prior:", "l1|l2|l3"):
        assert word in text, word


def test_the_planner_benchmark_times_a_guided_tree_in_the_world_it_names(tmp_path):
    """``bench planners`` builds each policy's env as the evaluator does (the prior reads the
    learner's features and keeps to its shield), in the world of ``--eval-set``; it failed on the
    learner's missing ``belief_features`` when it built the bare v1 env."""
    out = tmp_path / "latency.md"
    spec = "mcts:iterations=2:depth=1:particles=40+prior:" + PRIOR
    argv = ["bench", "planners", "--eval-set", "front_back", "--policies", f"greedy:K=1,{spec}"]
    assert cli.main([*argv, "--batch", "1,2", "--reps", "1", "--warmup", "0", "--out", str(out)]) == 0
    text = out.read_text()
    assert "world of eval set 'front_back'" in text
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == ["greedy:K=1", spec]
    assert all(len(r.split("|")) == 7 for r in rows)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--policies", "greedy:K=1,bogus"], "--policies"),
        (["--policies", "mcts:depth=0+prior:" + PRIOR], "--policies"),
        (["--eval-set", "no_such_world"], "--eval-set"),
        (["--batch", "0"], "--batch"),
    ],
)
def test_the_planner_benchmark_refuses_bad_input_by_flag_before_timing(argv, flag, tmp_path, capsys):
    out = tmp_path / "latency.md"
    assert cli.main(["bench", "planners", *argv, "--reps", "1", "--out", str(out)]) == 2
    err = capsys.readouterr()
    assert f"argument {flag}:" in err.err
    assert "| planner |" not in err.out and not out.exists()
