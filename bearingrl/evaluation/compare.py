"""Evaluate several policies on one evaluation set and write the report, policy by policy.

After every policy the tables are rewritten with all the results so far, so a policy that
fails (or a run that is interrupted) loses nothing that was already computed. A failing
policy is reported by name and the others still run.

Output folder: ``table.md``, ``table.csv`` (bit-identical for the same seed), ``episodes.csv``,
``latency.csv``, ``policies/<policy>.json`` and the figures ``episodes.png``,
``time_series.png``, ``tradeoff.png``; with seed groups (``evaluation.seed_groups``) also
``seed_groups.csv``, ``seed_groups.md`` and the performance profiles ``profiles.png``; and
``.report-files``, the list of what it wrote. A folder describes one run: ``run_comparison``
first removes the files the earlier report in the same folder listed there, and nothing else;
a folder holding files of those names that no report of ours wrote (or a ``policies`` that is a
symlink) is refused before any work (``ForeignFilesError``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bearingrl.evaluation import report
from bearingrl.evaluation.eval_set import EvalSet
from bearingrl.evaluation.evaluator import EvaluationResult, evaluate, measure_latency
from bearingrl.evaluation.policy_spec import PolicyError, PolicySpec, prepare_policy
from bearingrl.files import FolderLock, atomic_write_text

REPORT_FILES = (
    "table.md",
    "table.csv",
    "paired.csv",
    "episodes.csv",
    "latency.csv",
    "episodes.png",
    "time_series.png",
    "tradeoff.png",
    "seed_groups.csv",
    "seed_groups.md",
    "profiles.png",
)
CHUNKS_FOLDER = "chunks"  # finished chunks of a resumable evaluation (evaluation.chunks)


MANIFEST = ".report-files"  # what the last report wrote into its folder, one relative path a line
REPORT_TITLE = "# Policy comparison"  # how a table.md of ours begins (a folder from before manifests)


class ForeignFilesError(ValueError):
    """The output folder holds files of a report's names that no report of ours wrote there."""


def _ours(out: Path) -> list[Path] | None:
    """The files an earlier report wrote into ``out`` (its manifest; for a folder from before
    manifests, the report's names if its ``table.md`` is one of ours), or None if none did."""
    manifest = out / MANIFEST
    if manifest.is_file() and not manifest.is_symlink():
        names = [line.strip() for line in manifest.read_text(encoding="utf-8").splitlines() if line.strip()]
        return [out / n for n in names if ".." not in Path(n).parts and not Path(n).is_absolute()]
    table = out / "table.md"
    if table.is_file() and not table.is_symlink() and table.read_text(encoding="utf-8").startswith(REPORT_TITLE):
        policies = out / "policies"
        listed = [out / name for name in REPORT_FILES]
        if policies.is_dir() and not policies.is_symlink():
            listed += sorted(policies.glob("*.json"))
        return listed
    return None


def check_report_folder(out: str | Path) -> None:
    """``ForeignFilesError`` (before any work) when ``out`` holds files with a report's names
    that no earlier report wrote, or a ``policies`` that is a symlink or not a folder: a report
    replaces only its own files, never a user's or another tool's."""
    out = Path(out)
    policies = out / "policies"
    if policies.is_symlink() or (policies.exists() and not policies.is_dir()):
        raise ForeignFilesError(
            f"{out}: its policies is not a folder of its own (a symlink or a file); choose another --out"
        )
    ours = _ours(out)
    known = set() if ours is None else {p.resolve() for p in ours if p.exists() or p.is_symlink()}
    names = [out / name for name in (*REPORT_FILES, MANIFEST)]
    if policies.is_dir():
        names += sorted(policies.glob("*.json"))
    foreign = [p for p in names if (p.exists() or p.is_symlink()) and (p.is_symlink() or p.resolve() not in known)]
    foreign = [p for p in foreign if not (p.name == MANIFEST and ours is not None)]
    if foreign:
        shown = ", ".join(str(p.relative_to(out)) for p in foreign[:5]) + (" ..." if len(foreign) > 5 else "")
        raise ForeignFilesError(
            f"{out} holds files a comparison would replace that it did not write ({shown}); "
            "choose another --out or move them"
        )


