"""Paired comparisons with their power stated: tests, Holm's correction, detectable differences.

Every policy of a comparison ran on the same seeded episodes, so each is compared with the
reference episode by episode. For each paired metric (``PAIRED_METRICS``) and each row:

- **means** (tracking error after burn-in, near-collision steps, and the yes/no metrics
  lost-track and episode-with-a-near-collision as 0/1): the mean per-episode difference with
  a paired Student-t 95 % interval and the two-sided t-test p-value (for a 0/1 metric this is
  the paired test of two shares; at the sizes of a v2 set it agrees with McNemar's);
- **the median** (of the per-episode tracking error): the Hodges-Lehmann estimate of the
  paired shift (the median of the Walsh averages of the differences), its distribution-free
  interval from the Walsh averages' order statistics, and the Wilcoxon signed-rank p-value
  (zero differences dropped, normal approximation with the tie correction).

The p-values of a row (one policy against the reference: the claim's family, the five
paired metrics of the set) are corrected together with Holm's step-down procedure (``holm``),
and no others: adding a policy to a run cannot move another row's marker. A marker, "better" or
"worse", appears only where the corrected p-value is below 0.05. The footer's **minimum
detectable difference** of a column is ``(z_{1-alpha/2} + z_{power}) * SE`` at 80 % power,
with ``SE`` the median standard error over the rows (from each row's interval half-width / z,
so the same rule serves every column), at ``alpha = 0.05`` and at Holm's strictest level
``0.05 / m``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from bearingrl.stats.metrics import METRICS, student_t_cdf, student_t_quantile

NORMAL = NormalDist()
ALPHA = 0.05
POWER = 0.8
LOWER_IS_BETTER = True  # every paired metric is an error, a loss or a collision


@dataclass(frozen=True)
class PairedTest:
    """A paired difference ``policy - reference``: estimate, 95 % interval, p-value, ``n`` pairs,
    and the standard error the interval came from."""

    value: float
    low: float
    high: float
    p: float
    n: int
    se: float


def _paired(key: str, test: str, stem: str, shown: str | None = None) -> tuple[str, str, str, str, float, str]:
    """A ``PAIRED_METRICS`` row from ``metrics.METRICS``: ``shown`` is the metric whose short
    name heads the column (the Hodges-Lehmann shift is the median's), by default ``key``."""
    m, named = METRICS[key], METRICS[shown or key]
    header = named.delta_header(short=True)
    if test == "hodges_lehmann":
        header = header.replace(f" ({m.unit})", f", H-L ({m.unit})")
    return key, test, stem, header, m.scale, m.delta_format


# (per-episode metric, test, CSV stem, Markdown header, scale, format)
PAIRED_METRICS = (
    _paired("tracking_error_burn_in_m", "mean", "d_mean_error"),
    _paired("tracking_error_burn_in_m", "hodges_lehmann", "d_median_error", "tracking_error_burn_in_median_m"),
    _paired("lost_track", "mean", "d_lost_track"),
    _paired("near_collision_step_fraction", "mean", "d_near_collision_steps"),
    _paired("any_near_collision", "mean", "d_near_collision_episodes"),
)


def _pairs(values, reference) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"values and reference must be [E] arrays of one length, got {a.shape} and {b.shape}")
    d = a - b
    return d[~np.isnan(d)]


def paired_t_test(values, reference, confidence: float = 0.95) -> PairedTest:
    """Mean of ``values - reference`` with its paired t interval and two-sided p-value (NaN
    pairs dropped). A constant difference: a zero-width interval, ``p = 0`` unless it is 0."""
    d = _pairs(values, reference)
    n = int(d.size)
    if n < 2:
        return PairedTest(float(d.mean()) if n else math.nan, math.nan, math.nan, math.nan, n, math.nan)
    mean = float(d.mean())
    se = float(d.std(ddof=1)) / math.sqrt(n)
    if se == 0.0:
        return PairedTest(mean, mean, mean, 1.0 if mean == 0.0 else 0.0, n, 0.0)
    half = student_t_quantile(0.5 + confidence / 2.0, n - 1) * se
    t = mean / se
    p = 2.0 * (1.0 - student_t_cdf(abs(t), n - 1))
    return PairedTest(mean, mean - half, mean + half, min(1.0, max(0.0, p)), n, se)


