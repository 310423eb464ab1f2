"""Child processes that end with the command that started them.

A command that runs work in other processes (``bearingrl recipe``'s training seeds, ``compare
--workers``'s evaluation workers) must not leave them running when it is stopped: each holds a
core and up to a gigabyte for hours. Two pieces do that:

- ``terminate_raises()``: while it is active, SIGTERM in the main process raises ``Terminated``
  (a ``SystemExit`` with status 143) instead of ending the process at once, so the ``finally``
  blocks that stop the children run (the same as for Ctrl-C's ``KeyboardInterrupt``);
- ``die_with_parent()``: called in a child, asks Linux to send it SIGTERM when its parent dies,
  however the parent died (``kill -9`` included). Elsewhere it does nothing.

Work that runs on other machines goes through a Ray cluster; ``join_ray(ray, address)`` joins
one the same way for every command (a sweep, ``compare --address``, expert iteration).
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


__all__ = ["Terminated", "die_with_parent", "join_ray", "terminate_raises"]


def join_ray(ray, address: str, **init) -> bool:
    """Join the Ray cluster at ``address`` (``ray.init`` with ``init``'s options) unless this
    process already is in one; whether it joined here (so the caller leaves it again).
    ``ValueError`` naming ``--address`` when no cluster can be joined there, before anything runs."""
    if ray.is_initialized():
        return False
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        ray.init(address=address, **init)
    except (ConnectionError, RuntimeError, ValueError) as err:
        reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ValueError(
            f"--address {address!r}: no Ray cluster could be joined ({reason}); start one with "
            "`ray start --head` or leave out --address to run on this machine"
        ) from err
    return True
