"""What made a run: package and library versions, the code's git commit, the machine.

``collect_provenance()`` is written next to a run's ``config.yaml`` as ``provenance.yaml`` (and
into its wandb config under ``provenance``). The git fields are filled only when the package is
imported from a git checkout; ``git_dirty`` says whether tracked files differed from that
commit (untracked files are not counted).
"""

from __future__ import annotations

import os
import platform
import socket
import subprocess
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the folder holding bearingrl/ (a checkout or site-packages)
LIBRARIES = ("torch", "torchrl", "tensordict", "numpy", "numba", "gymnasium", "wandb")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(PACKAGE_ROOT), *args], capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_state() -> dict[str, Any]:
    """``{"git_commit": sha or None, "git_dirty": bool or None}`` of the checkout the package runs from."""
    if not (PACKAGE_ROOT / ".git").exists():
        return {"git_commit": None, "git_dirty": None}
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"git_commit": commit, "git_dirty": None if status is None else bool(status)}


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def collect_provenance() -> dict[str, Any]:
    """Versions, git state and machine, as plain YAML-able values."""
    from bearingrl import __version__

    return {
        "bearingrl": __version__,
        **git_state(),
        "python": platform.python_version(),
        "libraries": {name: _version(name) for name in LIBRARIES},
        "machine": {
            "host": socket.gethostname(),
            "platform": platform.platform(),
            "cpu": cpu_model(),
            "cpu_count": os.cpu_count(),
        },
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


__all__ = ["collect_provenance", "git_state"]
