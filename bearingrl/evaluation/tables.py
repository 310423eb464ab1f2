"""The results tables of README.md and docs/results.md, generated from suite v2's result files.

``bearingrl tables`` reads the ``summary.csv`` and ``paired_summary.csv`` that
``bearingrl compare --eval-set suite-v2`` wrote (the shipped copies live in
``bearingrl/data/results/suite-v2/``), renders the tables and writes each between its markers in the
documents::

    <!-- tables:NAME:begin -->
    ...generated...
    <!-- tables:NAME:end -->

so no number in README or docs can drift from its file. ``--check`` writes nothing and exits 1
when a document differs from what its files give (a test runs it).

Blocks: ``readme`` (the mean tracking error per world of the main policies, with the corrected
markers against greedy), ``results-NAME`` for each scenario folder given (every policy's
heavy-tail metrics and paired differences with markers and the power footer).
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bearingrl.evaluation.eval_set import world_name
from bearingrl.files import atomic_write_text
from bearingrl.stats.metrics import METRICS
from bearingrl.stats.power import PAIRED_METRICS

BEGIN = "<!-- tables:{name}:begin -->"
END = "<!-- tables:{name}:end -->"
WORLD_TITLES = {"default": "default", "noisy": "noisy", "fast": "fast", "front_back": "front_back"}
PRIVILEGED_PREFIXES = ("orbit",)  # planners that read the true target (references, not baselines)
LEDGER_SOURCE = "ledger"  # the source name of the test-set ledgers' folder (bearingrl/data/ledger)


# the columns every table reads (the others, such as a median or an interval, may be absent in
# older folders and show as "n/a" or without their interval)
SUMMARY_COLUMNS = ("scenario", "policy", "episodes", "status", "tracking_error_burn_in_m")
# a scenario's heavy-tail table: (metric, summary.csv column stem); names and digits from METRICS
HEAVY_TAIL_COLUMNS = (
    ("tracking_error_burn_in_m", "tracking_error_burn_in_m"),
    ("tracking_error_burn_in_median_m", "tracking_error_burn_in_median_m"),
    ("lost_track", "lost_track"),
    ("near_collision_step_fraction", "near_collision_step_fraction"),
    ("any_near_collision", "episodes_with_near_collision"),
)
PAIRED_COLUMNS = ("scenario", "policy", "metric", "value", "marker")
GROUP_COLUMNS = ("scenario", "group", "row", "metric")


def _require_columns(path: Path, columns: Sequence[str]) -> None:
    with open(path, newline="", encoding="utf-8") as fh:
        header = next(csv.reader(fh), [])
    missing = [c for c in columns if c not in header]
    if missing:
        raise ValueError(f"{path}: no column {', '.join(missing)} (a result file of bearingrl compare has them)")


@dataclass
class SuiteFiles:
    """One suite run's result rows: ``summary`` (scenario -> policy -> CSV row) and ``paired``
    (scenario -> policy -> metric -> CSV row; the ``(minimum detectable)`` rows under that name)."""

    summary: dict[str, dict[str, dict[str, str]]]
    paired: dict[str, dict[str, dict[str, dict[str, str]]]]
    scenarios: list[str]
    # scenario -> group -> row -> metric -> CSV row (seed_groups_summary.csv; empty without groups)
    groups: dict[str, dict[str, dict[str, dict[str, dict[str, str]]]]] = field(default_factory=dict)

    @staticmethod
    def read(folder: str | Path) -> SuiteFiles:
        folder = Path(folder)
        summary: dict[str, dict[str, dict[str, str]]] = {}
        scenarios: list[str] = []
        for path in ("summary.csv", "paired_summary.csv"):
            if not (folder / path).is_file():
                raise ValueError(f"{folder}: no {path} (the output folder of `bearingrl compare --eval-set suite-v2`)")
        _require_columns(folder / "summary.csv", SUMMARY_COLUMNS)
        _require_columns(folder / "paired_summary.csv", PAIRED_COLUMNS)
        if (folder / "seed_groups_summary.csv").is_file():
            _require_columns(folder / "seed_groups_summary.csv", GROUP_COLUMNS)
        with open(folder / "summary.csv", newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                if row["scenario"] not in summary:
                    scenarios.append(row["scenario"])
                summary.setdefault(row["scenario"], {})[row["policy"]] = row
        paired: dict[str, dict[str, dict[str, dict[str, str]]]] = {}
        with open(folder / "paired_summary.csv", newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                paired.setdefault(row["scenario"], {}).setdefault(row["policy"], {})[row["metric"]] = row
        groups: dict[str, dict[str, dict[str, dict[str, dict[str, str]]]]] = {}
        if (folder / "seed_groups_summary.csv").is_file():
            with open(folder / "seed_groups_summary.csv", newline="", encoding="utf-8") as fh:
                for row in csv.DictReader(fh):
                    by_group = groups.setdefault(row["scenario"], {}).setdefault(row["group"], {})
                    by_group.setdefault(row["row"], {})[row["metric"]] = row
        return SuiteFiles(summary, paired, scenarios, groups)


def _num(text: str) -> float:
    return math.nan if text in ("", None) else float(text)


def _ci(row: Mapping[str, str], stem: str, scale: float = 1.0, digits: int = 2) -> str:
    value, low, high = (_num(row.get(f"{stem}{s}", "")) for s in ("", "_ci_low", "_ci_high"))
    if math.isnan(value):
        return "n/a"
    if math.isnan(low):
        return f"{value * scale:.{digits}f}"
    return f"{value * scale:.{digits}f} [{low * scale:.{digits}f}, {high * scale:.{digits}f}]"


def _label(policy: str) -> str:
    mark = " *(privileged)*" if policy.startswith(PRIVILEGED_PREFIXES) else ""
    return f"`{policy}`{mark}"


def readme_table(files: SuiteFiles, policies: Sequence[str] | None = None) -> str:
    """Mean tracking error after burn-in per world (rows: ``policies``, default all), each
    non-reference cell with its Holm-corrected marker against the reference and the median
    beside it, and the episodes and detectable differences per world."""
    scenarios = files.scenarios
    first = files.summary[scenarios[0]]
    policies = list(policies or first)
    known = {p for s in scenarios for p in files.summary.get(s, {})}
    unknown = [p for p in policies if p not in known]
    if unknown:  # a misspelt row would render as dashes and pass --check
        raise ValueError(f"policies {unknown} are in no world of the source; its policies: {sorted(known)}")
    header = ["policy"] + [WORLD_TITLES.get(world_name(s), world_name(s)) for s in scenarios]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for policy in policies:
        cells = [_label(policy)]
        for s in scenarios:
            row = files.summary.get(s, {}).get(policy)
            if row is None or row.get("status") != "ok":
                cells.append("-")
                continue
            cell = _ci(row, "tracking_error_burn_in_m")
            mark = files.paired.get(s, {}).get(policy, {}).get("d_mean_error", {}).get("marker", "")
            median = _num(row.get("tracking_error_burn_in_median_m", ""))
            tail = "" if math.isnan(median) else f"; median {median:.2f}"
            cells.append((f"**{cell} ({mark})**" if mark else cell) + tail)
        lines.append("| " + " | ".join(cells) + " |")
    episodes = ["episodes"] + [next(iter(files.summary[s].values()))["episodes"] for s in scenarios]
    mde = ["detectable Δ (80 % power)"]
    for s in scenarios:
        row = files.paired.get(s, {}).get("(minimum detectable)", {}).get("d_mean_error")
        mde.append("n/a" if row is None else f"{_num(row['value']):.2f} m")
    lines.append("| " + " | ".join(episodes) + " |")
    lines.append("| " + " | ".join(mde) + " |")
    return "\n".join(lines) + "\n"


def scenario_tables(files: SuiteFiles, scenario: str) -> str:
    """Every policy of ``scenario``: the heavy-tail metrics, then the paired differences against
    the reference with their corrected p-values and markers, and the power footer."""
    if scenario not in files.summary:
        raise ValueError(f"no world {scenario!r} in the source; its worlds: {list(files.summary)}")
    summary = files.summary[scenario]
    paired = files.paired.get(scenario, {})
    header = ["policy"] + [METRICS[key].header(short=True) for key, _ in HEAVY_TAIL_COLUMNS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for policy, row in summary.items():
        if row.get("status") != "ok":
            lines.append(f"| {_label(policy)} | failed: {row.get('note', '')} |" + " |" * (len(header) - 2))
            continue
        lines.append(
            "| "
            + " | ".join(
                [_label(policy)]
                + [_ci(row, stem, METRICS[key].scale, METRICS[key].digits) for key, stem in HEAVY_TAIL_COLUMNS]
            )
            + " |"
        )
    reference = next((m["reference"] for rows in paired.values() for m in rows.values()), None)
    if reference is None:
        return "\n".join(lines) + "\n"
    lines += [
        "",
        f"Paired against `{reference}` (Holm-corrected p-values; **better**/**worse** only where p < 0.05):",
        "",
    ]
    head = ["policy"] + [c[3] for c in PAIRED_METRICS] + ["no worse? (one-sided 95 % bound; margin)"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for policy in summary:
        rows = paired.get(policy)
        if policy == reference or rows is None:
            continue
        cells = [_label(policy)]
        for _, _, stem, _, scale, _ in PAIRED_METRICS:
            r = rows.get(stem)
            if r is None:
                cells.append("n/a")
                continue
            digits = 2 if scale == 1.0 or stem == "d_near_collision_steps" else 1
            v, lo, hi = (_num(r[k]) * scale for k in ("value", "ci_low", "ci_high"))
            cell = f"{v:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}], p = {_num(r['p_holm']):.2g}"
            cells.append(f"**{cell} {r['marker']}**" if r["marker"] else cell)
        cells.append(_non_inferiority_cell(rows))
        lines.append("| " + " | ".join(cells) + " |")
    mde = paired.get("(minimum detectable)", {})
    cells = ["detectable Δ (80 % power; at α/m)"]
    for _, _, stem, _, scale, _ in PAIRED_METRICS:
        r = mde.get(stem)
        digits = 2 if scale == 1.0 or stem == "d_near_collision_steps" else 1
        cells.append(
            "n/a" if r is None else f"{_num(r['value']) * scale:.{digits}f} ({_num(r['p_holm']) * scale:.{digits}f})"
        )
    cells.append("")
    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _delta(row: Mapping[str, str] | None, scale: float, digits: int) -> str:
    if row is None:
        return "-"
    v, lo, hi = (_num(row[k]) * scale for k in ("value", "ci_low", "ci_high"))
    return f"{v:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def group_table(files: SuiteFiles, label: str, chosen: str | None = None) -> str:
    """The seed group ``label`` per world: the mean over seeds of the paired difference in mean
    error with its across-seed interval (bold where it excludes 0), every seed's own difference,
    the chosen network's (``chosen``, with its corrected marker), the IQM difference, the
    probability of improvement and the near-collision steps' algorithm-level verdict."""
    from bearingrl.evaluation.seed_groups import ACROSS_ROW, BOOTSTRAP_ROWS
    from bearingrl.stats.power import NON_INFERIORITY_MARGINS

    scenarios = [s for s in files.scenarios if label in files.groups.get(s, {})]
    if not scenarios:
        raise ValueError(f"no seed group {label!r} in the source's seed_groups_summary.csv")
    header = ["Δ mean error from the reference (m)"] + [
        WORLD_TITLES.get(world_name(s), world_name(s)) for s in scenarios
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    first = files.groups[scenarios[0]][label]
    seeds = first[ACROSS_ROW]["d_mean_error"]["n"]
    cells = []
    for s in scenarios:
        row = files.groups[s][label][ACROSS_ROW]["d_mean_error"]
        cell = _delta(row, 1.0, 2)
        cells.append(f"**{cell}**" if _num(row["ci_high"]) < 0 or _num(row["ci_low"]) > 0 else cell)
    reference = first[ACROSS_ROW]["d_mean_error"]["reference"]
    lines.append(f"| `{label}`: mean over {seeds} seeds (t interval over seeds) | " + " | ".join(cells) + " |")
    members = [r for r in first if r not in (ACROSS_ROW, *BOOTSTRAP_ROWS)]
    for i, member in enumerate(members):
        cells = [_delta(files.groups[s][label].get(member, {}).get("d_mean_error"), 1.0, 2) for s in scenarios]
        lines.append(f"| seed {i}: `{member}` | " + " | ".join(cells) + " |")
    if chosen is not None:
        cells = []
        for s in scenarios:
            row = files.paired.get(s, {}).get(chosen, {}).get("d_mean_error")
            cell = _delta(row, 1.0, 2)
            cells.append(f"**{cell} ({row['marker']})**" if row is not None and row["marker"] else cell)
        lines.append(f"| the chosen network `{chosen}` | " + " | ".join(cells) + " |")
    cells = [_delta(files.groups[s][label]["iqm_difference"]["tracking_error_burn_in_m"], 1.0, 2) for s in scenarios]
    lines.append("| IQM difference, all seeds' episodes (bootstrap) | " + " | ".join(cells) + " |")
    cells = []
    for s in scenarios:
        row = files.groups[s][label]["p_improvement"]["tracking_error_burn_in_m"]
        cells.append(f"{_num(row['value']):.3f} [{_num(row['ci_low']):.3f}, {_num(row['ci_high']):.3f}]")
    lines.append(f"| probability of improvement over `{reference}` | " + " | ".join(cells) + " |")
    margin = NON_INFERIORITY_MARGINS["d_near_collision_steps"]
    cells = []
    for s in scenarios:
        row = files.groups[s][label][ACROSS_ROW]["d_near_collision_steps"]
        upper = _num(row["upper_95"])
        verdict = "no worse" if math.isfinite(upper) and upper < margin else "not shown no worse"
        cells.append(f"{100 * _num(row['value']):+.2f} (bound {100 * upper:+.2f}): {verdict}")
    lines.append(
        f"| Δ near-collision steps (pp), mean over seeds (one-sided 95 % bound; margin {100 * margin:.2f} pp) | "
        + " | ".join(cells)
        + " |"
    )
    return "\n".join(lines) + "\n"


NON_INFERIORITY_NAMES = {"d_near_collision_steps": "near-collision steps", "d_lost_track": "lost track"}


def one_sided_bound(row: Mapping[str, str]) -> float:
    """The one-sided 95 % upper bound of a paired t row, from its two-sided 95 % interval and n."""
    from bearingrl.stats.metrics import student_t_quantile

    n = int(float(row["n"]))
    value, low, high = (_num(row[k]) for k in ("value", "ci_low", "ci_high"))
    if n < 2 or math.isnan(low):
        return math.nan
    se = (high - low) / (2.0 * student_t_quantile(0.975, n - 1))
    return value + student_t_quantile(0.95, n - 1) * se


def _non_inferiority_cell(rows: Mapping[str, Mapping[str, str]]) -> str:
    """``near-collision steps: yes (+0.10 < +0.25 pp); lost track: no (+1.4 ≥ +1.0 pp)``."""
    from bearingrl.stats.power import NON_INFERIORITY_MARGINS

    parts = []
    for stem, margin in NON_INFERIORITY_MARGINS.items():
        row = rows.get(stem)
        if row is None:
            continue
        bound = one_sided_bound(row)
        held = math.isfinite(bound) and bound < margin
        parts.append(
            f"{NON_INFERIORITY_NAMES[stem]}: {'yes' if held else 'no'} "
            f"({100 * bound:+.2f} {'<' if held else '≥'} +{100 * margin:.2f} pp)"
        )
    return "; ".join(parts) or "n/a"


ROUNDS_PREFIX = "rounds_"  # an expert-iteration record: rounds_<run>.csv, a run's rounds.csv as written


@dataclass
class RoundsFiles:
    """The shipped ``rounds.csv`` of expert-iteration runs: run name -> its rows."""

    runs: dict[str, list[dict[str, str]]]

    @staticmethod
    def holds(folder: str | Path) -> bool:
        folder = Path(folder)
        return not (folder / "summary.csv").is_file() and any(folder.glob(f"{ROUNDS_PREFIX}*.csv"))

    @staticmethod
    def read(folder: str | Path) -> RoundsFiles:
        runs = {}
        for path in sorted(Path(folder).glob(f"{ROUNDS_PREFIX}*.csv")):
            _require_columns(path, ("round", "guided", "val_greedy_m", "val_net_delta_m", "val_tree_delta_m"))
            with open(path, newline="", encoding="utf-8") as fh:
                runs[path.stem[len(ROUNDS_PREFIX) :]] = list(csv.DictReader(fh))
        return RoundsFiles(runs)


def rounds_table(files: RoundsFiles) -> str:
    """Each expert-iteration run's curve: per round, the tree that searched, its error on the
    round's episodes, and on the validation episodes greedy's error and the network's and the tree
    with it (differences from greedy, paired, 95 % intervals; near-collision steps in %)."""

    def delta(row, tag):
        value, low, high = (_num(row[f"val_{tag}_delta{s}"]) for s in ("_m", "_low", "_high"))
        return f"{value:+.2f} [{low:+.2f}, {high:+.2f}]"

    lines = [
        "| run | round | search | search error (m) | greedy (m) | network − greedy (m) | tree + network − greedy (m) "
        "| near-collision steps, greedy / network / tree (%) |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for run, rows in files.runs.items():
        for row in rows:
            search = "tree + network" if row["guided"] == "True" else "plain tree"
            near = " / ".join(f"{_num(row[f'val_{t}_near_pct']):.2f}" for t in ("greedy", "net", "tree"))
            lines.append(
                f"| `{run}` | {row['round']} | {search} | {_num(row['search_error_m']):.2f} "
                f"| {_num(row['val_greedy_m']):.2f} | {delta(row, 'net')} | {delta(row, 'tree')} | {near} |"
            )
    return "\n".join(lines) + "\n"


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the block ``name`` replaced by ``body``; ``ValueError`` when its markers
    are missing."""
    begin, end = BEGIN.format(name=name), END.format(name=name)
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise ValueError(f"no block {name!r}: add the lines {begin!r} and {end!r}")
    return pattern.sub(lambda _: f"{begin}\n{body}{end}", text, count=1)


def blocks_in(text: str) -> list[str]:
    """The names of the blocks in ``text``."""
    return re.findall(r"<!-- tables:(\S+?):begin -->", text)


def render_block(name: str, sources: Mapping[str, SuiteFiles | Path]) -> str:
    """The body of block ``name``: ``SOURCE`` or ``SOURCE:policy,policy`` for a README table of a
    source (``readme`` = ``suite-v2``), ``SOURCE/SCENARIO`` for a scenario's tables,
    ``SOURCE@GROUP`` or ``SOURCE@GROUP=CHOSEN`` for a seed group's table (with the chosen
    network's row), ``ledger`` for the counts of the test-set ledgers (``evaluation.ledger``), and
    ``SOURCE`` alone for a folder of expert-iteration rounds (``rounds_table``)."""
    if name == LEDGER_SOURCE:
        from bearingrl.evaluation.ledger import ledger_markdown

        return ledger_markdown(sources[LEDGER_SOURCE])
    if isinstance(sources.get(name), RoundsFiles):
        return rounds_table(sources[name])
    if "@" in name:
        source, group = name.split("@", 1)
        group, _, chosen = group.partition("=")
        return group_table(sources[source], group, chosen or None)
    if "/" in name:
        source, scenario = name.split("/", 1)
        return scenario_tables(sources[source], scenario)
    source, _, policies = name.partition(":")
    return readme_table(sources[source], [p for p in policies.split(",") if p] or None)


def update(documents: Sequence[str | Path], sources: Mapping[str, str | Path], check: bool = False) -> list[Path]:
    """Regenerate every block of ``documents`` from ``sources`` (name -> result folder); returns
    the documents that changed (with ``check``: that would change; nothing is written)."""
    files = {
        name: Path(folder)
        if name == LEDGER_SOURCE
        else RoundsFiles.read(folder)
        if RoundsFiles.holds(folder)
        else SuiteFiles.read(folder)
        for name, folder in sources.items()
    }
    updated: dict[Path, str] = {}
    for doc in map(Path, documents):
        text = doc.read_text(encoding="utf-8")
        new = text
        for name in blocks_in(text):
            source = re.split(r"[/:@]", name, maxsplit=1)[0]
            if source not in files:
                raise ValueError(f"{doc}: block {name!r} names the unknown source {source!r}; sources: {list(files)}")
            try:
                body = render_block(name, files)
            except KeyError as err:  # a result file without a column or a world the block needs
                raise ValueError(f"{doc}: block {name!r}: the source has no {err}") from None
            except ValueError as err:
                raise ValueError(f"{doc}: block {name!r}: {err}") from None
            new = replace_block(new, name, body)
        if new != text:
            updated[doc] = new
    if not check:  # every block rendered first: a bad block leaves every document as it was
        for doc, new in updated.items():
            atomic_write_text(doc, new)
    return list(updated)


__all__ = [
    "LEDGER_SOURCE",
    "ROUNDS_PREFIX",
    "RoundsFiles",
    "SuiteFiles",
    "blocks_in",
    "group_table",
    "readme_table",
    "render_block",
    "replace_block",
    "rounds_table",
    "scenario_tables",
    "update",
]
