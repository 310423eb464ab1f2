"""The package's layers point one way: a module imports only from its own layer or the ones
below it (imports inside functions count). ``LAYERS`` is the order, bottom first, as
docs/architecture.md states it; ``KNOWN_UPWARD`` lists the imports that still point up, each to
be moved, and the test fails on any other (and on one of those that is gone, so the list shrinks)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from bearingrl import __file__ as package_init

PACKAGE_DIR = Path(package_init).parent

# bottom first; a module may import from its own layer and every layer before it
LAYERS = (
    ("validation", "yamlio", "files", "processes", "_compat", "compose", "config", "stats"),
    ("sim", "kernels"),
    ("envs",),
    ("policies",),
    ("algorithms",),
    ("training",),
    ("evaluation",),
    ("sweep", "recipe", "distil", "expert_iteration"),  # what needs training and evaluation both
    ("cli", "bench", "__main__"),  # bench's modules are `bearingrl bench`'s subcommands
)
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}

# (importing module, imported module): upward imports that are still there, to be moved
KNOWN_UPWARD = {
    ("bearingrl.envs.gym_adapter", "bearingrl.evaluation.episode_plot"),  # render: a figure module below envs
    ("bearingrl.training.evaluate", "bearingrl.evaluation.evaluator"),  # the training-time evaluation
}


def layer_of(module: str) -> str:
    """The folder (or top-level module) a module is in; ``bearingrl`` itself (its version and
    lazy names) counts as the bottom layer."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "validation"


def modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE_DIR.rglob("*.py"):
        rel = path.relative_to(PACKAGE_DIR).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        found[".".join(["bearingrl", *parts])] = path
    return found


def upward_imports(module: str, source: str) -> set[tuple[str, str]]:
    """``(module, imported)`` for every import in ``source`` of a package module in a higher layer
    (the package's own ``__init__``, its face, names what it exports from anywhere)."""
    out = set()
    if module == "bearingrl":
        return out
    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            if not name.startswith("bearingrl"):
                continue
            here, there = layer_of(module), layer_of(name)
            if here not in RANK or there not in RANK:
                raise AssertionError(f"{module} or {name}: a folder missing from LAYERS")
            if RANK[there] > RANK[here]:
                out.add((module, name))
    return out


def test_every_folder_of_the_package_has_a_layer():
    folders = {layer_of(m) for m in modules()}
    assert folders <= set(RANK), sorted(folders - set(RANK))


def test_imports_point_down_except_the_listed_ones_and_the_list_is_current():
    found = set()
    for module, path in sorted(modules().items()):
        found |= upward_imports(module, path.read_text(encoding="utf-8"))
    assert found - KNOWN_UPWARD == set(), "new upward imports: " + str(sorted(found - KNOWN_UPWARD))
    assert KNOWN_UPWARD - found == set(), "gone, remove from KNOWN_UPWARD: " + str(sorted(KNOWN_UPWARD - found))


@pytest.mark.parametrize(
    "source",
    ["from bearingrl.evaluation.compare import run_comparison", "def f():\n    import bearingrl.cli.train\n"],
)
def test_a_planted_upward_import_is_caught(source):
    assert upward_imports("bearingrl.sim.world", source)  # sim sits below evaluation and cli


def test_a_downward_import_is_not_flagged():
    assert not upward_imports("bearingrl.evaluation.compare", "from bearingrl.training.policy_io import load_policy")


def test_docs_architecture_names_every_module_and_only_modules_that_exist():
    """docs/architecture.md, read against the code: every folder, top-level module and module of
    the package is named there (by its file name or its name), and every ``*.py`` it names exists."""
    import re

    doc = (PACKAGE_DIR.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    files = [p for p in PACKAGE_DIR.rglob("*.py") if p.name != "__init__.py"]
    commands = re.search(r"bearingrl ([\w|-]+)", doc).group(1).split("|")  # the sub-commands, in the drawing

    def named(path) -> bool:
        if path.parent.name == "cli" and path.stem.replace("_", "-") in commands:
            return True  # one module per sub-command
        return path.name in doc or f"`{path.stem}`" in doc or re.search(rf"`{path.stem}\.\w", doc) is not None

    unnamed = [str(p.relative_to(PACKAGE_DIR)) for p in files if not named(p)]
    assert unnamed == []
    folders = [p.name for p in PACKAGE_DIR.iterdir() if (p / "__init__.py").is_file()]
    assert [f for f in folders if f"{f}/" not in doc] == []
    known = {p.name for p in PACKAGE_DIR.parent.rglob("*.py") if ".venv" not in p.parts}
    named = set(re.findall(r"`(?:[\w/]+/)?(\w+\.py)`", doc))
    assert sorted(named - known) == []


def test_the_longest_test_files_named_for_the_schedule_exist():
    from conftest import LONGEST_FILES

    here = Path(__file__).resolve().parent
    assert [name for name in LONGEST_FILES if not (here / name).is_file()] == []
