"""Evaluation: metrics on hand-made trajectories, intervals on known samples, the harness."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModuleBase

from bearingrl import EnvConfig
from bearingrl.evaluation.eval_set import chunk_seeds, load_eval_set
from bearingrl.evaluation.evaluator import evaluate, measure_latency, record_episode
from bearingrl.evaluation.policy_spec import PolicyError, parse_policy_list, parse_policy_spec, prepare_policy
from bearingrl.stats.metrics import (
    StepRecords,
    aggregate,
    binomial_cdf,
    episode_metrics,
    mean_ci,
    median_ci_censored,
    paired_difference,
    step_fraction_ci,
    student_t_quantile,
    wilson_ci,
)

SMALL = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=25)


def _records(err, near=None, entropy_norm=None, terms=(0.5, 0.25, 1.0)):
    err = np.asarray(err, dtype=np.float64)
    shape = err.shape
    return StepRecords(
        entropy=np.full(shape, terms[0]),
        tracking=np.full(shape, terms[1]),
        collision=np.full(shape, terms[2]),
        tracking_error_m=err,
        near_collision=np.zeros(shape, bool) if near is None else np.asarray(near, bool),
        entropy_norm=np.zeros(shape) if entropy_norm is None else np.asarray(entropy_norm, dtype=np.float64),
    )


# ----------------------------------------------------------------------------- metrics, by hand


def test_tracking_error_burn_in_excludes_exactly_the_first_steps():
    err = np.arange(1.0, 31.0)[None]  # the error at step t is t, 30 steps
    m = episode_metrics(_records(err), burn_in_steps=20)
    assert m["tracking_error_burn_in_m"][0] == pytest.approx(np.mean(np.arange(21.0, 31.0)))  # 25.5
    assert m["tracking_error_all_m"][0] == pytest.approx(15.5)
    assert m["tracking_error_final_m"][0] == 30.0
    assert math.isnan(episode_metrics(_records(err[:, :20]), burn_in_steps=20)["tracking_error_burn_in_m"][0])


def test_return_sums_the_eq10_terms_with_unit_lambdas():
    m = episode_metrics(_records(np.zeros((2, 10)), terms=(0.5, 0.25, 1.0)))
    assert np.allclose(m["return_eq10"], 17.5)


def test_near_collision_fraction_and_share():
    near = np.zeros((3, 10), bool)
    near[0, [2, 5]] = True
    near[2, 9] = True
    m = episode_metrics(_records(np.zeros((3, 10)), near=near))
    assert np.allclose(m["near_collision_step_fraction"], [0.2, 0.0, 0.1])
    assert list(m["any_near_collision"]) == [True, False, True]
    assert aggregate(m)["any_near_collision"].value == pytest.approx(2 / 3)


def test_time_to_confidence_is_the_first_step_and_censored_when_never_reached():
    h = np.zeros((4, 10))
    h[0, 3:] = 0.6  # first >= 0.5 at step 4
    h[1, 0] = 0.5  # at step 1 (>= counts)
    h[1, 1:] = 0.2
    h[2, 7] = 0.9  # step 8
    # row 3 never
    m = episode_metrics(_records(np.zeros((4, 10)), entropy_norm=h), confidence_threshold=0.5)
    assert list(m["time_to_confidence_steps"]) == [4.0, 1.0, 8.0, math.inf]
    assert list(m["reached_confidence"]) == [True, True, True, False]
    summary = aggregate(m)
    assert summary["time_to_confidence_steps"].value == 6.0  # (4 + 8) / 2 of [1, 4, 8, inf]
    assert summary["reached_confidence"].value == 0.75


def test_median_time_is_censored_when_fewer_than_half_reach_confidence():
    est = median_ci_censored([3.0, math.inf, math.inf, 5.0, math.inf])
    assert math.isinf(est.value)


# ----------------------------------------------------------------------------- intervals on known samples


def test_t_interval_on_a_known_sample():
    est = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    # mean 3, s = sqrt(2.5), t_{0.975, 4} = 2.776445: half width 1.963243
    assert est.value == 3.0
    assert est.low == pytest.approx(3.0 - 1.963243, abs=1e-6)
    assert est.high == pytest.approx(3.0 + 1.963243, abs=1e-6)
    assert mean_ci([-1.0, 0.0, 1.0], low=0.0).low == 0.0  # clipped to the metric's range


@pytest.mark.parametrize(("df", "quantile"), [(1, 12.706205), (4, 2.776445), (10, 2.228139), (99, 1.984217)])
def test_student_t_quantiles_match_tables(df, quantile):
    assert student_t_quantile(0.975, df) == pytest.approx(quantile, abs=1e-6)


def test_wilson_interval_on_a_known_share():
    est = wilson_ci(5, 100)
    assert (est.low, est.high) == (pytest.approx(0.021544, abs=1e-6), pytest.approx(0.111750, abs=1e-6))
    assert wilson_ci(0, 10).low == 0.0 and wilson_ci(10, 10).high == 1.0


def test_paired_t_interval_on_a_known_sample():
    reference = np.array([1.0, 2.0, 2.0, 3.0, 4.0, 9.0])
    values = np.array([3.0, 5.0, 4.0, 6.0, 7.0, np.nan])  # the NaN pair is dropped
    est = paired_difference(values, reference)
    # d = [2, 3, 2, 3, 3]: mean 2.6, s = sqrt(0.3), t_{0.975, 4} = 2.776445: half width 0.680087
    assert (est.value, est.n) == (pytest.approx(2.6), 5)
    assert (est.low, est.high) == (pytest.approx(1.919913, abs=1e-6), pytest.approx(3.280087, abs=1e-6))
    # unpaired, the same samples give a far wider interval (the episodes' spread does not cancel)
    assert mean_ci(values[:5]).high - mean_ci(values[:5]).low > 2 * (est.high - est.low)


def test_a_constant_paired_difference_has_a_zero_width_interval_at_its_value():
    reference = np.array([0.5, 7.0, 3.25, 12.0])
    est = paired_difference(reference - 0.25, reference)
    assert est.value == est.low == est.high == -0.25
    with pytest.raises(ValueError, match="same length|one length"):
        paired_difference([1.0, 2.0], [1.0])


def test_a_step_fraction_with_no_steps_has_an_upper_bound_above_zero():
    est = step_fraction_ci(np.zeros(20), steps_per_episode=100)
    # no spread to estimate a design effect from: Wilson on the 2000 pooled steps, z^2 / (n + z^2)
    z2 = 1.959964**2
    assert (est.value, est.low, est.n) == (0.0, 0.0, 20)
    assert est.high == pytest.approx(z2 / (2000 + z2), rel=1e-5) and est.high > 0.0
    assert aggregate(episode_metrics(_records(np.ones((20, 100)))), 100)["near_collision_step_fraction"].high > 0


def test_the_step_fraction_interval_counts_correlated_steps_less():
    # whole episodes near collision or not: the steps of an episode carry one draw between them
    # (design effect at its bound T), so the interval is the Wilson interval of 5 in 20 episodes
    whole = np.array([1.0] * 5 + [0.0] * 15)
    est = step_fraction_ci(whole, steps_per_episode=50)
    assert est.as_tuple() == pytest.approx(wilson_ci(5, 20).as_tuple(), abs=1e-12)
    # the same share spread evenly over the episodes: no design effect, Wilson on all 1000 steps
    even = step_fraction_ci(np.full(20, 0.25), steps_per_episode=50)
    assert even.as_tuple() == pytest.approx(wilson_ci(250, 1000).as_tuple(), abs=1e-12)
    assert even.high - even.low < est.high - est.low
    # unknown episode length: every episode counts as one trial
    assert step_fraction_ci(whole).as_tuple() == pytest.approx(wilson_ci(5, 20).as_tuple(), abs=1e-12)
    with pytest.raises(ValueError, match="steps_per_episode"):
        step_fraction_ci(whole, steps_per_episode=0)


def test_median_interval_uses_binomial_ranks():
    est = median_ci_censored(np.arange(1.0, 101.0))
    # n = 100: P(B <= 39) = 0.0176 <= 0.025 < P(B <= 40), so ranks 40 and 61.
    assert binomial_cdf(39, 100) <= 0.025 < binomial_cdf(40, 100)
    assert (est.value, est.low, est.high) == (50.5, 40.0, 61.0)


# ----------------------------------------------------------------------------- evaluation set and specs


def test_packaged_eval_set_is_the_default_world():
    s = load_eval_set("v1")
    assert (s.episodes, s.burn_in_steps, s.env) == (100, 20, EnvConfig(backend="eager"))
    seeds = chunk_seeds(s.seed, 5, 2)
    assert [b for _, b in seeds] == [2, 2, 1] and len({sd for sd, _ in seeds}) == 3
    with pytest.raises(ValueError, match="packaged sets"):
        load_eval_set("v999")


def test_policy_specs_parse():
    spec = parse_policy_spec("greedy:K=4:seed=2")
    assert (spec.kind, spec.name, spec.params) == ("planner", "greedy", {"K": 4, "seed": 2})
    assert parse_policy_spec("runs/dqn/checkpoint.pt").kind == "checkpoint"
    assert [s.label for s in parse_policy_list("random, greedy")] == ["random", "greedy"]
    with pytest.raises(ValueError, match="unique"):
        parse_policy_list("random,random")


def test_the_env_emits_the_state_keys_exactly_for_policies_whose_in_keys_read_them():
    """Derived from each module's ``in_keys``: the greedy planner reads ``("state", ...)``,
    the random one and a module reading only the observation do not."""
    assert prepare_policy("greedy:K=1", SMALL).needs_state is True
    assert prepare_policy("random", SMALL).needs_state is False
    assert prepare_policy(Raising(), SMALL).needs_state is False

    class ReadsParticles(Raising):
        in_keys = [("state", "particles")]

    assert prepare_policy(ReadsParticles(), SMALL).needs_state is True


# ----------------------------------------------------------------------------- the harness


def test_same_seed_gives_identical_metrics_and_every_policy_sees_the_same_episodes():
    a = evaluate("random", SMALL, episodes=3, seed=7, chunk_size=2)
    b = evaluate("random", SMALL, episodes=3, seed=7, chunk_size=2)
    for name in a.per_episode:
        assert np.array_equal(a.per_episode[name], b.per_episode[name])
    g = evaluate("greedy:K=1", SMALL, episodes=3, seed=7, chunk_size=2)
    # The target does not react to the seeker: the same seed gives the same target track.
    ta = np.stack([f["target"] for f in a.episode["frames"]])
    tg = np.stack([f["target"] for f in g.episode["frames"]])
    assert np.array_equal(ta, tg)
    assert not np.array_equal(a.per_episode["tracking_error_all_m"], g.per_episode["tracking_error_all_m"])
    assert a.records.tracking_error_m.shape == (3, SMALL.horizon)


class Raising(TensorDictModuleBase):
    in_keys, out_keys = ["seeker"], ["action"]

    def forward(self, td):
        raise RuntimeError("boom")


class OutOfRange(TensorDictModuleBase):
    in_keys, out_keys = ["seeker"], ["action"]

    def forward(self, td):
        return td.set("action", torch.full(td.batch_size, 99, dtype=torch.int64))


def test_a_raising_policy_gives_an_error_naming_it():
    with pytest.raises(PolicyError, match=r"policy 'Raising': raised RuntimeError: boom"):
        evaluate(Raising(), SMALL, episodes=2, seed=0)


def test_an_invalid_action_gives_an_error_naming_the_policy():
    message = r"policy 'OutOfRange': action must be in \[0, 24\] \(n_headings \+ null\), got 99"
    with pytest.raises(PolicyError, match=message):
        evaluate(OutOfRange(), SMALL, episodes=2, seed=0)


def test_a_missing_checkpoint_gives_an_error_naming_the_policy(tmp_path):
    missing = str(tmp_path / "nothing.pt")
    with pytest.raises(PolicyError, match="nothing.pt"):
        evaluate(missing, SMALL, episodes=1, seed=0)


def test_unknown_planner_parameters_are_a_policy_error():
    with pytest.raises(PolicyError, match="valid parameters"):
        evaluate("greedy:depth=3", SMALL, episodes=1, seed=0)


def test_latency_and_recorded_episodes():
    lat = measure_latency("random", SMALL, batch_size=4, decisions=3, warmup=1)
    assert lat["batch_size"] == 4 and lat["ms_per_env"] == pytest.approx(lat["ms_per_call"] / 4)
    ep = record_episode("random", SMALL, seed=3, steps=5)
    assert len(ep["frames"]) == 6 and ep["frames"][0]["particles"].shape == (200, 4)
    assert ep["episode_label"] == "env seed 3"


def test_an_episode_panel_labels_the_safe_distance_circle_and_the_estimate():
    from bearingrl.evaluation.episode_plot import draw_snapshot, pyplot

    ep = record_episode("random", SMALL, seed=3, steps=2)
    fig, ax = pyplot().subplots()
    draw_snapshot(ax, ep, 2)
    labels = ax.get_legend_handles_labels()[1]
    pyplot().close(fig)
    assert f"safe distance d = {SMALL.safe_distance_m:g} m" in labels and r"estimate $E[b]$" in labels


@pytest.mark.parametrize(
    ("episodes", "times", "expected"),
    [(1, 4, (4, 1)), (4, 4, (4, 1)), (5, 4, (3, 1)), (6, 4, (2, 2)), (12, 4, (1, 4)), (40, 4, (1, 4)), (3, 2, (2, 1))],
)
def test_the_episode_figure_keeps_near_sixteen_panels_for_any_number_of_policies(episodes, times, expected):
    from bearingrl.evaluation.episode_plot import progression_layout

    k, per_row = progression_layout(episodes, times)
    assert (k, per_row) == expected
    assert k * per_row <= max(4, k) and 1 <= k <= times


def test_the_episode_figure_of_twelve_policies_is_no_taller_than_of_four(tmp_path):
    from matplotlib.image import imread

    from bearingrl.evaluation.episode_plot import plot_progressions

    ep = record_episode("random", SMALL, seed=3, steps=3)
    heights = {}
    for n in (4, 12):
        episodes = [dict(ep, label=f"policy {i}") for i in range(n)]
        heights[n] = imread(plot_progressions(episodes, tmp_path / f"episodes{n}.png")).shape[:2]
    assert heights[12][0] <= heights[4][0] and heights[12][1] <= 1.2 * heights[4][1]
    with pytest.raises(ValueError, match="at least one episode"):
        from bearingrl.evaluation.episode_plot import progression_layout

        progression_layout(0, 4)


@pytest.mark.parametrize("algo", ["dqn", "td3"])
def test_a_checkpoint_path_is_evaluated_through_load_policy(algo, tmp_path):
    import train_utils

    from bearingrl.algorithms import ALGORITHMS
    from bearingrl.training.trainer import OffPolicyTrainer

    trainer = OffPolicyTrainer(train_utils.radio_config(algo, tmp_path, "task.features.mean_cov=true"))
    train_utils.run_iterations(trainer, 1)
    trainer.save_checkpoint()
    trainer.close()
    result = evaluate(str(trainer.run_dir), SMALL, episodes=2, seed=1)
    # The world is the evaluation set's; the action interface is the policy's own.
    assert result.env_config.action_space == ALGORITHMS[algo].action_space
    assert result.env_config.horizon == SMALL.horizon
    assert result.records.tracking_error_m.shape == (2, SMALL.horizon)
    assert algo in result.description


def test_evaluation_never_imports_the_training_loop():
    """Arrows point one way: evaluation may load a trained policy (``training.policy_io``) but
    never needs ``bearingrl.training.trainer``, even to evaluate a shipped learned policy."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import bearingrl.evaluation.compare, bearingrl.evaluation.report, bearingrl.evaluation.episode_plot\n"
        "from bearingrl import EnvConfig\n"
        "from bearingrl.evaluation.policy_spec import prepare_policy\n"
        "prepare_policy('pretrained:sac_entropy_shield_avg5', EnvConfig())\n"
        "assert 'bearingrl.training.trainer' not in sys.modules, 'evaluation imported the trainer'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_a_module_that_reads_features_is_evaluated_with_its_transform():
    from tensordict.nn import TensorDictModule

    from bearingrl.envs.features import BeliefMeanCovariance

    class Towards(torch.nn.Module):  # fly towards the belief mean: heading index from the features
        def forward(self, features):
            return torch.zeros(features.shape[:-1], dtype=torch.int64)

    policy = TensorDictModule(Towards(), in_keys=["belief_features"], out_keys=["action"])
    with pytest.raises(PolicyError, match="pass their transform"):
        evaluate(policy, SMALL, episodes=2, chunk_size=2, record_episode=False)
    result = evaluate(
        policy, SMALL, episodes=2, chunk_size=2, record_episode=False, transform=BeliefMeanCovariance(SMALL)
    )
    assert result.per_episode["tracking_error_burn_in_m"].shape == (2,)
    by_factory = evaluate(
        policy, SMALL, episodes=2, chunk_size=2, record_episode=False, transform=lambda: BeliefMeanCovariance(SMALL)
    )
    np.testing.assert_array_equal(by_factory.per_episode["return_eq10"], result.per_episode["return_eq10"])


