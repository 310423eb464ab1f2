"""The numba cache of the kernels is dropped when any kernel module changes (numba itself only
checks the file that defines a cached function)."""

from __future__ import annotations

import pytest

pytest.importorskip("numba")

from bearingrl.kernels.fastmath import drop_stale_cache  # noqa: E402


def test_an_edited_kernel_module_drops_every_cached_kernel(tmp_path):
    (tmp_path / "filter.py").write_text("x = 1\n")
    (tmp_path / "step.py").write_text("y = 2\n")
    assert drop_stale_cache(tmp_path)  # no stamp yet
    cache = tmp_path / "__pycache__"
    compiled = [cache / "step.kernel-1.py311.nbi", cache / "step.kernel-1.py311.1.nbc"]
    for f in compiled:
        f.write_bytes(b"cached")
    assert not drop_stale_cache(tmp_path) and all(f.exists() for f in compiled)  # unchanged sources
    (tmp_path / "filter.py").write_text("x = 3\n")  # a callee's module, not the kernel's
    assert drop_stale_cache(tmp_path) and not any(f.exists() for f in compiled)
    assert not drop_stale_cache(tmp_path)
