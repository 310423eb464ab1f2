"""Claims about a recipe, not one network: a seed group scored on the same episodes.

A **seed group** is every network one recipe gave, one per training seed (for example
``runs/sac_s{0..4}/policy_avg5.pt``), each evaluated on the same seeded episodes as the
reference. Its statistics (``group_statistics``), per scenario and per paired metric:

- **each seed's own row**: the paired mean difference from the reference with its paired t
  95 % interval (what a claim about that one network rests on);
- **the algorithm-level difference**: the mean over seeds of the seeds' mean differences with a
  Student-t 95 % interval on ``S - 1`` degrees of freedom (the seeds are the sample; the
  episodes, shared by every seed, only sharpen each seed's own value). With 3 seeds its
  t quantile is 4.30: three seeds that agree are needed to say anything;
- **the interquartile mean** (IQM, Agarwal et al. 2021, "Deep RL at the Edge of the
  Statistical Precipice") of the group's per-episode values, pooled over seeds and episodes
  (the lowest and highest quarter dropped, as ``scipy.stats.trim_mean(x, 0.25)``), and the
  reference's IQM on the same episodes, and their difference (paired: both from the same
  bootstrap draws), each with a bootstrap 95 % interval;
- **the probability of improvement**: the chance that, on an episode of the set, a network of
  the group does better than the reference on that same episode (ties count one half),
  averaged over seeds and episodes, with a bootstrap 95 % interval;
- **performance profiles** (``performance_profile``): the share of episodes whose value is at
  most ``tau``, for a grid of ``tau``, per seed and for the reference.

The bootstrap is stratified by scenario (each world is resampled on its own; no aggregate is
taken across worlds, whose error scales differ) and two-staged within it: the seeds are drawn
with replacement, then the episodes (the same draw for every seed and the reference, since the
episodes are paired). With few seeds the bootstrap's interval is narrower than it should be;
the across-seed t interval is the one a claim about the algorithm uses (docs/evaluation.md).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from bearingrl.stats.metrics import Estimate, mean_ci
from bearingrl.stats.power import PAIRED_METRICS, PairedTest, non_inferiority_bound, paired_t_test

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20261224  # fixed: the same episodes give the same intervals
IQM_METRIC = "tracking_error_burn_in_m"  # the IQM, the probability of improvement and the profiles read it
MAX_GROUP_MEMBERS = 64
_BRACES = re.compile(r"\{([^{}]*)\}")
_LABEL = re.compile(r"^[A-Za-z0-9_.\-]+$")


@dataclass(frozen=True)
class SeedGroup:
    """A recipe's networks: ``label`` (how its rows are named) and one policy spec per seed."""

    label: str
    members: tuple[str, ...]


def expand_braces(pattern: str) -> list[str]:
    """Shell-style brace expansion: ``a{0..2}b`` -> ``a0b a1b a2b``, ``x{p,q}`` -> ``xp xq``;
    several groups expand left to right. ``ValueError`` for an empty or malformed group."""
    match = _BRACES.search(pattern)
    if match is None:
        if "{" in pattern or "}" in pattern:
            raise ValueError(f"unbalanced braces in {pattern!r}")
        return [pattern]
    body = match.group(1)
    span = re.fullmatch(r"(-?\d+)\.\.(-?\d+)", body)
    if span:
        first, last = int(span.group(1)), int(span.group(2))
        step = 1 if last >= first else -1
        items = [str(i) for i in range(first, last + step, step)]
    else:
        items = body.split(",")
        if len(items) < 2 or any(not item for item in items):
            raise ValueError(f"a brace group needs a range {{A..B}} or two or more items {{x,y}}, got {{{body}}}")
    head, tail = pattern[: match.start()], pattern[match.end() :]
    return [expanded for item in items for expanded in expand_braces(head + item + tail)]