def test_twelve_policies_get_distinct_colour_and_marker_pairs():
    from bearingrl.evaluation.figures import is_precursor_world, style

    pairs = {(style(i)["color"], style(i)["marker"]) for i in range(49)}
    assert len(pairs) == 49
    assert is_precursor_world(EnvConfig()) and is_precursor_world(EnvConfig(backend="fused"))
    assert not is_precursor_world(EnvConfig(sensor="front_back")) and not is_precursor_world(SMALL)


@pytest.mark.parametrize(
    "kwargs, named",
    [
        ({"episodes": 0}, "episodes"),
        ({"episodes": 2.5}, "episodes"),
        ({"chunk_size": 0}, "chunk_size"),
        ({"seed": -1}, "seed"),
        ({"burn_in_steps": True}, "burn_in_steps"),
    ],  # fmt: skip
)
def test_evaluate_refuses_bad_sizes_before_any_work(kwargs, named):
    from bearingrl.evaluation.evaluator import evaluate

    with pytest.raises(ValueError, match=f"evaluate: {named} must be an integer"):
        evaluate("random", **kwargs)


def test_the_evaluation_package_exports_what_a_user_calls_from_its_home_module():
    import importlib

    import bearingrl.evaluation as face

    for name in face.__all__:
        home = importlib.import_module(face._WHERE[name])
        assert getattr(face, name) is getattr(home, name), name
    assert callable(face.evaluate) and face.evaluate.__module__ == "bearingrl.evaluation.evaluator"
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        face.nonsense  # noqa: B018


