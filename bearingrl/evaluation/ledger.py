"""The ledger of test-set looks: who was scored on a test set, when, from which commit.

A test set scores a frozen policy once; every further look at it by the same line of work
(another seed, a retuned planner, the same recipe after a change) spends its freshness. So
every ``compare`` on a set whose role is ``test`` appends one row per policy to that set's
ledger, ``<ledger folder>/<set name>.csv``:

``date`` (UTC, ISO 8601), ``commit`` (the package's git commit, ``+dirty`` with uncommitted
changes; empty outside a checkout), ``policy`` (its label), ``family`` (``policy_family``),
``fingerprint`` (what identifies the network or planner: a rerun of the same one has the same),
``episodes`` and ``command``.

``compare`` warns before it runs when a policy's family already has a look at the set, saying how
many and whether the same fingerprint was among them (a rerun that cannot change a choice). The
shipped ledgers (``bearingrl/data/ledger/``) count the project's own looks; the counts in
docs/evaluation.md are generated from them (``bearingrl tables``).

Where rows go: the folder in the environment variable ``BEARINGRL_LEDGER`` if set; else the
package's ``data/ledger`` when the package runs from a git checkout (the project's own record);
else ``~/.local/share/bearingrl/ledger`` (a user's installed copy keeps its own record). A row is
appended with one ``write`` on a file opened with ``O_APPEND`` and ``O_NOFOLLOW`` (never through a
symlink).
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

LEDGER_ENV = "BEARINGRL_LEDGER"
LEDGER_FIELDS = ("date", "commit", "policy", "family", "fingerprint", "episodes", "command")
PACKAGE_LEDGER = Path(__file__).resolve().parents[1] / "data" / "ledger"
_SEED = re.compile(r"(_s\d+|_seed\d+)(?=(_|$))")
_AVERAGE = re.compile(r"_avg\d+$")


def ledger_folder() -> Path:
    """Where this process records its looks (the module docstring)."""
    chosen = os.environ.get(LEDGER_ENV)
    if chosen:
        return Path(chosen)
    if (PACKAGE_LEDGER.parents[2] / ".git").exists():
        return PACKAGE_LEDGER
    return Path.home() / ".local" / "share" / "bearingrl" / "ledger"


def _stem_family(name: str) -> str:
    """A recipe's name without its seed and averaging suffixes (``sac_es_s1_avg5`` -> ``sac_es``)."""
    name = _AVERAGE.sub("", name)
    return _SEED.sub("", name)


def _path_family(path: Path) -> str:
    """The recipe of a policy file or run folder: its run folder's name without the seed; a
    recipe run's ``OUT/seeds/sS/...`` is the recipe folder ``OUT``'s name."""
    folder = path
    if path.suffix in (".pt", ".pth"):
        folder = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    if re.fullmatch(r"s\d+", folder.name) and folder.parent.name == "seeds":
        return folder.parent.parent.name or folder.name
    return _stem_family(folder.name or path.name)


def policy_family(label: str) -> str:
    """The line of work a policy belongs to: a planner's name (``mcts:iterations=20`` ->
    ``mcts``), a shipped or trained network's recipe without its seed and averaging
    (``pretrained:sac_entropy_shield_avg5`` and ``runs/sac_entropy_shield_s3/policy_avg5.pt`` ->
    ``sac_entropy_shield``; ``runs/recipes/NAME/seeds/s3/policy_avg5.pt`` -> ``NAME``), each
    ``+`` part in turn (``mcts+prior:pretrained:x_avg5`` ->
    ``mcts+prior:x``)."""
    parts = []
    for part in label.strip().split("+"):
        head, _, rest = part.partition(":")
        if head == "pretrained":
            parts.append(_stem_family(rest))
        elif head == "prior":
            parts.append("prior:" + policy_family(rest))
        elif "/" in part or part.endswith((".pt", ".pth")):
            parts.append(_path_family(Path(part)))
        else:
            parts.append(head)
    return "+".join(parts)


@dataclass(frozen=True)
class Look:
    """One row of a ledger."""

    date: str
    commit: str
    policy: str
    family: str
    fingerprint: str
    episodes: int
    command: str


def read_ledger(path: str | Path) -> list[Look]:
    """The looks in a ledger file (none when it does not exist). ``ValueError`` naming the file
    and the line for a damaged one."""
    path = Path(path)
    if not path.is_file():
        return []
    looks = []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or tuple(reader.fieldnames) != LEDGER_FIELDS:
            raise ValueError(f"{path}: not a ledger (its header must be {','.join(LEDGER_FIELDS)})")
        for number, row in enumerate(reader, start=2):
            try:
                looks.append(Look(**{**row, "episodes": int(row["episodes"])}))
            except (TypeError, ValueError):
                raise ValueError(f"{path}, line {number}: a damaged row; repair or remove it") from None
    return looks


