"""The API reference builds from the docstrings without a warning (tools/api_reference.py, pdoc):
a name a face exports that does not resolve, or a docstring pdoc cannot read, fails here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "api_reference.py"


def _tool():
    spec = importlib.util.spec_from_file_location("api_reference", TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_api_reference_builds_without_a_warning_and_documents_the_faces(tmp_path):
    tool = _tool()
    problems = tool.build(tmp_path)
    assert problems == []
    modules = tool.public_modules()
    assert "bearingrl.cli" not in modules and not any(m.startswith("bearingrl.kernels") for m in modules)
    for name in modules:  # one page per public module
        assert (tmp_path / (name.replace(".", "/") + ".html")).is_file(), name
    face = (tmp_path / "bearingrl" / "evaluation.html").read_text(encoding="utf-8")
    assert "load_eval_set" in face and "run_comparison" in face  # the lazily exported names are there
    shield = (tmp_path / "bearingrl" / "envs" / "shield.html").read_text(encoding="utf-8")
    assert "safe_projection" in shield and "ShieldConfig" in shield


def test_a_face_name_that_does_not_resolve_is_reported(tmp_path):
    import subprocess
    import sys

    # in a process of its own: pdoc keeps what it read of a module for the process's lifetime
    script = (
        "import importlib.util, sys\n"
        "import bearingrl.stats as stats\n"
        "stats.__all__ = ['no_such_name']\n"
        f"spec = importlib.util.spec_from_file_location('api_reference', {str(TOOL)!r})\n"
        "tool = importlib.util.module_from_spec(spec); spec.loader.exec_module(tool)\n"
        "tool.resolve_lazy_names = lambda modules: None\n"
        "tool.public_modules = lambda: ['bearingrl.stats', 'bearingrl.stats.metrics', 'bearingrl.stats.power']\n"
        f"print('\\n'.join(tool.build(__import__('pathlib').Path({str(tmp_path)!r}))))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "no_such_name" in done.stdout, done.stdout