def test_evaluate_takes_an_eval_set_and_gives_the_numbers_of_its_fields_unpacked():
    from bearingrl.evaluation import evaluate, load_eval_set

    small = load_eval_set("v2val_default").with_overrides(episodes=6, chunk_size=3)
    small = dataclasses.replace(small, env=dataclasses.replace(small.env, n_particles=200, horizon=30))
    by_set = evaluate("greedy:K=1", small, record_episode=False)
    by_fields = evaluate(
        "greedy:K=1", small.env, small.episodes, small.seed, chunk_size=small.chunk_size,
        burn_in_steps=small.burn_in_steps, confidence_threshold=small.confidence_threshold,
        chunk_policy_seeds=small.chunk_policy_seeds, record_episode=False,
    )  # fmt: skip
    for key, values in by_set.per_episode.items():
        np.testing.assert_array_equal(values, by_fields.per_episode[key])
    with pytest.raises(ValueError, match=r"\['episodes'\] come from the set"):
        evaluate("greedy:K=1", small, 10)


def test_every_spec_modifier_is_parsed_described_in_help_and_documented(capsys):
    from pathlib import Path

    from bearingrl.cli import main
    from bearingrl.evaluation.policy_spec import parse_policy_spec
    from bearingrl.evaluation.spec_modifiers import MODIFIERS

    examples = {
        "shielded": "greedy+shield:threshold=0.1",
        "guided": "mcts:depth=2+prior:pretrained:sac_entropy_shield_avg5",
    }
    assert {m.kind for m in MODIFIERS} == set(examples)  # a new modifier needs an example here
    for modifier in MODIFIERS:
        assert parse_policy_spec(examples[modifier.kind]).kind == modifier.kind
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    docs = (Path(__file__).resolve().parents[1] / "docs" / "evaluation.md").read_text()
    for modifier in MODIFIERS:
        assert " ".join(modifier.help.split()) in help_text, modifier.kind
        assert modifier.mark in docs, modifier.mark