def parse_group(text: str) -> SeedGroup:
    """``"LABEL=PATTERN"`` -> ``SeedGroup``; PATTERN holds brace groups (``{0..4}``, ``{1,3}``)
    that expand to two or more policy specs, one per seed. ``ValueError`` naming what is wrong."""
    label, sep, pattern = text.partition("=")
    label, pattern = label.strip(), pattern.strip()
    if not sep or not label or not pattern:
        raise ValueError(f"a seed group looks like LABEL=PATTERN (e.g. sac=runs/sac_s{{0..4}}), got {text!r}")
    if not _LABEL.match(label):
        raise ValueError(f"a seed group's label may hold letters, digits and _ . - only, got {label!r}")
    members = expand_braces(pattern)
    if not 2 <= len(members) <= MAX_GROUP_MEMBERS:
        raise ValueError(
            f"seed group {label!r} must expand to 2-{MAX_GROUP_MEMBERS} policies (one per seed), got {len(members)}"
        )
    if len(set(members)) != len(members):
        raise ValueError(f"seed group {label!r} names a policy twice: {members}")
    return SeedGroup(label, tuple(members))


def iqm(values: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """The interquartile mean: the mean of what is left after dropping ``floor(n / 4)`` values
    from each end (``scipy.stats.trim_mean(x, 0.25)``), over ``axis`` (``None``: all values)."""
    x = np.asarray(values, dtype=np.float64)
    if axis is None:
        x = x.reshape(-1)
        axis = 0
    x = np.moveaxis(x, axis, -1)
    n = x.shape[-1]
    cut = n // 4
    if n == 0 or n - 2 * cut <= 0:
        return np.full(x.shape[:-1], np.nan) if x.ndim > 1 else math.nan
    kept = np.sort(x, axis=-1)[..., cut : n - cut]
    out = kept.mean(axis=-1)
    return float(out) if out.ndim == 0 else out


def improvement_probability(values: np.ndarray, reference: np.ndarray) -> float:
    """``values`` ``[S, E]``, ``reference`` ``[E]`` (lower is better): the share of (seed,
    episode) pairs where the seed's value is below the reference's, ties counting one half."""
    v = np.asarray(values, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)[None, :]
    return float(((v < r) + 0.5 * (v == r)).mean())


@dataclass(frozen=True)
class GroupStatistics:
    """One seed group against the reference on one scenario (the module docstring).

    ``per_seed``: member spec -> metric stem -> ``PairedTest``; ``across``: metric stem ->
    ``Estimate`` of the mean over seeds (t interval, ``S - 1`` degrees of freedom);
    ``across_upper``: metric stem -> one-sided 95 % upper bound of that mean (for
    non-inferiority); ``iqm`` / ``iqm_reference`` / ``iqm_difference`` (group minus reference)
    / ``improvement``: bootstrap estimates on ``IQM_METRIC``."""

    label: str
    reference: str
    members: tuple[str, ...]
    episodes: int
    per_seed: dict[str, dict[str, PairedTest]]
    across: dict[str, Estimate]
    across_upper: dict[str, float]
    iqm: Estimate
    iqm_reference: Estimate
    iqm_difference: Estimate
    improvement: Estimate

    @property
    def seeds(self) -> int:
        return len(self.members)


def _bootstrap(values: np.ndarray, reference: np.ndarray, resamples: int, seed: int) -> tuple[np.ndarray, ...]:
    """Two-stage bootstrap draws (seeds, then episodes) of the group's IQM, the reference's IQM
    and the probability of improvement: three ``[resamples]`` arrays."""
    rng = np.random.default_rng(seed)
    s, e = values.shape
    out = np.empty((3, resamples))
    for k in range(resamples):
        rows = rng.integers(0, s, size=s)
        cols = rng.integers(0, e, size=e)
        sample = values[np.ix_(rows, cols)]
        ref = reference[cols]
        out[0, k] = iqm(sample)
        out[1, k] = iqm(ref)
        out[2, k] = improvement_probability(sample, ref)
    return out[0], out[1], out[2]


def _percentile_estimate(value: float, draws: np.ndarray, n: int, confidence: float = 0.95) -> Estimate:
    low, high = np.quantile(draws, [0.5 - confidence / 2.0, 0.5 + confidence / 2.0])
    return Estimate(float(value), float(low), float(high), n)


def _across_upper(deltas: np.ndarray) -> float:
    """One-sided 95 % upper bound of the mean of ``deltas`` (seeds), t on ``S - 1`` df."""
    deltas = deltas[~np.isnan(deltas)]
    if deltas.size < 2:
        return math.nan
    return non_inferiority_bound(float(deltas.mean()), float(deltas.std(ddof=1)) / math.sqrt(deltas.size), deltas.size)


def group_statistics(
    group: SeedGroup,
    per_episode: Mapping[str, Mapping[str, np.ndarray]],
    reference: str,
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> GroupStatistics:
    """The group's statistics against ``reference`` from ``per_episode`` (label -> metric ->
    ``[E]``, every member and the reference among them, on the same episodes)."""
    missing = [m for m in (*group.members, reference) if m not in per_episode]
    if missing:
        raise ValueError(f"seed group {group.label!r}: no results for {missing}")
    ref = per_episode[reference]
    per_seed: dict[str, dict[str, PairedTest]] = {}
    for member in group.members:
        metrics = per_episode[member]
        per_seed[member] = {
            stem: paired_t_test(np.asarray(metrics[key], dtype=np.float64), np.asarray(ref[key], dtype=np.float64))
            for key, kind, stem, *_ in PAIRED_METRICS
            if kind == "mean" and key in metrics and key in ref
        }
    stems = [stem for stem in per_seed[group.members[0]]]
    across, upper = {}, {}
    for stem in stems:
        deltas = np.array([per_seed[m][stem].value for m in group.members], dtype=np.float64)
        across[stem] = mean_ci(deltas)
        upper[stem] = _across_upper(deltas)
    values = np.stack([np.asarray(per_episode[m][IQM_METRIC], dtype=np.float64) for m in group.members])
    ref_values = np.asarray(ref[IQM_METRIC], dtype=np.float64)
    keep = ~(np.isnan(values).any(axis=0) | np.isnan(ref_values))
    values, ref_values = values[:, keep], ref_values[keep]
    n = int(values.shape[1])
    if resamples < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples}")
    draws = _bootstrap(values, ref_values, resamples, seed)
    return GroupStatistics(
        label=group.label,
        reference=reference,
        members=group.members,
        episodes=n,
        per_seed=per_seed,
        across=across,
        across_upper=upper,
        iqm=_percentile_estimate(iqm(values), draws[0], n),
        iqm_reference=_percentile_estimate(iqm(ref_values), draws[1], n),
        iqm_difference=_percentile_estimate(iqm(values) - iqm(ref_values), draws[0] - draws[1], n),
        improvement=_percentile_estimate(improvement_probability(values, ref_values), draws[2], n),
    )


def performance_profile(values: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The share of ``values`` (``[..., E]``) at most each ``tau`` (``[K]``): ``[..., K]``."""
    v = np.sort(np.asarray(values, dtype=np.float64), axis=-1)
    counts = np.stack([np.searchsorted(row, taus, side="right") for row in v.reshape(-1, v.shape[-1])])
    return (counts / v.shape[-1]).reshape(*v.shape[:-1], len(taus))


def profile_grid(per_episode: Mapping[str, Mapping[str, np.ndarray]], labels: Sequence[str], points: int = 61):
    """``tau`` from 0 to the 99th percentile of every listed policy's ``IQM_METRIC``."""
    pooled = np.concatenate([np.asarray(per_episode[label][IQM_METRIC], dtype=np.float64) for label in labels])
    top = float(np.nanquantile(pooled, 0.99)) if pooled.size else 1.0
    return np.linspace(0.0, max(top, 1e-9), points)


# --------------------------------------------------------------------------- report

GROUP_CSV_HEADER = ["group", "reference", "row", "metric", "n", "value", "ci_low", "ci_high", "upper_95"]
ACROSS_ROW = "mean over seeds"
BOOTSTRAP_ROWS = ("iqm", "iqm_reference", "iqm_difference", "p_improvement")


def group_rows(stats: GroupStatistics) -> list[dict[str, str]]:
    """``seed_groups.csv``'s rows of one group: the mean over seeds and each seed's own row per
    paired metric (``upper_95``: the one-sided 95 % upper bound), then the bootstrap rows."""
    from bearingrl.evaluation.report import fmt
    from bearingrl.stats.power import non_inferiority_bound

    def row(name, metric, est_value, low, high, n, upper=math.nan):
        return {
            "group": stats.label, "reference": stats.reference, "row": name, "metric": metric, "n": str(n),
            "value": fmt(est_value), "ci_low": fmt(low), "ci_high": fmt(high), "upper_95": fmt(upper),
        }  # fmt: skip

    rows = []
    for stem, est in stats.across.items():
        rows.append(row(ACROSS_ROW, stem, est.value, est.low, est.high, stats.seeds, stats.across_upper[stem]))
    for member in stats.members:
        for stem, test in stats.per_seed[member].items():
            upper = non_inferiority_bound(test.value, test.se, test.n)
            rows.append(row(member, stem, test.value, test.low, test.high, test.n, upper))
    for name in BOOTSTRAP_ROWS:
        est = {"iqm": stats.iqm, "iqm_reference": stats.iqm_reference, "iqm_difference": stats.iqm_difference,
               "p_improvement": stats.improvement}[name]  # fmt: skip
        rows.append(row(name, IQM_METRIC, est.value, est.low, est.high, stats.episodes))
    return rows


def groups_csv(all_stats: Sequence[GroupStatistics], scenario: str | None = None) -> str:
    """Every group's rows as CSV (a ``scenario`` column first when ``scenario`` is given)."""
    import csv
    import io

    header = (["scenario"] if scenario is not None else []) + GROUP_CSV_HEADER
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
    writer.writeheader()
    for stats in all_stats:
        for r in group_rows(stats):
            writer.writerow({"scenario": scenario, **r} if scenario is not None else r)
    return buf.getvalue()


def _verdict(stats: GroupStatistics) -> str:
    """The algorithm-level reading of one group, in words."""
    from bearingrl.stats.power import NON_INFERIORITY_MARGINS

    err = stats.across["d_mean_error"]
    if err.high < 0.0:
        words = f"The recipe is ahead of `{stats.reference}` on mean error (across-seed interval below 0)"
    elif err.low > 0.0:
        words = f"The recipe is behind `{stats.reference}` on mean error (across-seed interval above 0)"
    else:
        words = f"The recipe is not shown to differ from `{stats.reference}` on mean error (its interval spans 0)"
    for stem, margin in NON_INFERIORITY_MARGINS.items():
        if stem not in stats.across_upper:
            continue
        bound = stats.across_upper[stem]
        name = "near-collision steps" if "collision" in stem else "lost tracks"
        held = math.isfinite(bound) and bound < margin
        words += (
            f"; {name} {'no worse' if held else 'not shown no worse'} (one-sided 95 % bound "
            f"{100 * bound:+.2f} pp against a margin of {100 * margin:.2f} pp)"
        )
    return words + "."


def groups_markdown(all_stats: Sequence[GroupStatistics]) -> str:
    """One table per group (the mean over seeds, then every seed) and its bootstrap line."""
    from bearingrl.evaluation.report import md_cell
    from bearingrl.stats.power import PAIRED_METRICS

    columns = [(stem, header, scale, pattern) for _, kind, stem, header, scale, pattern in PAIRED_METRICS
               if kind == "mean"]  # fmt: skip
    parts = []
    for stats in all_stats:
        lines = [
            f"### Seed group `{stats.label}`: {stats.seeds} seeds against `{stats.reference}`",
            "",
            "| row | n | " + " | ".join(c[1] for c in columns) + " |",
            "|---|---:|" + "---|" * len(columns),
        ]
        cells = [md_cell(stats.across[stem], scale, pattern) for stem, _, scale, pattern in columns]
        lines.append(f"| **{ACROSS_ROW}** | {stats.seeds} | " + " | ".join(f"**{c}**" for c in cells) + " |")
        for member in stats.members:
            tests = stats.per_seed[member]
            cells = [md_cell(Estimate(t.value, t.low, t.high, t.n), scale, pattern)
                     for t, (_, _, scale, pattern) in zip((tests[c[0]] for c in columns), columns)]  # fmt: skip
            lines.append(f"| `{member}` | {tests[columns[0][0]].n} | " + " | ".join(cells) + " |")
        iq, iqr, iqd, pi = stats.iqm, stats.iqm_reference, stats.iqm_difference, stats.improvement
        lines += [
            "",
            f"Interquartile mean of the per-episode error: {md_cell(iq, 1.0, '{:.2f}')} m against "
            f"{md_cell(iqr, 1.0, '{:.2f}')} m, difference {md_cell(iqd, 1.0, '{:+.2f}')} m; probability of "
            f"improvement over `{stats.reference}` {md_cell(pi, 1.0, '{:.3f}')} (bootstrap 95 % intervals, seeds "
            f"then episodes resampled). {_verdict(stats)}",
            "",
        ]
        parts.append("\n".join(lines))
    return "\n".join(parts)


def compute_groups(
    groups: Sequence[SeedGroup], per_episode: Mapping[str, Mapping[str, np.ndarray]], reference: str | None
) -> list[GroupStatistics]:
    """The statistics of every group whose members and reference all ran (the others skipped)."""
    if reference is None:
        return []
    return [
        group_statistics(g, per_episode, reference)
        for g in groups
        if reference in per_episode and all(m in per_episode for m in g.members)
    ]


def plot_profiles(
    per_episode: Mapping[str, Mapping[str, np.ndarray]], groups: Sequence[SeedGroup], reference: str, path
):
    """Performance profiles: per group, each seed's share of episodes with error at most tau
    (thin) and their mean (thick), the reference dashed. Returns the path."""
    from pathlib import Path

    from bearingrl.evaluation.episode_plot import pyplot, save_figure
    from bearingrl.evaluation.figures import OUTSIDE, POLICY_COLOURS

    plt = pyplot()
    labels = [m for g in groups for m in g.members] + [reference]
    taus = profile_grid(per_episode, labels)
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    ref_curve = performance_profile(np.asarray(per_episode[reference][IQM_METRIC]), taus)
    ax.plot(taus, ref_curve, color="black", ls="--", lw=1.5, label=reference)
    for i, g in enumerate(groups):
        colour = POLICY_COLOURS[i % len(POLICY_COLOURS)]
        curves = performance_profile(np.stack([np.asarray(per_episode[m][IQM_METRIC]) for m in g.members]), taus)
        for curve in curves:
            ax.plot(taus, curve, color=colour, lw=0.6, alpha=0.5)
        ax.plot(taus, curves.mean(axis=0), color=colour, lw=2.0, label=f"{g.label} ({len(g.members)} seeds, mean)")
    ax.set_xlabel("tracking error after burn-in, tau (m)")
    ax.set_ylabel("share of episodes with error <= tau")
    ax.set_xlim(0.0, float(taus[-1]))
    ax.set_ylim(0.0, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, **OUTSIDE)
    return save_figure(fig, Path(path))


__all__ = [
    "GROUP_CSV_HEADER",
    "compute_groups",
    "groups_csv",
    "groups_markdown",
    "group_rows",
    "plot_profiles",
    "BOOTSTRAP_RESAMPLES",
    "IQM_METRIC",
    "GroupStatistics",
    "SeedGroup",
    "expand_braces",
    "group_statistics",
    "improvement_probability",
    "iqm",
    "parse_group",
    "performance_profile",
    "profile_grid",
]
