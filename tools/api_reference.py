"""Build the API reference from the docstrings with pdoc: every public module of the package
(the command line, the benchmarks and the numba kernels are not API), one HTML page each.

    python tools/api_reference.py            # into docs/api/ (not committed: build it to read it)
    python tools/api_reference.py --out DIR

Exits 1, listing them, when pdoc warns (a name in ``__all__`` that does not resolve, a docstring
it cannot parse, ...); ``tests/test_api_reference.py`` runs it, so ``make test`` fails on them.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings
from pathlib import Path

EXCLUDED = ("bearingrl.cli", "bearingrl.bench", "bearingrl.kernels", "bearingrl.__main__")


def public_modules() -> list[str]:
    """Every module of the package but the excluded trees and ``_private`` ones, sorted."""
    import bearingrl

    names = ["bearingrl"]
    for info in pkgutil.walk_packages(bearingrl.__path__, "bearingrl."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts[1:]) or info.name.startswith(EXCLUDED):
            continue
        names.append(info.name)
    return sorted(set(names))


def module_specs(modules: list[str]) -> list[str]:
    """What to hand pdoc: a package without ``__all__`` brings its submodules along itself, so
    those are not named again (pdoc warns about a module given twice)."""
    specs = []
    for name in modules:
        parent = name.rpartition(".")[0]
        if parent and parent != "bearingrl" and not hasattr(importlib.import_module(parent), "__all__"):
            continue
        specs.append(name)
    return specs


def resolve_lazy_names(modules: list[str]) -> None:
    """Load the names a face exports lazily (a module ``__getattr__``), so pdoc finds them."""
    for name in modules:
        module = importlib.import_module(name)
        for attr in getattr(module, "__all__", []):
            getattr(module, attr)


def build(out: Path) -> list[str]:
    """Write the reference into ``out``; returns pdoc's warnings (empty when there are none)."""
    import pdoc
    import pdoc.render

    modules = public_modules()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        resolve_lazy_names(modules)
        pdoc.render.configure(docformat="restructuredtext", search=True, show_source=False)
        pdoc.pdoc(*module_specs(modules), output_directory=out)
    return [f"{w.category.__name__}: {w.message}" for w in caught if _ours(w)]


# annotations that TorchRL's own base classes carry (an attribute every env and transform
# inherits) and that do not resolve outside TorchRL: not this package's docstrings
THIRD_PARTY = ("BaseCollector", "LLMCollector")


def _ours(w: warnings.WarningMessage) -> bool:
    text = str(w.message)
    inherited = text.startswith("Error parsing type annotation") and any(name in text for name in THIRD_PARTY)
    return issubclass(w.category, UserWarning) and not inherited


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/api"), help="output folder (default: %(default)s)")
    args = parser.parse_args(argv)
    problems = build(args.out)
    for line in problems:
        print(line, file=sys.stderr)
    print(f"API reference: {args.out / 'index.html'} ({len(public_modules())} modules)")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