def ledger_path(eval_set_name: str, folder: str | Path | None = None) -> Path:
    """The ledger file of a set."""
    if not re.fullmatch(r"[A-Za-z0-9_.\-]+", eval_set_name):
        raise ValueError(f"an evaluation set's name may hold letters, digits and _ . - only, got {eval_set_name!r}")
    return Path(folder if folder is not None else ledger_folder()) / f"{eval_set_name}.csv"


def earlier_looks(eval_set_name: str, labels: Iterable[str], folder: str | Path | None = None) -> dict[str, list[Look]]:
    """label -> the looks of its family already in the set's ledger (only labels that have some)."""
    looks = read_ledger(ledger_path(eval_set_name, folder))
    out = {}
    for label in labels:
        family = policy_family(label)
        same = [look for look in looks if look.family == family]
        if same:
            out[label] = same
    return out


def look_warnings(
    eval_set_name: str, policies: Sequence[tuple[str, str]], folder: str | Path | None = None
) -> list[str]:
    """One line per policy ``(label, fingerprint)`` whose family was scored on the set before."""
    earlier = earlier_looks(eval_set_name, [label for label, _ in policies], folder)
    lines = []
    for label, fingerprint in policies:
        if label not in earlier:
            continue
        looks = earlier[label]
        rerun = any(look.fingerprint == fingerprint and fingerprint for look in looks)
        lines.append(
            f"test set {eval_set_name}: look {len(looks) + 1} of the family {policy_family(label)!r} "
            f"(earlier: {', '.join(sorted({look.policy for look in looks}))}; first {looks[0].date[:10]})"
            + ("; this very policy was scored before: a rerun" if rerun else "")
            + ". A choice made after this look is no longer tested by this set: use a fresh test set."
        )
    return lines


def _commit() -> str:
    from bearingrl.training.provenance import git_state

    state = git_state()
    if not state["git_commit"]:
        return ""
    return state["git_commit"][:12] + ("+dirty" if state["git_dirty"] else "")


def record_looks(
    eval_set_name: str,
    policies: Sequence[tuple[str, str]],
    episodes: int,
    command: str | None,
    folder: str | Path | None = None,
    date: str | None = None,
) -> Path:
    """Append one row per ``(label, fingerprint)`` to the set's ledger; returns its path."""
    path = ledger_path(eval_set_name, folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    stamp = date or datetime.now(UTC).replace(microsecond=0).isoformat()
    commit = _commit()
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    for label, fingerprint in policies:
        writer.writerow([stamp, commit, label, policy_family(label), fingerprint, episodes, command or ""])
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags, 0o644)
    try:
        if os.fstat(fd).st_size == 0:
            os.write(fd, (",".join(LEDGER_FIELDS) + "\n").encode())
        os.write(fd, buf.getvalue().encode())
    finally:
        os.close(fd)
    return path


def count_runs(looks) -> int:
    """How many runs wrote ``looks`` (in file order): a run records its policies one after
    another, each when it is scored, so consecutive rows with the same command and commit are one
    run until a policy comes again (a rerun of the same command)."""
    runs, key, seen = 0, None, set()
    for look in looks:
        if (look.command, look.commit) != key or look.policy in seen:
            runs, key, seen = runs + 1, (look.command, look.commit), set()
        seen.add(look.policy)
    return runs


def ledger_counts(folder: str | Path) -> list[dict[str, object]]:
    """Per ledger file in ``folder`` (by set name): looks, distinct policies, distinct families,
    runs (``count_runs``), first and last date."""
    rows = []
    for path in sorted(Path(folder).glob("*.csv")):
        looks = read_ledger(path)
        if not looks:
            continue
        rows.append(
            {
                "set": path.stem,
                "looks": len(looks),
                "runs": count_runs(looks),
                "policies": len({look.policy for look in looks}),
                "families": len({look.family for look in looks}),
                "first": min(look.date for look in looks)[:10],
                "last": max(look.date for look in looks)[:10],
            }
        )
    return rows


def ledger_markdown(folder: str | Path) -> str:
    """The table of ``ledger_counts`` for docs/evaluation.md."""
    lines = [
        "| test set | looks (policy rows) | runs | distinct policies | families | first | last |",
        "|---|---:|---:|---:|---:|---|---|",
    ]
    for r in ledger_counts(folder):
        cells = [r[k] for k in ("set", "looks", "runs", "policies", "families", "first", "last")]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines) + "\n"


__all__ = [
    "LEDGER_ENV",
    "LEDGER_FIELDS",
    "Look",
    "earlier_looks",
    "ledger_counts",
    "ledger_folder",
    "ledger_markdown",
    "ledger_path",
    "look_warnings",
    "policy_family",
    "read_ledger",
    "record_looks",
]