def _midranks(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranks 1..n of ``x`` with ties given their mean rank, and the sizes of the tie groups."""
    order = np.argsort(x, kind="mergesort")
    sorted_x = x[order]
    _, start, counts = np.unique(sorted_x, return_index=True, return_counts=True)
    mean_rank = start + (counts + 1) / 2.0  # 1-based mean rank of each tie group
    ranks = np.empty(x.size, dtype=np.float64)
    ranks[order] = np.repeat(mean_rank, counts)
    return ranks, counts


def wilcoxon_signed_rank(values, reference) -> tuple[float, float]:
    """``(W+, p)``: the signed-rank statistic of ``values - reference`` (zeros dropped) and its
    two-sided p-value from the normal approximation with the tie correction (no continuity
    correction). ``p = 1`` when every difference is zero."""
    d = _pairs(values, reference)
    d = d[d != 0.0]
    n = int(d.size)
    if n == 0:
        return 0.0, 1.0
    ranks, ties = _midranks(np.abs(d))
    w_plus = float(ranks[d > 0].sum())
    mean = n * (n + 1) / 4.0
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float((ties**3 - ties).sum()) / 48.0
    if var <= 0.0:
        return w_plus, 1.0
    z = (w_plus - mean) / math.sqrt(var)
    return w_plus, min(1.0, 2.0 * (1.0 - NORMAL.cdf(abs(z))))


def hodges_lehmann(values, reference, confidence: float = 0.95) -> PairedTest:
    """The Hodges-Lehmann shift of the paired differences (median of the Walsh averages
    ``(d_i + d_j) / 2``, ``i <= j``) with its distribution-free interval: the Walsh averages of
    ranks ``C + 1`` and ``M - C``, ``M = n (n + 1) / 2``, ``C`` the lower critical value of the
    signed-rank statistic (normal approximation), and the Wilcoxon p-value."""
    d = _pairs(values, reference)
    n = int(d.size)
    if n == 0:
        return PairedTest(math.nan, math.nan, math.nan, math.nan, 0, math.nan)
    walsh = _walsh_ranks(np.sort(d))
    m = n * (n + 1) // 2
    middle = [walsh(m // 2)] if m % 2 else [walsh(m // 2 - 1), walsh(m // 2)]
    value = float(np.mean(np.array(middle)))  # as np.median of the sorted averages
    _, p = wilcoxon_signed_rank(values, reference)
    z = NORMAL.inv_cdf(0.5 + confidence / 2.0)
    c = int(math.floor(n * (n + 1) / 4.0 - z * math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0)))
    if c < 0 or n < 6:
        return PairedTest(value, math.nan, math.nan, p, n, math.nan)
    low, high = walsh(c), walsh(m - c - 1)
    return PairedTest(value, low, high, p, n, (high - low) / (2.0 * z))


WALSH_SORT_MAX = 50_000  # up to this many Walsh averages they are formed and sorted


def _walsh_ranks(d: np.ndarray):
    """``rank -> the rank-th smallest (0-based) Walsh average fl(0.5 (d_i + d_j)), i <= j`` of
    the sorted ``d``. Few averages are formed and sorted; many (``n = 4000``: 8 million) are
    never formed: each order statistic is found by bisection over the floats between the
    smallest and the largest, counting the averages at most a value row by row (exact, the
    same floats as the sort; tests/test_power.py compares)."""
    n = d.size
    if n * (n + 1) // 2 <= WALSH_SORT_MAX:
        i, j = np.triu_indices(n)
        walsh = np.sort(0.5 * (d[i] + d[j]))
        return lambda rank: float(walsh[rank])
    return lambda rank: _walsh_order_statistic(d, rank)


_SIGN_BIT = 1 << 63


def _float_key(x: float) -> int:
    """An integer that orders as the float ``x`` does (-0.0 and 0.0 alike)."""
    bits = int(np.float64(x).view(np.uint64))
    return bits if bits < _SIGN_BIT else -(bits - _SIGN_BIT)


def _key_float(key: int) -> float:
    bits = key if key >= 0 else (-key) | _SIGN_BIT
    return float(np.uint64(bits).view(np.float64))


def _walsh_count(d: np.ndarray, v: float) -> int:
    """How many Walsh averages of the sorted ``d`` are ``<= v``. Per row ``i`` the averages
    grow with ``j`` (float addition is monotone), so a row's count is a search; rounding can
    put the searched boundary a tie group off, and it is moved to where the float averages say."""
    n = d.size
    c = np.searchsorted(d, 2.0 * v - d, side="right")
    for _ in range(64):  # one or two rounds move every boundary into place
        last, nxt = np.clip(c - 1, 0, n - 1), np.clip(c, 0, n - 1)
        too_far = (c > 0) & (0.5 * (d + d[last]) > v)
        too_near = (c < n) & (0.5 * (d + d[nxt]) <= v)
        if not (too_far.any() or too_near.any()):
            break
        c = np.where(too_far, np.searchsorted(d, d[last], side="left"), c)
        c = np.where(too_near, np.searchsorted(d, d[nxt], side="right"), c)
    return int(np.maximum(c - np.arange(n), 0).sum())


def _walsh_order_statistic(d: np.ndarray, rank: int) -> float:
    """The ``rank``-th smallest Walsh average: the smallest float ``v`` with more than ``rank``
    averages ``<= v`` (bisection on the floats' integer order: at most 64 counts)."""
    lo, hi = _float_key(d[0]) - 1, _float_key(d[-1])  # no average <= lo; every one <= hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _walsh_count(d, _key_float(mid)) > rank:
            hi = mid
        else:
            lo = mid
    return _key_float(hi)


TESTS = {"mean": paired_t_test, "hodges_lehmann": hodges_lehmann}

# Non-inferiority margins (CSV stem -> largest tolerated worsening, as a fraction): a policy is
# "no worse" than the reference on a column only when the one-sided 95 % upper bound of its
# paired difference lies below the margin (docs/evaluation.md, "No worse, with a margin").
NON_INFERIORITY_MARGINS = {"d_near_collision_steps": 0.0025, "d_lost_track": 0.01}


def non_inferiority_bound(mean: float, se: float, n: int, alpha: float = ALPHA) -> float:
    """The one-sided ``1 - alpha`` upper bound ``mean + t_{1-alpha, n-1} se`` of a mean
    difference estimated from ``n`` values (NaN when ``n < 2`` or ``se`` is not finite)."""
    if n < 2 or not math.isfinite(se):
        return math.nan
    return mean + student_t_quantile(1.0 - alpha, n - 1) * se


def non_inferior(test: PairedTest, margin: float, alpha: float = ALPHA) -> bool:
    """True when the paired difference's one-sided ``1 - alpha`` upper bound is below ``margin``
    (lower is better): the policy is no worse than the reference by more than the margin."""
    bound = non_inferiority_bound(test.value, test.se, test.n, alpha)
    return math.isfinite(bound) and bound < margin


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (same order as given; NaN stays NaN and does not
    count towards ``m``): the ``k``-th smallest of ``m`` becomes
    ``max_{j <= k} min(1, (m - j + 1) p_(j))``."""
    p = np.asarray(p_values, dtype=np.float64)
    valid = np.nonzero(~np.isnan(p))[0]
    out = np.full(p.shape, np.nan)
    m = valid.size
    order = valid[np.argsort(p[valid], kind="mergesort")]
    running = 0.0
    for k, index in enumerate(order):
        running = max(running, min(1.0, (m - k) * float(p[index])))
        out[index] = running
    return out.tolist()


def minimum_detectable(se: float, alpha: float = ALPHA, power: float = POWER) -> float:
    """The smallest true difference a two-sided test at ``alpha`` detects with ``power``,
    given the standard error ``se`` of the estimate: ``(z_{1-alpha/2} + z_{power}) se``."""
    if not math.isfinite(se):
        return math.nan
    return (NORMAL.inv_cdf(1.0 - alpha / 2.0) + NORMAL.inv_cdf(power)) * se


def marker(test: PairedTest, adjusted_p: float, alpha: float = ALPHA) -> str:
    """``"better"`` / ``"worse"`` where the corrected p-value is below ``alpha`` (lower is better
    for every paired metric), else ``""``."""
    if not (math.isfinite(adjusted_p) and adjusted_p < alpha) or test.value == 0.0:
        return ""
    return "better" if (test.value < 0.0) == LOWER_IS_BETTER else "worse"


@dataclass
class PairedTable:
    """Every row's paired tests against the reference, each row corrected as one family.

    ``tests[label][stem]`` a ``PairedTest``; ``adjusted[label][stem]`` its Holm p-value within
    its row; ``markers[label][stem]``; ``mde[stem]`` = ``(at alpha, at alpha / m)``; ``m`` the
    size of a row's family (the tests corrected together).
    """

    reference: str
    tests: dict[str, dict[str, PairedTest]]
    adjusted: dict[str, dict[str, float]]
    markers: dict[str, dict[str, str]]
    mde: dict[str, tuple[float, float]]
    m: int


def paired_table(per_episode: dict[str, dict[str, np.ndarray]], reference: str) -> PairedTable:
    """``per_episode``: label -> metric -> ``[E]`` (the reference among them). Tests every
    non-reference row on every ``PAIRED_METRICS`` column, Holm-corrects each row's tests
    together, and computes each column's minimum detectable difference."""
    if reference not in per_episode:
        raise ValueError(f"the reference {reference!r} is not among the results {list(per_episode)}")
    ref = per_episode[reference]
    tests: dict[str, dict[str, PairedTest]] = {}
    for label, metrics in per_episode.items():
        if label == reference:
            continue
        tests[label] = {
            stem: TESTS[kind](np.asarray(metrics[key], dtype=np.float64), np.asarray(ref[key], dtype=np.float64))
            for key, kind, stem, *_ in PAIRED_METRICS
            if key in metrics and key in ref
        }
    # The family of a claim is one policy against the reference on this set's paired metrics:
    # each row is corrected on its own, so adding a policy to a run cannot move another's marker.
    adjusted: dict[str, dict[str, float]] = {}
    for label, row in tests.items():
        stems = list(row)
        adjusted[label] = dict(zip(stems, holm([row[stem].p for stem in stems])))
    markers = {
        label: {stem: marker(tests[label][stem], adjusted[label][stem]) for stem in row} for label, row in tests.items()
    }
    m = max((sum(1 for t in row.values() if not math.isnan(t.p)) for row in tests.values()), default=0)
    mde = {}
    for _, _, stem, *_ in PAIRED_METRICS:
        ses = [row[stem].se for row in tests.values() if stem in row and math.isfinite(row[stem].se)]
        se = float(np.median(ses)) if ses else math.nan
        mde[stem] = (minimum_detectable(se), minimum_detectable(se, ALPHA / max(m, 1)))
    return PairedTable(reference, tests, adjusted, markers, mde, m)


__all__ = [
    "ALPHA",
    "PAIRED_METRICS",
    "POWER",
    "PairedTable",
    "PairedTest",
    "hodges_lehmann",
    "holm",
    "marker",
    "minimum_detectable",
    "NON_INFERIORITY_MARGINS",
    "non_inferior",
    "non_inferiority_bound",
    "paired_t_test",
    "paired_table",
    "wilcoxon_signed_rank",
]
