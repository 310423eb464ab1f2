"""The package's import structure: every module imports on its own (nothing of the package loaded before it),
no module imports another one in a cycle (imports inside functions count), and no module
imports another module's private (``_name``) name. These read the whole ``bearingrl``
package, every module found by ``pkgutil``."""

from __future__ import annotations

import ast
import json
import os
import pkgutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from functools import cache
from pathlib import Path

import pytest

import bearingrl

PACKAGE_DIR = Path(bearingrl.__file__).parent


def _walk(path: Path, prefix: str):
    """``(module name, source file)`` of every module under ``path``, found without importing
    them (``pkgutil.walk_packages`` would import every package to look inside it)."""
    for info in pkgutil.iter_modules([str(path)]):
        name = prefix + info.name
        if info.ispkg:
            yield name, path / info.name / "__init__.py"
            yield from _walk(path / info.name, name + ".")
        else:
            yield name, path / f"{info.name}.py"


MODULES = dict([("bearingrl", PACKAGE_DIR / "__init__.py"), *_walk(PACKAGE_DIR, "bearingrl.")])


ISOLATED_IMPORTS = """
import importlib, json, sys, traceback
results = {}
for name in sys.argv[1:]:
    for loaded in [m for m in sys.modules if m == "bearingrl" or m.startswith("bearingrl.")]:
        del sys.modules[loaded]  # every bearingrl module afresh; torch & co. stay imported
    try:
        importlib.import_module(name)
        results[name] = None
    except BaseException:
        results[name] = traceback.format_exc()
print(json.dumps(results))
"""


@cache
def _fresh_imports() -> dict[str, str | None]:
    """Every module imported on its own: one fresh interpreter that, before each module, drops
    every ``bearingrl`` module it has loaded, so each import starts from nothing of the package
    (third-party libraries stay loaded: what they do at import is theirs). Two interpreters,
    half the modules each. ``{module: traceback or None}``."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    names = list(MODULES)
    halves = [names[0::2], names[1::2]]

    def run(part: list[str]) -> dict[str, str | None]:
        command = [sys.executable, "-c", ISOLATED_IMPORTS, *part]
        done = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=PACKAGE_DIR.parent)
        assert done.returncode == 0, done.stderr[-3000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    with ThreadPoolExecutor(max_workers=2) as pool:
        out: dict[str, str | None] = {}
        for part in pool.map(run, halves):
            out.update(part)
        return out


@pytest.mark.parametrize("module", list(MODULES))
def test_every_module_imports_alone(module):
    error = _fresh_imports()[module]
    assert error is None, f"import {module} on its own failed:\n{error[-3000:]}"


def test_the_isolation_check_catches_a_module_that_needs_another_imported_first(tmp_path):
    """A package whose module ``b`` uses ``pkg.a`` without importing it passes when ``a`` was
    imported before it and fails alone: the check drops what earlier imports left."""
    pkg = tmp_path / "bearingrl_probe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("X = 1\n")
    (pkg / "b.py").write_text("import bearingrl_probe\nY = bearingrl_probe.a.X\n")
    script = ISOLATED_IMPORTS.replace('"bearingrl"', '"bearingrl_probe"').replace('"bearingrl.', '"bearingrl_probe.')
    command = [sys.executable, "-c", script, "bearingrl_probe.a", "bearingrl_probe.b"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    results = json.loads(done.stdout.strip().splitlines()[-1])
    assert results["bearingrl_probe.a"] is None
    assert "AttributeError" in results["bearingrl_probe.b"]  # without the purge it would pass


def _package_of(module: str) -> str:
    """The package a module's relative imports start from."""
    return module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]


def _imports(module: str):
    """``(imported module, name or None, line)`` of every import statement in ``module``, at any
    depth (inside functions too). ``from m import n`` gives ``(m, n)``; ``import m`` gives
    ``(m, None)``; relative imports are resolved."""
    tree = ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = _package_of(module).split(".")
                anchor = ".".join(parts[: len(parts) - node.level + 1])
                base = f"{anchor}.{base}" if base else anchor
            for alias in node.names:
                yield base, alias.name, node.lineno


