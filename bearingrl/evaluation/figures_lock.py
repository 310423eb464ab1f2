"""The lock on hand-typed figures: no number in a document changes unnoticed.

The tables of README.md and docs are generated from result files (``evaluation.tables``); the
figures typed in the prose around them are not. Each locked document's text outside its
generated blocks is cut into paragraphs (blank-line separated); for each paragraph with a
number the lock (``docs/figures.lock``, JSON) keeps its opening words and a hash of its numbers
in order. ``bearingrl tables --check`` (run by the test suite) fails when a paragraph's numbers
differ from the lock, naming the paragraph, so a figure edited by hand (a typo, a tampered
claim, a number left behind when a result changed) fails the suite until someone re-locks it
with ``bearingrl tables --lock``, which puts the change in the lock's diff for review.

The lock says a figure has not changed since it was last reviewed; it does not say the figure
is right. Figures that can be generated belong in generated blocks.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Sequence
from pathlib import Path

LOCK_FILE = "docs/figures.lock"
LOCKED_DOCUMENTS = ("README.md", "docs/results.md", "docs/evaluation.md", "bearingrl/data/policies/zoo.yaml")
EXPERIMENTS = "docs/experiments"  # one page per experiment, every one locked too


def locked_documents(root: Path) -> list[str]:
    """``LOCKED_DOCUMENTS`` and every experiment page under ``root``."""
    pages = sorted(p.relative_to(root).as_posix() for p in (Path(root) / EXPERIMENTS).glob("*.md"))
    return [*LOCKED_DOCUMENTS, *pages]


NUMBER = re.compile(r"(?<![A-Za-z_])[-+−]?\d+(?:[.,]\d+)*")
BLOCK = re.compile(r"<!-- tables:(\S+?):begin -->.*?<!-- tables:\1:end -->", re.S)


def paragraphs(text: str) -> list[tuple[str, str]]:
    """``(opening words, numbers hash)`` of every paragraph with a number, outside generated blocks."""
    text = BLOCK.sub("", text)
    out = []
    for para in re.split(r"\n\s*\n", text):
        numbers = NUMBER.findall(para)
        if not numbers:
            continue
        opening = " ".join(para.split())[:70]
        digest = hashlib.sha256("\x00".join(numbers).encode()).hexdigest()[:16]
        out.append((opening, digest))
    return out


def compute_lock(root: Path, documents: Sequence[str] | None = None) -> dict[str, list[list[str]]]:
    """The lock of ``documents`` (paths relative to ``root``; default ``locked_documents``)."""
    documents = locked_documents(root) if documents is None else documents
    return {doc: [list(p) for p in paragraphs((root / doc).read_text(encoding="utf-8"))] for doc in documents}


def write_lock(root: Path, documents: Sequence[str] | None = None) -> Path:
    """Write ``docs/figures.lock`` for the documents as they are now."""
    path = root / LOCK_FILE
    path.write_text(json.dumps(compute_lock(root, documents), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return path


def check_lock(root: Path, documents: Sequence[str] | None = None) -> list[str]:
    """One line per paragraph whose numbers differ from the lock (empty when all agree)."""
    path = root / LOCK_FILE
    if not path.is_file():
        return [f"{path}: no lock (run `bearingrl tables --lock` and review its diff)"]
    try:
        locked = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        return [f"{path}: not JSON ({err}); run `bearingrl tables --lock`"]
    problems = []
    documents = locked_documents(root) if documents is None else documents
    for doc in documents:
        now = [tuple(p) for p in paragraphs((root / doc).read_text(encoding="utf-8"))]
        then = [tuple(p) for p in locked.get(doc, [])]
        if now == then:
            continue
        gone = [p for p in then if p not in now]
        new = [p for p in now if p not in then]
        for opening, _ in new:
            problems.append(f"{doc}: the figures of the paragraph starting {opening!r} are not the locked ones")
        if not new:
            for opening, _ in gone:
                problems.append(f"{doc}: the locked paragraph starting {opening!r} is gone")
    return problems


__all__ = [
    "EXPERIMENTS",
    "LOCKED_DOCUMENTS",
    "LOCK_FILE",
    "locked_documents",
    "check_lock",
    "compute_lock",
    "paragraphs",
    "write_lock",
]
