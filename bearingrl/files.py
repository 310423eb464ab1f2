"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Every writer here writes to a temporary file in the destination's folder (so the final
``os.replace`` is a rename within one file system), flushes it to disk (``fsync``) and then
renames it over the destination. A write that fails part-way leaves the previous file as it
was and no temporary file behind. The temporary name is hidden (``.<stem>.tmp-<pid><suffix>``)
and keeps the suffix, so writers that pick the format from the extension (matplotlib,
Pillow) work unchanged.
"""

from __future__ import annotations

import errno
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
    except OSError as err:
        if err.errno == errno.ENOSPC:
            raise no_space(path) from None
        if err.errno in (errno.EFBIG, getattr(errno, "EDQUOT", -1)):
            raise OSError(err.errno, f"cannot write {path}: {os.strerror(err.errno)} (a file-size limit or "
                          "disk quota); the previous file is intact") from None  # fmt: skip
        raise
    except RuntimeError as err:  # torch's zip writer on a full disk: "unexpected pos N vs M"
        if "unexpected pos" in str(err):
            raise no_space(path) from None
        raise
    finally:
        tmp.unlink(missing_ok=True)
    _fsync_folder(path.parent)
    return path


def sha256_file(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (hex), read in 1 MiB blocks."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def physical_memory_bytes() -> int | None:
    """This machine's physical memory in bytes, or None where the OS does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def no_space(path: Path) -> OSError:
    """The ``OSError(ENOSPC)`` for a write of ``path`` that ran out of disk, saying how much is free."""
    import shutil

    try:
        free = f"{shutil.disk_usage(path.parent).free / 2**20:.1f} MiB free"
    except OSError:
        free = "free space unknown"
    return OSError(errno.ENOSPC, f"no space left on the device to write {path} ({free}); the previous file is intact")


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


__all__ = [
    "atomic_torch_save",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_new_run_folder",
    "temporary_path",
]


class FolderBusyError(OSError):
    """Another process is writing into the folder (it holds the folder's lock)."""


class UnsafeLockError(FolderBusyError):
    """The folder's lock file is not a plain file of its own (a symlink, a folder, a device):
    taking it would write through to something else, so the folder is refused."""


def check_new_run_folder(run_dir: Path, what: str) -> None:
    """A new run (``what``: "a distillation") writes into an absent or empty folder only: a
    folder with anything else in it (another tool's ``policy.pt``) is refused, never overwritten."""
    if run_dir.is_symlink() or (run_dir.exists() and not run_dir.is_dir()):
        raise ValueError(f"{run_dir} is not a folder {what} can write into; choose another name")
    if run_dir.is_dir():
        foreign = sorted(p.name for p in run_dir.iterdir() if p.name != FolderLock.NAME)
        if foreign:
            raise ValueError(
                f"{run_dir} already holds files {what} did not write ({', '.join(foreign[:5])}); "
                "nothing there is changed: choose another name"
            )


class FolderLock:
    """One writer per folder: an exclusive, non-blocking ``flock`` on ``folder/.lock``.

    The lock file is opened without following a symlink (``O_NOFOLLOW``) and must be a plain
    file; anything else raises ``UnsafeLockError`` (a ``FolderBusyError``) before a byte is
    written, so a crafted folder cannot make a run truncate a file elsewhere.

    ``acquire()`` takes it or raises ``FolderBusyError`` naming the folder and the holder's pid;
    ``release()`` (or the end of the process, even by kill -9: the operating system drops the
    lock with the file descriptor, so no stale lock is ever left) gives it back. The lock file
    itself stays (it holds the last holder's pid).
    """

    NAME = ".lock"

    def __init__(self, folder: str | Path, what: str = "folder"):
        self.folder = Path(folder)
        self.what = what
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        import fcntl

        if self._fd is not None:
            return self
        path = self.folder / self.NAME
        try:
            fd = os.open(
                path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0), 0o644
            )
        except OSError as err:
            if err.errno in (errno.ELOOP, errno.EISDIR, errno.ENXIO) or path.is_symlink():
                raise UnsafeLockError(
                    f"{self.what} {self.folder}: its {self.NAME} is not a plain file (a symlink or a folder); "
                    "refusing to write through it: remove it if this folder is yours"
                ) from None
            raise
        import stat

        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise UnsafeLockError(
                f"{self.what} {self.folder}: its {self.NAME} is not a plain file; refusing to write through it"
            )
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise FolderBusyError(
                f"{self.what} {self.folder} is in use by another process (pid {holder}); "
                "wait for it to finish or stop it, then run this again"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