def clear_report(out: Path) -> list[Path]:
    """Remove the files an earlier ``run_comparison`` wrote into ``out`` (as its manifest lists
    them; plain files only, never through a symlink; an emptied ``policies`` folder too);
    returns what was removed."""
    out = Path(out)
    check_report_folder(out)
    removed = [p for p in (_ours(out) or []) if p.is_file() and not p.is_symlink()]
    for path in removed:
        path.unlink()
    policies = out / "policies"
    if policies.is_dir() and not policies.is_symlink() and not any(policies.iterdir()):
        policies.rmdir()
    return removed


def write_manifest(out: Path, files: dict[str, Path]) -> None:
    """Record the files of this report (``Comparison.files``) in ``out/.report-files``."""
    names = sorted({str(Path(p).relative_to(out)) for p in files.values() if Path(p).parent.resolve() in
                    (out.resolve(), (out / "policies").resolve())})  # fmt: skip
    atomic_write_text(out / MANIFEST, "\n".join(names) + "\n")


@dataclass
class Comparison:
    """What ``run_comparison`` produced."""

    results: list[EvaluationResult] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)
    groups: list = field(default_factory=list)  # seed_groups.GroupStatistics of each complete group


def report_meta(eval_set: EvalSet, command: str | None) -> dict:
    """The evaluation set and command line a report's ``table.md`` records (``report.write_table_md``)."""
    return {
        "eval_set": eval_set.name + (f" ({eval_set.role} set)" if eval_set.role else ""),
        "description": eval_set.description,
        "episodes": eval_set.episodes,
        "seed": eval_set.seed,
        "chunk_size": eval_set.chunk_size,
        "burn_in_steps": eval_set.burn_in_steps,
        "command": command,
    }


def write_tables(
    out: Path,
    comparison: Comparison,
    eval_set: EvalSet,
    command: str | None,
    latency_batches: Sequence[int],
    figures: Sequence[Path] = (),
    reference: str | None = None,
    groups: Sequence = (),
) -> None:
    """Write ``table.csv``, ``episodes.csv``, ``latency.csv`` and ``table.md`` for the results
    so far (paired differences against the label ``reference``), and ``seed_groups.csv`` /
    ``seed_groups.md`` for the ``groups`` (``SeedGroup``) whose members have all run."""
    results = comparison.results
    files = comparison.files
    files["table.csv"] = report.write_table_csv(results, out / "table.csv", reference)
    files["episodes.csv"] = report.write_episodes_csv(results, out / "episodes.csv")
    if latency_batches:
        files["latency.csv"] = report.write_latency_csv(results, out / "latency.csv")
    from bearingrl.evaluation import paired_report

    table = paired_report.table_of(results, reference)
    files["paired.csv"] = atomic_write_text(out / "paired.csv", paired_report.paired_csv(table))
    groups_text = _write_groups(out, comparison, groups, table.reference if table is not None else None)
    extra = ""
    if results:
        extra = "## Heavy tails\n\n" + paired_report.distribution_markdown(results)
    if table is not None:
        extra += (
            "\n## Paired against "
            + table.reference
            + "\n\n"
            + paired_report.paired_explanation(table)
            + "\n\n"
            + paired_report.paired_markdown(results, table)
        )
    extra += ("\n" + groups_text) if groups_text else ""
    files["table.md"] = report.write_table_md(
        results,
        out / "table.md",
        report_meta(eval_set, command),
        comparison.failures,
        [str(f) for f in figures],
        latency_batches,
        reference,
        extra,
    )
    write_manifest(out, files)


def _write_groups(out: Path, comparison: Comparison, groups: Sequence, reference: str | None) -> str:
    """``seed_groups.csv`` and ``seed_groups.md`` of the complete groups; their Markdown for ``table.md``."""
    if not groups:
        return ""
    from bearingrl.evaluation import seed_groups

    per_episode = {r.label: r.per_episode for r in comparison.results}
    key = (tuple(per_episode), reference)
    if getattr(comparison, "_groups_key", None) != key:  # the bootstrap once per set of results
        comparison.groups = seed_groups.compute_groups(groups, per_episode, reference)
        comparison._groups_key = key
    text = seed_groups.groups_markdown(comparison.groups)
    files = comparison.files
    files["seed_groups.csv"] = atomic_write_text(out / "seed_groups.csv", seed_groups.groups_csv(comparison.groups))
    files["seed_groups.md"] = atomic_write_text(out / "seed_groups.md", "# Seed groups\n\n" + text)
    return ("## Seed groups\n\n" + text + "\n") if text else ""


