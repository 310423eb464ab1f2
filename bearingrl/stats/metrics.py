"""Per-episode metrics and their aggregation with 95% confidence intervals (the metrics of
docs/model.md, section 5).

Pure numpy (float64), no torch: the evaluator hands over per-step records ``[E, T]`` of the
states *after* steps ``1..T`` (the reset state is not a step), and everything here is a
deterministic function of them, so the same records give bit-identical tables.

Intervals:
- means: Student t, ``mean +- t_{0.975, n-1} s / sqrt(n)``;
- shares (a yes/no per episode): Wilson score interval;
- step fractions (the share of an episode's steps, e.g. near-collision steps): Wilson on the
  pooled steps with an effective sample size ``E T / deff``; the design effect
  ``deff = T s^2 / (p (1 - p))`` (``s^2`` the variance of the per-episode fractions, ``p`` the
  pooled fraction) is clipped to ``[1, T]`` and is 1 where it is undefined (``p`` 0 or 1, one
  episode). Steps of one episode are correlated, so they count less than independent draws;
  the interval never collapses to ``[0, 0]`` (0 steps out of ``E T`` has a positive upper
  bound) and never leaves ``[0, 1]``;
- paired differences (two policies on the same episodes): Student t on the per-episode
  differences ``policy - reference`` (pairs where either is NaN are dropped); a constant
  difference gives a zero-width interval at its value;
- the median time to confidence: distribution-free, from order statistics (binomial ranks).
  Episodes that never reach confidence are censored at the horizon; since every censoring
  time is the same (the horizon, beyond every observed time) they are ranked as ``+inf``,
  which makes the empirical median equal to the Kaplan-Meier median. When fewer than half the
  episodes reach confidence the median is ``inf`` (reported as "> horizon").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist

import numpy as np

Z_975 = NormalDist().inv_cdf(0.975)


# --------------------------------------------------------------------------- distributions


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 1e-15
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 1000):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((qam + m2) * (a + m2)), -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < eps:
            break
    return h


def incomplete_beta(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta ``I_x(a, b)`` for ``a, b > 0``, ``x`` in [0, 1]."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, 1.0 - x) / b


def student_t_cdf(t: float, df: float) -> float:
    """CDF of Student's t with ``df`` degrees of freedom."""
    tail = 0.5 * incomplete_beta(0.5 * df, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


@lru_cache(maxsize=4096)  # a table asks for the same few (p, df) hundreds of times
def student_t_quantile(p: float, df: float) -> float:
    """Quantile of Student's t (bisection on the CDF; |error| < 1e-10)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    if p < 0.5:
        return -student_t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while student_t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if student_t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def binomial_cdf(k: int, n: int, p: float = 0.5) -> float:
    """``P(X <= k)`` for ``X ~ Binomial(n, p)`` (summed in log space: exact to float rounding
    for any ``n``, no overflow of the binomial coefficients)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    return float(binomial_cdf_table(n, p)[k])


def binomial_cdf_table(n: int, p: float = 0.5) -> np.ndarray:
    """``[P(X <= k) for k in 0..n]`` for ``X ~ Binomial(n, p)``, ``0 < p < 1``."""
    k = np.arange(n + 1, dtype=np.float64)
    lg = np.vectorize(math.lgamma, otypes=[np.float64])
    log_pmf = lg(n + 1.0) - lg(k + 1.0) - lg(n - k + 1.0) + k * math.log(p) + (n - k) * math.log1p(-p)
    return np.minimum(np.cumsum(np.exp(log_pmf)), 1.0)


# --------------------------------------------------------------------------- intervals


@dataclass(frozen=True)
class Estimate:
    """A point estimate with a 95% interval (NaN where undefined) over ``n`` episodes."""

    value: float
    low: float
    high: float
    n: int

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.value, self.low, self.high)