def _target(imported: str, name: str | None) -> str | None:
    """The ``bearingrl`` module an import names: ``from p import m`` names the module ``p.m``
    when that is one, else ``p``; ``import p.q`` names ``p.q``. The implicit import of parent
    packages is not counted (it would make every package's ``__init__`` a cycle)."""
    if name is not None and f"{imported}.{name}" in MODULES:
        return f"{imported}.{name}"
    return imported if imported in MODULES else None


def _graph() -> dict[str, set[str]]:
    graph = {}
    for module in MODULES:
        targets = {_target(imported, name) for imported, name, _ in _imports(module)}
        graph[module] = {t for t in targets if t is not None and t != module}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (``[a, b, ..., a]``) per strongly connected component of more than one module."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(v: str) -> None:  # Tarjan's algorithm (the package is small: recursion is fine)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for component in components:  # a shortest way back to the component's first module
        start = min(component)
        paths, seen = [[start]], {start}
        while paths:
            path = paths.pop(0)
            nxt = sorted(graph[path[-1]] & component)
            if start in nxt:
                cycles.append([*path, start])
                break
            for w in nxt:
                if w not in seen:
                    seen.add(w)
                    paths.append([*path, w])
    return cycles


def test_the_cycle_finder_finds_a_cycle_through_imports():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"d"}}
    assert _cycles(graph) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_inside_the_package():
    cycles = _cycles(_graph())
    assert not cycles, "import cycles (imports inside functions included):\n" + "\n".join(
        " -> ".join(cycle) for cycle in cycles
    )


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_module_imports_another_modules_private_name():
    """``from bearingrl.x import _name`` is refused; a private *module* (``bearingrl._compat``,
    ``from bearingrl import _compat``) with public names is fine."""
    found = []
    for module in MODULES:
        for imported, name, line in _imports(module):
            if not imported.startswith("bearingrl") or name is None or not _is_private(name):
                continue
            if f"{imported}.{name}" not in MODULES:  # a private name, not a private module
                found.append(f"{MODULES[module].relative_to(PACKAGE_DIR.parent)}:{line}: from {imported} import {name}")
    assert not found, "private names imported from other modules:\n" + "\n".join(found)


def test_the_package_finder_sees_the_kernels_and_a_private_module():
    assert {"bearingrl.kernels.step", "bearingrl.kernels.planner", "bearingrl.sim.types", "bearingrl._compat"} <= set(
        MODULES
    )
    assert _target("bearingrl.sim", "belief") == "bearingrl.sim.belief"
    assert _target("bearingrl.sim", "make_simulator") == "bearingrl.sim"
    assert _target("torch", None) is None


def test_importing_the_simulator_policies_and_env_or_running_the_default_backend_does_not_import_numba():
    code = (
        "import sys\n"
        "import bearingrl.sim, bearingrl.policies, bearingrl.envs\n"
        "assert 'numba' not in sys.modules, 'numba imported'\n"
        "import bearingrl.kernels\n"
        "assert 'numba' not in sys.modules, 'numba imported by the bare bearingrl.kernels package'\n"
        "from bearingrl import EnvConfig, RadiolocationEnv\n"
        "env = RadiolocationEnv(EnvConfig(n_particles=32), batch_size=[2])\n"
        "env.rollout(2)\n"
        "assert 'numba' not in sys.modules, 'numba imported by the default backend'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_every_package_module_and_name_the_scripts_import_exists():
    """experiments/, examples/ and tools/ are not imported by the suite: a module the package moved
    must not leave them naming it (``from bearingrl.x import y`` needs both ``x`` and ``y``)."""
    import ast
    import importlib
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    missing = []
    for script in sorted(p for d in ("experiments", "examples", "tools") for p in (root / d).glob("*.py")):
        for node in ast.walk(ast.parse(script.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("bearingrl"):
                try:
                    module = importlib.import_module(node.module)
                except ImportError:
                    missing.append(f"{script.name}: {node.module}")
                    continue
                missing += [f"{script.name}: {node.module}.{a.name}" for a in node.names if not hasattr(module, a.name)
                            and importlib.util.find_spec(f"{node.module}.{a.name}") is None]  # fmt: skip
    assert missing == []
