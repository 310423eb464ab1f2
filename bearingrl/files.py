"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Every writer here writes to a temporary file in the destination's folder (so the final
``os.replace`` is a rename within one file system), flushes it to disk (``fsync``) and then
renames it over the destination. A write that fails part-way leaves the previous file as it
was and no temporary file behind. The temporary name is hidden (``.<stem>.tmp-<pid><suffix>``)
and keeps the suffix, so writers that pick the format from the extension (matplotlib,
Pillow) work unchanged.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any


def temporary_path(path: str | Path) -> Path:
    """The temporary sibling of ``path`` that ``atomic_write`` writes first."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some platforms cannot open a folder; the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Call ``write(temporary_path)`` to produce the file, then move it to ``path`` atomically.

    Creates the parent folders. If ``write`` raises, ``path`` is untouched, the temporary file
    is removed and the error propagates. Returns ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(path)
    try:
        write(tmp)
        _fsync_file(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _fsync_folder(path.parent)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` to ``path`` atomically."""
    import torch

    return atomic_write(path, lambda tmp: torch.save(obj, tmp))


__all__ = ["atomic_torch_save", "atomic_write", "atomic_write_bytes", "atomic_write_text", "temporary_path"]