def mean_ci(values, confidence: float = 0.95, low: float = -math.inf, high: float = math.inf) -> Estimate:
    """Mean with a Student-t interval; NaN values are dropped. The interval is clipped to
    ``[low, high]``, the range the metric can take (e.g. 0 for a distance or a fraction)."""
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    mean = float(x.mean())
    if n == 1:
        return Estimate(mean, math.nan, math.nan, 1)
    half = student_t_quantile(0.5 + confidence / 2.0, n - 1) * float(x.std(ddof=1)) / math.sqrt(n)
    return Estimate(mean, max(low, mean - half), min(high, mean + half), n)


def _wilson(p: float, n: float) -> tuple[float, float]:
    """Wilson score 95% bounds of a share ``p`` observed on ``n`` (possibly effective) trials."""
    z2 = Z_975 * Z_975
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z_975 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    low = 0.0 if p <= 0.0 else max(0.0, centre - half)  # exact at the ends, not 1e-17
    high = 1.0 if p >= 1.0 else min(1.0, centre + half)
    return low, high


def wilson_ci(successes: int, n: int) -> Estimate:
    """A share with its Wilson score 95% interval."""
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    p = successes / n
    return Estimate(p, *_wilson(p, n), n)


def step_fraction_ci(fractions, steps_per_episode: int | None = None) -> Estimate:
    """Pooled share of steps over episodes of ``steps_per_episode`` steps each, given the
    per-episode fractions ``[E]``, with a Wilson 95% interval on the effective number of steps
    ``E T / deff`` (the design effect of the module docstring). ``steps_per_episode=None``
    takes the largest design effect, ``deff = T``: every episode counts as one trial.
    ``n`` of the result is the number of episodes."""
    x = np.asarray(fractions, dtype=np.float64)
    x = x[~np.isnan(x)]
    episodes = int(x.size)
    if episodes == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    if steps_per_episode is not None and steps_per_episode < 1:
        raise ValueError(f"steps_per_episode must be >= 1 or None, got {steps_per_episode}")
    p = float(x.mean())
    if steps_per_episode is None:
        return Estimate(p, *_wilson(p, episodes), episodes)
    steps = float(steps_per_episode)
    deff = 1.0
    if episodes > 1 and 0.0 < p < 1.0:
        deff = min(steps, max(1.0, steps * float(x.var(ddof=1)) / (p * (1.0 - p))))
    return Estimate(p, *_wilson(p, episodes * steps / deff), episodes)


def paired_difference(values, reference, confidence: float = 0.95) -> Estimate:
    """Mean of the per-episode differences ``values - reference`` (both ``[E]``, episode ``i``
    of each from the same seeded episode) with its paired Student-t interval; pairs where
    either side is NaN are dropped."""
    a = np.asarray(values, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"values and reference must be [E] arrays of one length, got {a.shape} and {b.shape}")
    return mean_ci(a - b, confidence)


