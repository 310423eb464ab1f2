"""Child processes that end with the command that started them.

A command that runs work in other processes (``bearingrl recipe``'s training seeds, ``compare
--workers``'s evaluation workers) must not leave them running when it is stopped: each holds a
core and up to a gigabyte for hours. Two pieces do that:

- ``terminate_raises()``: while it is active, SIGTERM in the main process raises ``Terminated``
  (a ``SystemExit`` with status 143) instead of ending the process at once, so the ``finally``
  blocks that stop the children run (the same as for Ctrl-C's ``KeyboardInterrupt``);
- ``die_with_parent()``: called in a child, asks Linux to send it SIGTERM when its parent dies,
  however the parent died (``kill -9`` included). Elsewhere it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
from collections.abc import Iterator

PR_SET_PDEATHSIG = 1  # linux/prctl.h


class Terminated(SystemExit):
    """SIGTERM, raised in the main process by ``terminate_raises`` (exit status 143)."""

    def __init__(self) -> None:
        super().__init__(128 + signal.SIGTERM)


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


@contextlib.contextmanager
def terminate_raises() -> Iterator[None]:
    """SIGTERM raises ``Terminated`` inside the block (main thread only; elsewhere a no-op)."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: signals cannot be handled here
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def die_with_parent() -> None:
    """In a child process: SIGTERM when the parent ends (Linux ``prctl``); a no-op elsewhere.
    A parent already gone by the time this runs ends the child at once."""
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent or parent == 1:  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


__all__ = ["Terminated", "die_with_parent", "terminate_raises"]
