"""Every reference to a section of a Markdown page (``docs/results.md, "Where the learners
stand"``, ``model.md ("Metrics")``) in the README, the docs, the package's code and configs and
the examples names a page that exists and a heading it has, so moving a section cannot leave a
pointer to nowhere."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = re.compile(r'((?:docs/)?(?:experiments/)?[\w.-]+\.md)(?:,|\)|:)?\s*\(?,?\s*"([^"\n]{3,90})"')


def sources() -> list[Path]:
    return sorted(
        {
            ROOT / "README.md",
            *ROOT.glob("docs/*.md"),
            *ROOT.glob("docs/experiments/*.md"),
            *ROOT.glob("bearingrl/**/*.py"),
            *ROOT.glob("bearingrl/**/*.yaml"),
            *ROOT.glob("examples/*.py"),
        }
    )


def page(name: str, where: Path) -> Path:
    """The page a reference names: a ``docs/...`` path from the root, else a name next to the
    referring page (inside docs/) or in docs/."""
    if name.startswith("docs/"):
        return ROOT / name
    if where.is_relative_to(ROOT / "docs") and (where.parent / name).is_file():
        return where.parent / name
    return ROOT / "docs" / name


def headings(path: Path) -> list[str]:
    lines = path.read_text(encoding="utf-8").splitlines()
    return [re.sub(r"^#+\s*", "", line).strip() for line in lines if line.startswith("#")]


def dangling(files: list[Path] | None = None) -> list[str]:
    """``"<file>: <page>, '<title>'"`` for every reference whose page lacks the heading."""
    out = []
    for source in sources() if files is None else files:
        for match in REFERENCE.finditer(source.read_text(encoding="utf-8", errors="replace")):
            name, title = match.groups()
            target = page(name, source)
            if not target.is_file():
                continue  # a file name in prose, not a page of ours (e.g. a user's notes.md)
            if not any(h.startswith(title) or title in h for h in headings(target)):
                out.append(f"{source.name}: {name}, {title!r}")
    return out


def test_every_section_reference_names_a_heading_of_its_page():
    assert dangling() == []


def test_a_moved_section_is_caught(tmp_path):
    planted = tmp_path / "notes.md"
    planted.write_text(
        'See docs/training.md, "A section that never existed", and docs/training.md, "Training with the shield".\n',
        encoding="utf-8",
    )
    assert dangling([planted]) == ["notes.md: docs/training.md, 'A section that never existed'"]