def write_figures(
    out: Path, results: Sequence[EvaluationResult], eval_set: EvalSet, groups: Sequence = (), reference=None
) -> list[Path]:
    from bearingrl.evaluation.episode_plot import plot_progressions
    from bearingrl.evaluation.figures import plot_time_series, plot_tradeoff

    paths = []
    episodes = [r.episode for r in results if r.episode is not None]
    if episodes:
        paths.append(plot_progressions(episodes, out / "episodes.png"))
    paths.append(plot_time_series(results, out / "time_series.png", eval_set.burn_in_steps))
    paths.append(plot_tradeoff(results, out / "tradeoff.png"))
    per_episode = {r.label: r.per_episode for r in results}
    complete = [g for g in groups if reference in per_episode and all(m in per_episode for m in g.members)]
    if complete:
        from bearingrl.evaluation.seed_groups import plot_profiles

        paths.append(plot_profiles(per_episode, complete, reference, out / "profiles.png"))
    return paths


def evaluate_on_set(
    spec,
    eval_set: EvalSet,
    latency_batches=(1,),
    *,
    record_episode: bool = True,
    progress=False,
    chunk_cache: Path | None = None,
) -> EvaluationResult:
    """Prepare the policy ``spec`` for ``eval_set``'s world, run it on the set's episodes and
    measure its decision latency at each batch size in ``latency_batches``. With a set whose
    chunks are independent (``chunk_policy_seeds``), finished chunks go to ``chunk_cache``
    (a folder) and are loaded from it on a rerun.

    Raises ``PolicyError`` (naming the policy) when it cannot be built or misbehaves.
    """
    prepared = prepare_policy(spec, eval_set.env)
    if prepared.outside_training:
        import warnings

        warnings.warn(
            f"policy {prepared.label!r} runs outside the world it was trained on: {prepared.outside_training}",
            stacklevel=2,
        )
    result = evaluate(
        prepared,
        eval_set,
        record_episode=record_episode,
        progress=progress,
        chunk_cache=chunk_cache if eval_set.chunk_policy_seeds else None,
    )
    result.outside_training = prepared.outside_training
    result.fingerprint = prepared.fingerprint
    for batch in latency_batches:
        result.latency[str(batch)] = measure_latency(
            prepared, eval_set.env, batch, decisions=20 if batch == 1 else 5, seed=eval_set.seed
        )
    return result


def _label(spec) -> str:
    """The label a spec string, ``PolicySpec`` or prepared policy is reported under."""
    return spec.strip() if isinstance(spec, str) else spec.label  # a spec's label is its stripped text


def progress_bar_over(eval_sets: Sequence[EvalSet], n_policies: int, desc: str = "suite"):
    """One progress bar (with its ETA) over every policy x episode x step of ``eval_sets``."""
    import sys

    from tqdm.auto import tqdm

    total = n_policies * sum(s.episodes * s.env.horizon for s in eval_sets)
    interval = 0.5 if sys.stderr.isatty() else 30.0  # a log file gets a line every 30 s
    return tqdm(total=total, desc=desc, unit="env-step", unit_scale=True, mininterval=interval, smoothing=0.05)


