"""Finished chunks of an evaluation on disk, so that a killed evaluation resumes.

An evaluation set with ``chunk_policy_seeds: true`` (suite v2) runs each chunk of episodes
with a policy built afresh from the chunk's seed, so a chunk's per-step records depend only on
the policy, the world, the chunk's seed and its size. ``ChunkCache`` stores them, one ``.npz``
per chunk (written atomically: a kill leaves the chunk whole or absent), under a name that
holds a hash of all four; a rerun of the same command loads every finished chunk and runs
only the others, so it gives the same per-episode numbers, and so the same tables, as an
uninterrupted run. A chunk of another policy version (a retrained checkpoint file, other
planner parameters, another package version) has another hash and is recomputed.

The files hold numeric arrays only (``numpy.load(allow_pickle=False)``): nothing read back
can run code. A damaged file (empty, truncated, not a zip, or an array header that claims more
data than the file holds) counts as not finished and is recomputed: it is never trusted for its
size, so a crafted header cannot make the reader allocate what it claims.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from bearingrl.config import EnvConfig, to_dict
from bearingrl.files import atomic_write_bytes, sha256_file
from bearingrl.stats.metrics import StepRecords

CHUNK_FORMAT = 1
FRAME_FIELDS = ("particles", "seeker", "target")


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes, or of a folder's ``*.pt`` files, names and hashes (a run folder)."""
    path = Path(path)
    if path.is_file():
        return sha256_file(path)
    files = sorted(p for p in path.rglob("*.pt") if p.is_file())
    listing = "\n".join(f"{p.relative_to(path)} {sha256_file(p)}" for p in files)
    return hashlib.sha256(listing.encode()).hexdigest()


def npz_is_whole(path: str | Path) -> bool:
    """Whether ``path`` is an uncompressed ``.npz`` whose every array header declares exactly the
    bytes its member holds (what ``numpy.savez`` writes); reads headers only, never the data."""
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if not info.filename.endswith(".npy") or info.compress_type != zipfile.ZIP_STORED:
                    return False
                with archive.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    if version == (1, 0):
                        shape, _, dtype = np.lib.format.read_array_header_1_0(member)
                    elif version == (2, 0):
                        shape, _, dtype = np.lib.format.read_array_header_2_0(member)
                    else:
                        return False
                    if dtype.hasobject:
                        return False
                    declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
                    if declared != info.file_size - member.tell():
                        return False
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, RuntimeError):
        return False
    return True


# the StepRecords fields every stored chunk has: those without a default (a field added later
# has one, None, and older chunks lack it)
REQUIRED = tuple(f.name for f in dataclasses.fields(StepRecords) if f.default is dataclasses.MISSING)


class ChunkCache:
    """The finished chunks of one policy in ``folder`` (``folder/<slug>/chunk<index>-<hash>.npz``).

    ``fingerprint`` identifies the policy (``PreparedPolicy.fingerprint``); with an empty one
    nothing is cached (a module handed over in Python cannot be identified).
    """

    def __init__(self, folder: str | Path, slug: str, label: str, fingerprint: str, env_config: EnvConfig):
        from bearingrl import __version__

        self.folder = Path(folder) / slug
        self.enabled = bool(fingerprint)
        self._base = {
            "format": CHUNK_FORMAT,
            "version": __version__,
            "policy": label,
            "fingerprint": fingerprint,
            "env": to_dict(env_config),
        }

    def path(self, index: int, env_seed: int, size: int) -> Path:
        key = json.dumps({**self._base, "env_seed": env_seed, "size": size}, sort_keys=True, default=str)
        digest = hashlib.sha256(key.encode()).hexdigest()[:20]
        return self.folder / f"chunk{index:05d}-{digest}.npz"

    def load(self, index: int, env_seed: int, size: int, frames: bool) -> tuple[StepRecords, list] | None:
        """The chunk's records (and its first episode's frames when ``frames``), or ``None`` when
        it is not finished (or its file is unreadable: then it is recomputed)."""
        if not self.enabled:
            return None
        path = self.path(index, env_seed, size)
        if not path.is_file() or not npz_is_whole(path):
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                # a field a chunk stored before it existed is None (not recorded), never invented
                names = StepRecords.__dataclass_fields__
                records = StepRecords(**{name: data[name] for name in names if name in data or name in REQUIRED})
                if records.tracking_error_m.shape[0] != size:
                    return None
                if not frames:
                    return records, []
                if "frame_particles" not in data:
                    return None
                stacked = {name: data[f"frame_{name}"] for name in FRAME_FIELDS}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None
        steps = stacked["seeker"].shape[0]
        return records, [{name: stacked[name][t] for name in FRAME_FIELDS} for t in range(steps)]

    def save(self, index: int, env_seed: int, size: int, records: StepRecords, frames: list[dict[str, Any]]) -> None:
        """Store a finished chunk atomically (``frames``: the recorded first episode, or empty)."""
        if not self.enabled:
            return
        arrays = {name: getattr(records, name) for name in StepRecords.__dataclass_fields__}
        arrays = {name: value for name, value in arrays.items() if value is not None}
        if frames:
            arrays.update({f"frame_{name}": np.stack([f[name] for f in frames]) for name in FRAME_FIELDS})
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        atomic_write_bytes(self.path(index, env_seed, size), buf.getvalue())


__all__ = ["CHUNK_FORMAT", "ChunkCache", "file_digest", "npz_is_whole"]
