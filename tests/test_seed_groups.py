"""Seed groups: the algorithm-level statistics of a recipe's networks (evaluation.seed_groups)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bearingrl.evaluation.seed_groups import (
    SeedGroup,
    expand_braces,
    group_statistics,
    improvement_probability,
    iqm,
    parse_group,
    performance_profile,
)
from bearingrl.stats.metrics import student_t_quantile
from bearingrl.stats.power import NON_INFERIORITY_MARGINS, non_inferior, non_inferiority_bound, paired_t_test


def test_brace_ranges_and_lists_expand_like_the_shell():
    assert expand_braces("runs/sac_s{0..2}/p.pt") == ["runs/sac_s0/p.pt", "runs/sac_s1/p.pt", "runs/sac_s2/p.pt"]
    assert expand_braces("a{1,3}b{x,y}") == ["a1bx", "a1by", "a3bx", "a3by"]
    assert expand_braces("s{2..0}") == ["s2", "s1", "s0"]
    assert expand_braces("plain") == ["plain"]


@pytest.mark.parametrize(
    "text", ["nolabel", "=runs/a{0..2}", "g=", "g=runs/a", "g=a{0..0}", "g=a{x}", "g=a{0..2", "g h=a{0..1}", "g=a{0,0}"]
)
def test_malformed_groups_are_refused_with_a_reason(text):
    with pytest.raises(ValueError, match="seed group|brace|unbalanced"):
        parse_group(text)


def test_a_group_keeps_its_label_and_members_in_order():
    group = parse_group("sac=runs/sac_s{0..4}")
    assert group == SeedGroup("sac", tuple(f"runs/sac_s{i}" for i in range(5)))


def test_iqm_drops_a_quarter_from_each_end():
    x = np.arange(1.0, 9.0)  # 8 values: 2 dropped each side, mean of 3..6
    assert iqm(x) == pytest.approx(4.5)
    y = np.array([100.0, 0.0, 1.0, 2.0, 3.0, -50.0, 4.0])  # n = 7: 1 dropped each side
    assert iqm(y) == pytest.approx(np.mean([0.0, 1.0, 2.0, 3.0, 4.0]))
    assert np.allclose(iqm(np.stack([x, x + 1]), axis=1), [4.5, 5.5])


def test_improvement_probability_counts_ties_as_half():
    values = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0]])
    reference = np.array([2.0, 2.0, 2.0])
    # seed 0: win, tie, loss; seed 1: loss, tie, win -> (1 + 0.5 + 0 + 0 + 0.5 + 1) / 6
    assert improvement_probability(values, reference) == pytest.approx(0.5)
    assert improvement_probability(values - 10, reference) == 1.0


def _per_episode(offsets, episodes=400, seed=0):
    """A reference and one member per offset: member = reference + offset + episode noise."""
    rng = np.random.default_rng(seed)
    base = rng.gamma(2.0, 2.0, size=episodes)
    per = {"ref": {"tracking_error_burn_in_m": base, "near_collision_step_fraction": np.full(episodes, 0.01)}}
    for i, off in enumerate(offsets):
        per[f"s{i}"] = {
            "tracking_error_burn_in_m": base + off + rng.normal(0.0, 0.5, size=episodes),
            "near_collision_step_fraction": np.full(episodes, 0.01) + rng.normal(0, 0.001, size=episodes),
        }
    return per


def test_the_algorithm_level_interval_is_a_t_interval_over_the_seed_means():
    offsets = [-0.8, -0.2, 0.3]
    per = _per_episode(offsets)
    group = SeedGroup("g", ("s0", "s1", "s2"))
    stats = group_statistics(group, per, "ref", resamples=50)
    deltas = [
        per[m]["tracking_error_burn_in_m"].mean() - per["ref"]["tracking_error_burn_in_m"].mean() for m in group.members
    ]
    mean, sd = np.mean(deltas), np.std(deltas, ddof=1)
    half = student_t_quantile(0.975, 2) * sd / math.sqrt(3)
    across = stats.across["d_mean_error"]
    assert across.value == pytest.approx(mean)
    assert (across.low, across.high) == pytest.approx((mean - half, mean + half))
    assert student_t_quantile(0.975, 2) == pytest.approx(4.3027, abs=1e-3)  # the table's t(0.975, 2)
    # each seed keeps its own paired row
    for m, d in zip(group.members, deltas):
        assert stats.per_seed[m]["d_mean_error"].value == pytest.approx(d)
    # the across-seed interval is wider than any seed's own: the seeds disagree
    widths = [t["d_mean_error"].high - t["d_mean_error"].low for t in stats.per_seed.values()]
    assert across.high - across.low > 3 * max(widths)


def test_bootstrap_intervals_are_reproducible_and_cover_the_estimate():
    per = _per_episode([-0.5, -0.4, -0.6, -0.45, -0.55])
    group = SeedGroup("g", tuple(f"s{i}" for i in range(5)))
    a = group_statistics(group, per, "ref", resamples=300, seed=7)
    b = group_statistics(group, per, "ref", resamples=300, seed=7)
    assert a.iqm == b.iqm and a.improvement == b.improvement
    for est in (a.iqm, a.iqm_reference, a.iqm_difference, a.improvement):
        assert est.low <= est.value <= est.high
    # members are 0.5 m better on average: the paired IQM difference is below zero (the two
    # marginal intervals overlap: the episodes' spread is in both), and the group wins on most
    # episodes (noise sd 0.5 against a 0.5 shift: P(N(0.5, 0.5) > 0) ~ 0.84)
    assert a.iqm_difference.high < 0.0
    assert a.iqm_difference.value == pytest.approx(a.iqm.value - a.iqm_reference.value)
    assert 0.75 < a.improvement.value < 0.92


def test_bootstrap_interval_covers_the_true_group_shift_most_of_the_time():
    """Coverage of the probability-of-improvement interval over 40 fixed seeds of a model where
    its true value is known (P(noise < 0.3) for noise N(0, 1): 0.618). 95 % intervals miss on
    about 2 of 40; the bound (at most 8 misses) fails only for a badly broken interval."""
    truth = 0.6179
    misses = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        ref = rng.gamma(2.0, 2.0, size=300)
        per = {"ref": {"tracking_error_burn_in_m": ref}}
        for i in range(5):
            per[f"s{i}"] = {"tracking_error_burn_in_m": ref - 0.3 + rng.normal(0, 1, size=300)}
        stats = group_statistics(SeedGroup("g", tuple(f"s{i}" for i in range(5))), per, "ref", resamples=200,
                                 seed=seed)  # fmt: skip
        misses += not (stats.improvement.low <= truth <= stats.improvement.high)
    assert misses <= 8


def test_a_group_missing_a_member_is_refused():
    per = _per_episode([0.0])
    with pytest.raises(ValueError, match="no results for"):
        group_statistics(SeedGroup("g", ("s0", "s9")), per, "ref")


def test_performance_profile_is_the_empirical_cdf():
    values = np.array([[1.0, 2.0, 3.0, 4.0]])
    taus = np.array([0.0, 1.0, 2.5, 10.0])
    assert performance_profile(values, taus).tolist() == [[0.0, 0.25, 0.5, 1.0]]


def test_non_inferiority_needs_the_one_sided_bound_below_the_margin():
    rng = np.random.default_rng(3)
    ref = rng.uniform(0, 0.05, size=2000)
    slightly_worse = ref + 0.001 + rng.normal(0, 0.01, size=2000)  # +0.1 pp, se about 0.02 pp
    test = paired_t_test(slightly_worse, ref)
    bound = non_inferiority_bound(test.value, test.se, test.n)
    assert bound == pytest.approx(test.value + student_t_quantile(0.95, test.n - 1) * test.se)
    margin = NON_INFERIORITY_MARGINS["d_near_collision_steps"]
    assert non_inferior(test, margin)  # +0.1 pp is within 0.25 pp
    worse = paired_t_test(ref + 0.004 + rng.normal(0, 0.01, size=2000), ref)  # +0.4 pp
    assert not non_inferior(worse, margin)
    noisy = paired_t_test(ref + rng.normal(0, 0.2, size=2000), ref)  # no effect, but too noisy to say
    assert not non_inferior(noisy, margin)