def median_ci_censored(times, confidence: float = 0.95) -> Estimate:
    """Median of event times where censored episodes are ``inf`` (or NaN, treated alike).

    The interval is ``[X_(l), X_(n-l+1)]`` with ``l`` the largest rank such that
    ``P(Binomial(n, 1/2) <= l - 1) <= (1 - confidence) / 2``; its coverage is at least
    ``confidence`` for any continuous distribution. Bounds can be ``inf`` (censored).
    """
    x = np.asarray(times, dtype=np.float64)
    x = np.where(np.isnan(x), np.inf, x)
    n = int(x.size)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    x = np.sort(x)
    if n % 2:
        median = float(x[n // 2])
    else:
        a, b = float(x[n // 2 - 1]), float(x[n // 2])
        median = math.inf if math.isinf(b) else 0.5 * (a + b)
    alpha = (1.0 - confidence) / 2.0
    allowed = np.nonzero(binomial_cdf_table(n, 0.5) <= alpha)[0]  # P(B <= rank) <= alpha -> l = rank + 1
    rank = int(allowed[-1]) + 1 if allowed.size else 0
    if rank == 0:
        return Estimate(median, math.nan, math.nan, n)
    return Estimate(median, float(x[rank - 1]), float(x[n - rank]), n)


def quantile_ci(values, q: float, confidence: float = 0.95) -> Estimate:
    """The ``q``-quantile of ``values`` (NaN dropped; numpy's default, linear interpolation)
    with a distribution-free interval from order statistics: ``[X_(l), X_(u)]`` with ``l`` the
    largest rank with ``P(B <= l - 1) <= a`` and ``u`` the smallest with ``P(B >= u) <= a``,
    ``B ~ Binomial(n, q)``, ``a = (1 - confidence) / 2``. Its coverage is at least
    ``confidence`` for any continuous distribution; NaN bounds where ``n`` is too small."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"q must be in (0, 1), got {q}")
    x = np.asarray(values, dtype=np.float64)
    x = np.sort(x[~np.isnan(x)])
    n = int(x.size)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    value = float(np.quantile(x, q))
    alpha = (1.0 - confidence) / 2.0
    cdf = binomial_cdf_table(n, q)  # cdf[k] = P(B <= k)
    lows = np.nonzero(cdf <= alpha)[0]  # P(B <= l - 1) <= alpha  <=>  l - 1 in lows
    l_rank = int(lows[-1]) + 1 if lows.size else 0
    ups = np.nonzero(1.0 - np.concatenate(([0.0], cdf[:-1])) <= alpha)[0]  # P(B >= u) = 1 - cdf[u - 1]
    u_rank = int(ups[0]) if ups.size else n + 1
    low = float(x[l_rank - 1]) if 1 <= l_rank <= n else math.nan
    high = float(x[u_rank - 1]) if 1 <= u_rank <= n else math.nan
    return Estimate(value, low, high, n)


# --------------------------------------------------------------------------- episodes


@dataclass
class StepRecords:
    """Per-step records of ``E`` episodes over ``T`` steps (the states after steps 1..T).

    ``entropy``, ``tracking``, ``collision``: the eq. 10 terms ``[E, T]`` in [0, 1];
    ``tracking_error_m``: ``|E[b] - theta|`` ``[E, T]``; ``near_collision``: true target
    within ``d``, bool ``[E, T]``; ``entropy_norm``: ``H_n`` ``[E, T]``; ``shield_replaced``:
    the safety shield replaced the policy's action at that step, bool ``[E, T]`` (all false
    without a shield; ``None`` where it was not recorded, as in chunks stored before it was);
    ``pcrb_position_mse``: the posterior Cramér–Rao bound on the squared position error after
    that step, m² ``[E, T]`` (``stats.pcrb``; NaN where it does not apply, ``None`` where it was
    not recorded).
    """

    entropy: np.ndarray
    tracking: np.ndarray
    collision: np.ndarray
    tracking_error_m: np.ndarray
    near_collision: np.ndarray
    entropy_norm: np.ndarray
    shield_replaced: np.ndarray | None = None
    pcrb_position_mse: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return self.tracking_error_m.shape[1]

    @staticmethod
    def concatenate(parts: list[StepRecords]) -> StepRecords:
        out = {}
        for k in StepRecords.__dataclass_fields__:
            arrays = [getattr(p, k) for p in parts]
            out[k] = None if any(a is None for a in arrays) else np.concatenate(arrays)
        return StepRecords(**out)


EPISODE_METRICS = (
    "return_eq10",
    "tracking_error_burn_in_m",
    "tracking_error_all_m",
    "tracking_error_final_m",
    "near_collision_step_fraction",
    "any_near_collision",
    "time_to_confidence_steps",
    "reached_confidence",
    "lost_track",
    "tracking_error_last_min_m",
    "shield_replaced_step_fraction",
    "rmse_burn_in_m",
    "pcrb_rmse_burn_in_m",
)
# An episode has lost the track when the tracking error exceeds a threshold at every one of its
# last LOST_STEPS steps: the evaluation set's ``lost_track_m`` (suite v2: four times greedy's
# median error on the world's validation set), or LOST_MULTIPLE x d (the safe distance) where a
# set declares none (docs/model.md, section 5, "Lost track").
LOST_MULTIPLE = 1.0
LOST_STEPS = 10
# suite v2's rule for a world's lost-track threshold: this many times greedy's median
# tracking error after burn-in on the world's validation set, rounded to the metre
LOST_TRACK_MEDIAN_MULTIPLE = 4.0


def lost_track_rule(greedy_validation_median_m: float) -> float:
    """A world's lost-track threshold (m) by suite v2's rule: ``LOST_TRACK_MEDIAN_MULTIPLE`` times
    greedy's validation median, rounded to the metre (so it scales with how hard the world is)."""
    return float(round(LOST_TRACK_MEDIAN_MULTIPLE * float(greedy_validation_median_m)))


def check_lost_track_m(field: str, value: float | None) -> None:
    """``None`` or a finite number > 0 (m); ``ValueError`` naming ``field`` otherwise."""
    if value is None:
        return
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    if not ok:
        raise ValueError(f"{field} must be a number of metres > 0 (or null for the safe distance d), got {value!r}")


@dataclass(frozen=True)
class Metric:
    """How a metric is named, scaled and printed, and which way is better: the one table
    (``METRICS``) every report, table, logger and sweep report reads.

    ``label``: the long column header without its unit; ``short``: the short one (the heavy-tail
    tables); ``unit``: ``"m"``, ``"share"`` (printed as %, differences as pp), ``"steps"`` or
    ``""``; ``digits``: decimals as printed (after ``scale``); ``better``: ``"lower"`` or
    ``"higher"``; ``low``: the bottom of the range an interval is clipped to (its top, ``high``,
    is 1 for a share and unbounded otherwise)."""

    name: str
    label: str
    short: str
    unit: str
    digits: int
    better: str
    low: float = 0.0

    @property
    def high(self) -> float:
        """The top of the range an interval is clipped to: 1 for a share."""
        return 1.0 if self.unit == "share" else math.inf

    @property
    def scale(self) -> float:
        """The factor from stored to printed values (shares print as percent)."""
        return 100.0 if self.unit == "share" else 1.0

    @property
    def format(self) -> str:
        """The ``str.format`` pattern of a printed value."""
        return f"{{:.{self.digits}f}}"

    @property
    def delta_format(self) -> str:
        """The pattern of a printed difference (signed)."""
        return f"{{:+.{self.digits}f}}"

    def _unit(self, delta: bool) -> str:
        shown = {"share": "pp" if delta else "%"}.get(self.unit, self.unit)
        return f" ({shown})" if shown else ""

    def header(self, short: bool = False) -> str:
        """``"tracking error after burn-in (m)"`` (``short``: ``"mean error (m)"``)."""
        return f"{self.short if short else self.label}{self._unit(False)}"

    def delta_header(self, short: bool = False) -> str:
        """``"Δ near-collision steps (pp)"``."""
        return f"Δ {self.short if short else self.label}{self._unit(True)}"

    @property
    def summary(self) -> str:
        """How a dashboard summarises a run's curve of it: ``"min"`` when lower is better."""
        return "min" if self.better == "lower" else "max"


METRICS: dict[str, Metric] = {
    m.name: m
    for m in (
        Metric("return_eq10", "return (eq. 10)", "return (eq. 10)", "", 1, "higher", -math.inf),
        Metric("tracking_error_burn_in_m", "tracking error after burn-in", "mean error", "m", 2, "lower"),
        Metric("tracking_error_burn_in_median_m", "median error", "median error", "m", 2, "lower"),
        Metric("tracking_error_burn_in_p90_m", "90th pct error", "90th pct error", "m", 2, "lower"),
        Metric("tracking_error_all_m", "tracking error, all steps", "error, all steps", "m", 2, "lower"),
        Metric("tracking_error_final_m", "tracking error, last step", "error, last step", "m", 2, "lower"),
        Metric("near_collision_step_fraction", "near-collision steps", "near-collision steps", "share", 2, "lower"),
        Metric(
            "any_near_collision",
            "episodes with a near collision",
            "episodes with a near collision",
            "share",
            1,
            "lower",
        ),  # fmt: skip
        Metric("lost_track", "lost track", "lost track", "share", 1, "lower"),
        Metric("time_to_confidence_steps", "median steps to H_n >= 0.5", "steps to H_n >= 0.5", "", 1, "lower"),
        Metric("reached_confidence", "reached H_n >= 0.5", "reached H_n >= 0.5", "share", 0, "higher"),
        Metric(
            "tracking_error_last_min_m",
            "smallest error over the last steps",
            "last steps' smallest error",
            "m",
            2,
            "lower",
        ),  # fmt: skip
        Metric("rmse_burn_in_m", "RMSE after burn-in", "RMSE", "m", 2, "lower"),
        Metric("pcrb_rmse_burn_in_m", "PCRB after burn-in", "PCRB", "m", 2, "lower"),
        # how often the shield, not the policy, chose the action (fewer: the policy keeps itself safe)
        Metric("shield_replaced_step_fraction", "steps the shield replaced", "shield replaced", "share", 1, "lower"),
    )
}


def metric_columns(pairs: Sequence[tuple[str, str]]) -> tuple[tuple[str, str, str, float, str], ...]:
    """``(metric, CSV column stem)`` pairs -> ``(metric, stem, header, scale, format)`` rows of a
    table, the header, scale and format from ``METRICS``."""
    return tuple((key, stem, METRICS[key].header(), METRICS[key].scale, METRICS[key].format) for key, stem in pairs)


def episode_metrics(
    records: StepRecords,
    burn_in_steps: int = 20,
    confidence_threshold: float = 0.5,
    safe_distance_m: float = 15.0,
    lost_track_m: float | None = None,
) -> dict[str, np.ndarray]:
    """Per-episode metrics ``[E]`` each (names in ``EPISODE_METRICS``).

    - ``return_eq10``: sum over steps of ``H_n + E_n + C`` (lambdas 1, 1, 1: the seed's
      objective, whatever reward trained the policy);
    - ``tracking_error_burn_in_m``: mean error over steps ``burn_in_steps + 1 .. T`` (NaN if
      ``T <= burn_in_steps``); ``..._all_m`` over all steps; ``..._final_m`` at step ``T``;
    - ``near_collision_step_fraction``: share of steps with the true target within ``d``;
      ``any_near_collision``: at least one such step;
    - ``time_to_confidence_steps``: the first step with ``H_n >= confidence_threshold``
      (``inf`` if never: censored at the horizon); ``reached_confidence``;
    - ``tracking_error_last_min_m``: the smallest error over the last ``LOST_STEPS`` steps (all
      steps when the episode is shorter), from which the lost-track flag follows at any threshold;
    - ``rmse_burn_in_m``: the root mean squared error over steps ``burn_in_steps + 1 .. T``, and
      ``pcrb_rmse_burn_in_m`` the root of the mean PCRB over the same steps (``stats.pcrb``; NaN
      where the bound does not apply or was not recorded): no estimator can have a lower RMSE;
    - ``shield_replaced_step_fraction``: the share of steps at which the safety shield replaced
      the policy's action (0 without a shield; NaN where it was not recorded);
    - ``lost_track``: ``tracking_error_last_min_m`` exceeds ``lost_track_m`` (``None``:
      ``LOST_MULTIPLE * safe_distance_m``), i.e. the error is above it at every one of those steps.
    """
    check_lost_track_m("episode_metrics: lost_track_m", lost_track_m)
    threshold = LOST_MULTIPLE * safe_distance_m if lost_track_m is None else float(lost_track_m)
    err = records.tracking_error_m.astype(np.float64)
    steps = records.steps
    terms = (
        records.entropy.astype(np.float64) + records.tracking.astype(np.float64) + records.collision.astype(np.float64)
    )
    near = records.near_collision.astype(bool)
    confident = records.entropy_norm.astype(np.float64) >= confidence_threshold
    reached = confident.any(axis=1)
    first = np.where(reached, confident.argmax(axis=1) + 1.0, np.inf)
    after = err[:, burn_in_steps:].mean(axis=1) if steps > burn_in_steps else np.full(err.shape[0], np.nan)
    last_min = err[:, -LOST_STEPS:].min(axis=1)
    nan = np.full(err.shape[0], np.nan)
    return {
        "return_eq10": terms.sum(axis=1),
        "tracking_error_burn_in_m": after,
        "tracking_error_all_m": err.mean(axis=1),
        "tracking_error_final_m": err[:, -1],
        "near_collision_step_fraction": near.mean(axis=1),
        "any_near_collision": near.any(axis=1),
        "time_to_confidence_steps": first,
        "reached_confidence": reached,
        "lost_track": last_min > threshold,
        "tracking_error_last_min_m": last_min,
        "rmse_burn_in_m": np.sqrt((err[:, burn_in_steps:] ** 2).mean(axis=1)) if steps > burn_in_steps else nan,
        "pcrb_rmse_burn_in_m": (
            np.sqrt(records.pcrb_position_mse[:, burn_in_steps:].astype(np.float64).mean(axis=1))
            if records.pcrb_position_mse is not None and steps > burn_in_steps
            else nan
        ),
        "shield_replaced_step_fraction": (
            np.full(err.shape[0], np.nan)
            if records.shield_replaced is None
            else records.shield_replaced.astype(bool).mean(axis=1)
        ),
    }


def aggregate(per_episode: dict[str, np.ndarray], steps_per_episode: int | None = None) -> dict[str, Estimate]:
    """Aggregate per-episode metrics: means with t intervals (clipped to the metric's range),
    shares with Wilson intervals, the near-collision step fraction with the design-effect
    Wilson interval over episodes of ``steps_per_episode`` steps (``step_fraction_ci``), the
    censored median time to confidence with its order-statistic interval."""
    out: dict[str, Estimate] = {"return_eq10": mean_ci(per_episode["return_eq10"])}
    for name in ("tracking_error_burn_in_m", "tracking_error_all_m", "tracking_error_final_m"):
        out[name] = mean_ci(per_episode[name], low=0.0)
    out["near_collision_step_fraction"] = step_fraction_ci(
        per_episode["near_collision_step_fraction"], steps_per_episode
    )
    burn_in = per_episode["tracking_error_burn_in_m"]
    out["tracking_error_burn_in_median_m"] = quantile_ci(burn_in, 0.5)
    out["tracking_error_burn_in_p90_m"] = quantile_ci(burn_in, 0.9)
    for name in ("any_near_collision", "reached_confidence", "lost_track"):
        if name not in per_episode:  # results written before the metric existed
            continue
        flags = np.asarray(per_episode[name], dtype=bool)
        out[name] = wilson_ci(int(flags.sum()), int(flags.size))
    out["time_to_confidence_steps"] = median_ci_censored(per_episode["time_to_confidence_steps"])
    for name in ("rmse_burn_in_m", "pcrb_rmse_burn_in_m"):
        if name in per_episode:  # NaN where the bound does not apply (or was not recorded)
            out[name] = mean_ci(per_episode[name], low=0.0)
    replaced = per_episode.get("shield_replaced_step_fraction")
    if replaced is not None:  # the design-effect interval, as for near-collision steps; NaN: not recorded
        replaced = np.asarray(replaced, dtype=np.float64)
        finite = bool(replaced.size) and bool(np.isfinite(replaced).all())
        nan = Estimate(math.nan, math.nan, math.nan, int(replaced.size))
        out["shield_replaced_step_fraction"] = step_fraction_ci(replaced, steps_per_episode) if finite else nan
    return out


def per_step_mean_ci(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over episodes of ``[E, T]`` per step, with the t interval: three ``[T]`` arrays."""
    x = np.asarray(values, dtype=np.float64)
    n = x.shape[0]
    mean = x.mean(axis=0)
    if n < 2:
        return mean, mean.copy(), mean.copy()
    half = student_t_quantile(0.975, n - 1) * x.std(axis=0, ddof=1) / math.sqrt(n)
    return mean, mean - half, mean + half


__all__ = [
    "EPISODE_METRICS",
    "METRICS",
    "Estimate",
    "Metric",
    "metric_columns",
    "StepRecords",
    "aggregate",
    "LOST_MULTIPLE",
    "LOST_STEPS",
    "binomial_cdf",
    "binomial_cdf_table",
    "episode_metrics",
    "incomplete_beta",
    "mean_ci",
    "median_ci_censored",
    "paired_difference",
    "per_step_mean_ci",
    "quantile_ci",
    "step_fraction_ci",
    "student_t_cdf",
    "student_t_quantile",
    "wilson_ci",
]