def run_comparison(
    specs: Sequence[str | PolicySpec],
    eval_set: EvalSet,
    out: str | Path,
    *,
    latency_batches: Sequence[int] = (1, 64),
    figures: bool = True,
    progress: bool = True,
    command: str | None = None,
    log: Callable[[str], None] = print,
    reference: str | None = None,
    progress_bar=None,
    workers: int = 1,
    threads: int = 1,
    groups: Sequence = (),
    address: str | None = None,
) -> Comparison:
    """Evaluate every policy in ``specs`` (spec strings, ``PolicySpec`` or ``PreparedPolicy``)
    on ``eval_set`` and write the report into ``out``, replacing an earlier report there.

    The paired differences are taken against the policy labelled ``reference`` (default:
    ``greedy`` if listed, else the first policy); ``ValueError`` before any work when it is not
    one of ``specs``. ``progress_bar``: a caller's bar (``update(n)`` in env steps) to advance
    instead of one bar per policy. With a resumable set (``chunk_policy_seeds``) finished chunks
    are kept in ``out/chunks`` and a rerun continues from them; ``workers`` > 1 runs the chunks
    not yet there on that many processes first (``threads`` torch threads each;
    ``evaluation.parallel``), or with ``address`` as tasks of that Ray cluster, and the tables
    are written from the stored chunks. ``groups``
    (``seed_groups.SeedGroup``, members among ``specs``' labels) add the algorithm-level tables."""
    labels = [_label(spec) for spec in specs]
    reference = report.reference_label(labels, reference)
    for group in groups:
        absent = [m for m in group.members if m not in labels]
        if absent:
            raise ValueError(f"seed group {group.label!r}: {absent} not among the policies")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out, "output folder"):  # one writer at a time (FolderBusyError otherwise)
        if workers > 1 or address is not None:
            from bearingrl.evaluation.parallel import run_missing_chunks

            run_missing_chunks(specs, [(eval_set, out / CHUNKS_FOLDER)], workers, threads=threads, log=log,
                               progress=progress, address=address)  # fmt: skip
        own_bar = None
        if progress and progress_bar is None and len(specs) > 1:  # one bar over every policy, with its ETA
            own_bar = progress_bar = progress_bar_over([eval_set], len(specs), "compare")
        try:
            return _run_comparison(specs, eval_set, out, latency_batches, figures, progress, command, log, reference,
                                   progress_bar, groups)  # fmt: skip
        finally:
            if own_bar is not None:
                own_bar.close()


def _run_comparison(
    specs, eval_set, out, latency_batches, figures, progress, command, log, reference, progress_bar, groups
):
    removed = clear_report(out)
    if removed:
        log(f"removed the previous report in {out} ({len(removed)} files)")
    comparison = Comparison()
    if eval_set.role == "test":
        from bearingrl.evaluation.ledger import look_warnings

        for line in look_warnings(eval_set.name, [(_label(s), getattr(s, "fingerprint", "")) for s in specs]):
            log(f"warning: {line}")
    for spec in specs:
        try:
            result = evaluate_on_set(
                spec,
                eval_set,
                latency_batches,
                progress=progress_bar if progress_bar is not None else progress,
                chunk_cache=out / CHUNKS_FOLDER,
            )
        except PolicyError as err:
            comparison.failures.append(str(err))
            log(f"error: {err}")
            write_tables(out, comparison, eval_set, command, latency_batches, reference=reference, groups=groups)
            continue
        comparison.results.append(result)
        if eval_set.role == "test":  # the set's ledger of looks (evaluation.ledger)
            from bearingrl.evaluation.ledger import record_looks

            record_looks(eval_set.name, [(result.label, result.fingerprint)], eval_set.episodes, command)
        s = result.summary["tracking_error_burn_in_m"]
        log(
            f"{result.label}: tracking error after burn-in {s.value:.2f} m [{s.low:.2f}, {s.high:.2f}]"
            f" ({result.wall_s:.1f} s)"
        )
        comparison.files[f"policies/{result.slug}.json"] = report.write_result_json(
            result, out / "policies" / f"{result.slug}.json"
        )
        write_tables(out, comparison, eval_set, command, latency_batches, reference=reference, groups=groups)
    if figures and comparison.results:
        paths = write_figures(out, comparison.results, eval_set, groups, reference)
        for p in paths:
            comparison.files[p.name] = p
        write_tables(out, comparison, eval_set, command, latency_batches, paths, reference, groups)
    return comparison


__all__ = [
    "MANIFEST",
    "REPORT_FILES",
    "ForeignFilesError",
    "check_report_folder",
    "Comparison",
    "clear_report",
    "report_meta",
    "run_comparison",
    "write_figures",
    "write_tables",
]
