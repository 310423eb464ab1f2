"""The statistics of suite v2: paired tests, Holm's correction, detectable differences,
distribution-free quantile intervals, the lost-track metric (against hand-computed samples)."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
import pytest

from bearingrl.stats.metrics import (
    LOST_STEPS,
    StepRecords,
    binomial_cdf,
    episode_metrics,
    median_ci_censored,
    quantile_ci,
)
from bearingrl.stats.power import (
    PAIRED_METRICS,
    hodges_lehmann,
    holm,
    minimum_detectable,
    paired_t_test,
    paired_table,
    wilcoxon_signed_rank,
)

PHI = NormalDist().cdf


def t3_cdf(t: float) -> float:
    """Student t with 3 degrees of freedom in closed form."""
    return 0.5 + (t / (math.sqrt(3) * (1 + t * t / 3)) + math.atan(t / math.sqrt(3))) / math.pi


def test_paired_t_test_matches_the_hand_computation():
    test = paired_t_test([1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0])
    se = math.sqrt(5.0 / 3.0) / 2.0  # sd of 1..4 is sqrt(5/3)
    assert test.value == pytest.approx(2.5)
    assert test.se == pytest.approx(se)
    assert test.low == pytest.approx(2.5 - 3.182446305 * se, abs=1e-6)  # t_{0.975, 3}
    assert test.high == pytest.approx(2.5 + 3.182446305 * se, abs=1e-6)
    assert test.p == pytest.approx(2 * (1 - t3_cdf(2.5 / se)), abs=1e-9)


def test_paired_t_test_of_a_constant_difference_and_of_none():
    assert paired_t_test([2.0, 3.0], [1.0, 2.0]).p == 0.0
    assert paired_t_test([2.0, 3.0], [2.0, 3.0]).p == 1.0
    nan_pairs = paired_t_test([1.0, np.nan, 3.0, 5.0], [0.0, 1.0, 1.0, 1.0])  # the NaN pair is dropped
    assert nan_pairs.n == 3 and nan_pairs.value == pytest.approx(7.0 / 3.0)


def test_wilcoxon_signed_rank_drops_zeros_and_corrects_for_ties():
    w, p = wilcoxon_signed_rank([1.0, -2.0, 3.0, 4.0, 0.0, -5.0], [0.0] * 6)
    assert w == 8.0  # ranks 1, 3, 4 of |d| = 1..5 are positive
    assert p == pytest.approx(2 * (1 - PHI(0.5 / math.sqrt(13.75))))
    w, p = wilcoxon_signed_rank([1.0, 1.0, -1.0, 2.0], [0.0] * 4)  # |d| = 1, 1, 1, 2: midranks 2, 2, 2, 4
    assert w == 8.0
    assert p == pytest.approx(2 * (1 - PHI(3.0 / math.sqrt(7.5 - 24.0 / 48.0))))
    assert wilcoxon_signed_rank([1.0, 2.0], [1.0, 2.0]) == (0.0, 1.0)


def test_hodges_lehmann_is_the_median_of_the_walsh_averages():
    # Walsh averages of 1, 2, 4: 1, 1.5, 2.5, 2, 3, 4 -> median 2.25
    assert hodges_lehmann([1.0, 2.0, 4.0], [0.0, 0.0, 0.0]).value == pytest.approx(2.25)
    rng = np.random.default_rng(3)
    d = rng.normal(0.5, 1.0, 400)
    test = hodges_lehmann(d, np.zeros_like(d))
    assert test.low < test.value < test.high
    assert test.low < 0.5 < test.high  # the true shift (a fixed seed: deterministic)


@pytest.mark.parametrize("kind", ["normal", "rounded", "integers", "mixed-scales"])
def test_the_walsh_averages_order_statistics_by_bisection_equal_those_of_the_sorted_averages(kind):
    """Above ``WALSH_SORT_MAX`` averages the order statistics come from counting, not sorting:
    the same floats, ties, negatives and extreme magnitudes included."""
    from bearingrl.stats.power import _walsh_order_statistic

    rng = np.random.default_rng(5)
    d = {
        "normal": rng.normal(size=700),
        "rounded": np.round(rng.normal(size=700) * 3, 1),  # ties, as step fractions have
        "integers": rng.integers(-3, 4, size=700).astype(float),
        "mixed-scales": np.r_[rng.normal(size=690) * 1e-3, 1e300, -1e300, 1e-300, 0.0, 0.0, 5, 5, 5, -5, -5],
    }[kind]
    d = np.sort(d)
    i, j = np.triu_indices(d.size)
    walsh = np.sort(0.5 * (d[i] + d[j]))
    m = walsh.size
    for rank in sorted({0, 1, m // 7, m // 2 - 1, m // 2, m - 1 - m // 7, m - 2, m - 1}):
        assert _walsh_order_statistic(d, rank) == walsh[rank], rank
    big = rng.normal(0.3, 1.0, 2000)  # 2 million averages: the counting path, against the sort
    test = hodges_lehmann(big, np.zeros_like(big))
    i, j = np.triu_indices(big.size)
    assert test.value == float(np.median(0.5 * (big[i] + big[j])))


def test_hodges_lehmann_interval_covers_the_shift_at_its_level():
    # 300 seeded samples of 60 paired differences (a skewed noise, symmetric about the shift 1):
    # coverage must be near 95 %. 0.91 is 2.7 binomial SDs below 0.95 (SD 0.0126).
    rng = np.random.default_rng(11)
    hits = 0
    for _ in range(300):
        noise = rng.laplace(0.0, 1.0, 60)
        test = hodges_lehmann(1.0 + noise, np.zeros(60))
        hits += test.low <= 1.0 <= test.high
    assert hits / 300 >= 0.91


def test_holm_adjusts_step_down():
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    adjusted = holm([0.2, math.nan, 0.01])
    assert adjusted[0] == pytest.approx(0.2) and math.isnan(adjusted[1]) and adjusted[2] == pytest.approx(0.02)


def test_minimum_detectable_difference_at_80_percent_power():
    assert minimum_detectable(1.0) == pytest.approx(1.959964 + 0.841621, abs=1e-5)
    assert minimum_detectable(1.0, alpha=0.01) == pytest.approx(2.575829 + 0.841621, abs=1e-5)


def _metrics(rng, n, shift):
    err = rng.gamma(2.0, 2.0, n)
    return {
        "tracking_error_burn_in_m": err + shift,
        "lost_track": err > 9.0,
        "near_collision_step_fraction": rng.uniform(0, 0.02, n),
        "any_near_collision": rng.uniform(size=n) < 0.2,
    }


def test_markers_appear_only_after_correction():
    rng = np.random.default_rng(0)
    base = _metrics(rng, 500, 0.0)
    ref = {k: v.copy() for k, v in base.items()}
    worse = {k: v.copy() for k, v in base.items()}
    worse["tracking_error_burn_in_m"] = base["tracking_error_burn_in_m"] + 1.0 + rng.normal(0, 0.5, 500)
    table = paired_table({"greedy": ref, "worse": worse, "same": _metrics(rng, 500, 0.0)}, "greedy")
    assert table.markers["worse"]["d_mean_error"] == "worse"
    assert table.m == len(PAIRED_METRICS)  # a row is the family: its columns tested together
    for stem, p in table.adjusted["same"].items():
        raw = table.tests["same"][stem].p
        assert p >= raw  # Holm never lowers a p-value
        assert (table.markers["same"][stem] != "") == (p < 0.05)
    at_alpha, at_holm = table.mde["d_mean_error"]
    assert 0 < at_alpha < at_holm


def test_adding_a_policy_never_moves_another_rows_marker():
    """The family of a claim is one row: with 1 or 12 other policies in the run, a row's
    corrected p-values and markers are the same."""
    rng = np.random.default_rng(5)
    base = _metrics(rng, 400, 0.0)
    borderline = {k: v.copy() for k, v in base.items()}
    borderline["tracking_error_burn_in_m"] = base["tracking_error_burn_in_m"] - 0.12 + rng.normal(0, 0.5, 400)
    small = paired_table({"greedy": base, "row": borderline}, "greedy")
    crowd = {"greedy": base, "row": borderline} | {f"other{i}": _metrics(rng, 400, 0.0) for i in range(12)}
    big = paired_table(crowd, "greedy")
    assert big.adjusted["row"] == small.adjusted["row"]
    assert big.markers["row"] == small.markers["row"]
    raw = small.tests["row"]["d_mean_error"].p
    assert raw < 0.05 / 5 and small.markers["row"]["d_mean_error"] == "better"  # survives its family of 5


def test_paired_table_needs_its_reference():
    with pytest.raises(ValueError, match="reference 'greedy'"):
        paired_table({"random": _metrics(np.random.default_rng(0), 10, 0.0)}, "greedy")


def test_binomial_cdf_for_large_n_does_not_overflow():
    # P(X <= n/2) = 1/2 + pmf(n/2)/2 and pmf(1000) of Binomial(2000, 1/2) = C(2000, 1000) / 2^2000
    pmf = math.exp(math.lgamma(2001) - 2 * math.lgamma(1001) - 2000 * math.log(2))
    assert binomial_cdf(1000, 2000) == pytest.approx(0.5 + pmf / 2, rel=1e-9)
    assert binomial_cdf(3, 10, 0.5) == pytest.approx(176 / 1024)


def test_quantile_interval_covers_the_true_quantile():
    # 400 seeded samples of 200 exponential draws: coverage of the 90th percentile ln(10) must be
    # near or above 95 % (order-statistic intervals are conservative); 0.93 is 1.8 SDs below.
    rng = np.random.default_rng(5)
    true = math.log(10.0)
    hits = sum((lambda e: e.low <= true <= e.high)(quantile_ci(rng.exponential(size=200), 0.9)) for _ in range(400))
    assert hits / 400 >= 0.93


def test_quantile_interval_by_hand_and_the_censored_median_agrees():
    x = np.arange(1.0, 11.0)  # n = 10, median 5.5; P(B(10, 1/2) <= 1) = 11/1024 <= 0.025 -> ranks 2 and 9
    est = quantile_ci(x, 0.5)
    assert (est.value, est.low, est.high) == (5.5, 2.0, 9.0)
    assert median_ci_censored(x).as_tuple() == est.as_tuple()
    with pytest.raises(ValueError, match="q must be in"):
        quantile_ci(x, 1.0)


def _records(err: np.ndarray) -> StepRecords:
    zeros = np.zeros_like(err)
    return StepRecords(zeros, zeros, zeros, err, zeros.astype(bool), zeros)


def test_lost_track_needs_the_error_above_d_at_every_one_of_the_last_steps():
    steps = 40
    err = np.full((3, steps), 2.0)
    err[0, -LOST_STEPS:] = 16.0  # lost: above d = 15 at every one of the last steps
    err[1, -LOST_STEPS:] = 16.0
    err[1, -3] = 14.0  # one step back inside: not lost
    err[2, :] = 50.0
    lost = episode_metrics(_records(err), burn_in_steps=5, safe_distance_m=15.0)["lost_track"]
    assert lost.tolist() == [True, False, True]
    assert not episode_metrics(_records(err), 5, safe_distance_m=60.0)["lost_track"].any()


def test_a_declared_lost_track_threshold_replaces_d_and_the_last_steps_minimum_gives_the_flag_at_any_threshold():
    steps = 40
    err = np.full((3, steps), 2.0)
    err[0, -LOST_STEPS:] = 12.0  # lost at 10 m, not at d = 15 m
    err[1, -LOST_STEPS:] = 30.0
    err[1, -4] = 9.0  # back inside 10 m once
    err[2, -LOST_STEPS - 1] = 99.0  # outside the last steps: no effect
    per = episode_metrics(_records(err), 5, safe_distance_m=15.0, lost_track_m=10.0)
    assert per["lost_track"].tolist() == [True, False, False]
    assert per["tracking_error_last_min_m"].tolist() == [12.0, 9.0, 2.0]
    assert episode_metrics(_records(err), 5, safe_distance_m=15.0)["lost_track"].tolist() == [False, False, False]
    for threshold in (1.0, 8.5, 11.0, 40.0):
        flags = episode_metrics(_records(err), 5, safe_distance_m=15.0, lost_track_m=threshold)["lost_track"]
        assert flags.tolist() == (per["tracking_error_last_min_m"] > threshold).tolist()


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True, "10"])
def test_a_lost_track_threshold_must_be_a_positive_number_of_metres(bad):
    from bearingrl.evaluation.eval_set import EvalSet

    with pytest.raises(ValueError, match="EvalSet.lost_track_m must be a number of metres > 0"):
        EvalSet(lost_track_m=bad)
    with pytest.raises(ValueError, match="episode_metrics: lost_track_m"):
        episode_metrics(_records(np.ones((1, 20))), 5, lost_track_m=bad)


def test_suite_v2_declares_each_worlds_lost_track_threshold_by_its_rule_from_greedys_shipped_validation_median():
    import csv
    from importlib import resources

    from bearingrl.evaluation.eval_set import load_eval_set, world_name
    from bearingrl.stats.metrics import lost_track_rule

    data = resources.files("bearingrl") / "data"
    medians = {}
    for source in ("orbit-val", "hw-val"):  # suite v2's four worlds, then its hardware worlds
        with open(data / "results" / source / "summary.csv", newline="", encoding="utf-8") as fh:
            medians.update(
                {
                    world_name(row["scenario"]): float(row["tracking_error_burn_in_median_m"])
                    for row in csv.DictReader(fh)
                    if row["policy"] == "greedy"
                }
            )
    assert sorted(medians) == ["antenna", "default", "fast", "front_back", "noisy", "two_targets"]
    names = [p.name[len("eval_set_") : -len(".yaml")] for p in data.iterdir() if p.name.startswith("eval_set_v2")]
    assert len(names) == 14
    for name in names:
        declared = load_eval_set(name).lost_track_m
        assert declared == lost_track_rule(medians[world_name(name)]), name
    assert lost_track_rule(medians["front_back"]) > 3 * lost_track_rule(medians["default"])  # the worlds differ
