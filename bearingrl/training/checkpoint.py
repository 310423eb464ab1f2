"""Checkpoints: the run layout, the replay buffer's file and the env snapshot for exact resume.

A checkpoint is ``<run>/checkpoints/ckpt_<frames>.pt`` (a plain ``torch.save`` of tensors
and containers, loadable with ``weights_only=True``) holding the resolved config, the policy,
the algorithm state (parameters and targets through the loss, optimisers, exploration,
counters), the trainer counters, the global RNGs (``bearingrl.training.rng``), the collector's
state and, for the radiolocation env, the simulator state, the env generator and the
collector's current step data, so a resumed run continues the very same episodes. The replay
buffer goes to a sibling ``ckpt_<frames>.buffer.pt`` (written first, so a checkpoint file
implies a complete buffer file), which ``bearingrl.training.policy_io.load_policy`` never reads.

Every file is written atomically (``bearingrl.files``), so a run killed mid-save leaves the
previous checkpoint intact; the checkpoint records its buffer file's size and SHA-256, and
``load_checkpoint`` of a run directory skips (with a warning) checkpoints that do not read
back whole, resuming from the newest intact one.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

import torch

from bearingrl._compat import collector_carrier, load_replay_writer_state, replay_writer_state
from bearingrl.files import atomic_torch_save, sha256_file

FORMAT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"
_NAME = re.compile(r"^ckpt_(\d+)\.pt$")


# --------------------------------------------------------------------------- files


def checkpoint_path(run_dir: Path, frames: int) -> Path:
    """``<run>/checkpoints/ckpt_<frames, 10 digits>.pt``."""
    return Path(run_dir) / CHECKPOINT_DIR / f"ckpt_{frames:010d}.pt"


def buffer_path(checkpoint: Path) -> Path:
    """The replay-buffer file beside a checkpoint: ``ckpt_<frames>.buffer.pt``."""
    return checkpoint.with_name(checkpoint.name.replace(".pt", ".buffer.pt"))


def checkpoint_frames(path: Path) -> int | None:
    """The frame count in a checkpoint's name (``ckpt_<frames>.pt``), or None for another file."""
    m = _NAME.match(Path(path).name)
    return None if m is None else int(m.group(1))


def list_checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoints, oldest first."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    found = [(frames, p) for p in folder.iterdir() if (frames := checkpoint_frames(p)) is not None]
    return [p for _, p in sorted(found)]


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or a run directory (its latest checkpoint)."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        found = list_checkpoints(path) or list_checkpoints(path.parent)
        if found:
            return found[-1]
        hint = ""
        if (path / "config.yaml").is_file():  # a run that stopped before its first checkpoint
            hint = f"; it stopped before its first checkpoint: start it again under its name (name={path.name})"
        raise FileNotFoundError(f"no checkpoints under {path} (expected {path}/{CHECKPOINT_DIR}/ckpt_*.pt){hint}")
    raise FileNotFoundError(f"checkpoint {path} does not exist")


def run_dir_of(checkpoint: Path) -> Path:
    """``<run>/checkpoints/ckpt_*.pt`` -> ``<run>``."""
    checkpoint = Path(checkpoint).resolve()
    return checkpoint.parent.parent if checkpoint.parent.name == CHECKPOINT_DIR else checkpoint.parent


_REQUIRED = ("algorithm", "config", "policy", "algorithm_state", "counters", "rng", "collector")


def read_checkpoint_file(path: Path) -> dict[str, Any]:
    """Read and verify one checkpoint file: it loads (``weights_only=True``; a truncated or
    foreign file does not), has this format and every part a resume needs, and its buffer
    file, if it has one, exists with the size and SHA-256 recorded in the checkpoint. ``ValueError``
    saying what is wrong otherwise."""
    path = Path(path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # empty, truncated, text, or not a torch file at all
        first = (str(err).splitlines() or [""])[0][:120]
        raise ValueError(f"{path} cannot be read ({type(err).__name__}: {first})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path} is not a bearingrl checkpoint (format {FORMAT_VERSION})")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ValueError(f"{path} is incomplete (missing {missing})")
    if data.get("buffer_file"):
        buffer = path.with_name(data["buffer_file"])
        if not buffer.is_file():
            raise ValueError(f"{path}: its replay-buffer file {buffer.name} is missing")
        expected = data.get("buffer_bytes")
        size = buffer.stat().st_size
        if expected is not None and size != expected:
            raise ValueError(f"{path}: its replay-buffer file {buffer.name} has {size} bytes, not {expected}")
        digest = data.get("buffer_sha256")
        if digest is not None and sha256_file(buffer) != digest:
            raise ValueError(f"{path}: its replay-buffer file {buffer.name} does not match its recorded SHA-256")
    data["path"] = str(path)
    return data


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint (tensors and containers only: ``weights_only=True``), verified by
    ``read_checkpoint_file``. A checkpoint file is read as given. For a run directory, the
    newest intact checkpoint: a corrupt newer one is skipped with a warning naming it, and
    ``ValueError`` lists every checkpoint and what is wrong with it when none is intact."""
    path = Path(path)
    if path.is_file():
        return read_checkpoint_file(path)
    resolve_checkpoint(path)  # FileNotFoundError for a missing path or a folder without checkpoints
    found = list_checkpoints(path) or list_checkpoints(path.parent)
    problems = []
    for candidate in reversed(found):
        try:
            data = read_checkpoint_file(candidate)
        except ValueError as err:
            problems.append(str(err))
            continue
        for problem in problems:
            warnings.warn(f"skipping a corrupt checkpoint: {problem}; using {candidate.name}", stacklevel=2)
        return data
    raise ValueError(f"no intact checkpoint under {path}: " + "; ".join(problems))


def remove_stale_temporaries(run_dir: Path) -> list[Path]:
    """Remove the temporary files of saves that were interrupted (``.<name>.tmp-<pid>...`` under
    ``<run>/checkpoints``, left by a process that was killed mid-write); returns them."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    stale = [p for p in folder.iterdir() if p.name.startswith(".") and ".tmp-" in p.name and p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def prune_checkpoints(run_dir: Path, keep: int) -> None:
    """Delete all but the ``keep`` newest checkpoints (and their buffer files)."""
    for old in list_checkpoints(run_dir)[:-keep]:
        buffer_path(old).unlink(missing_ok=True)
        old.unlink(missing_ok=True)


# --------------------------------------------------------------------------- replay buffer


def _is_prioritized(buffer) -> bool:
    from torchrl.data import PrioritizedSampler

    return isinstance(buffer.sampler, PrioritizedSampler)


def _sampler_state(buffer, n: int) -> dict[str, Any]:
    """A prioritized sampler's state as plain tensors: the leaves of its sum and min trees for
    the ``n`` filled slots, its running maximum priority and its exponents. (Its own
    ``state_dict`` holds torchrl's compiled segment-tree objects, which only a full unpickle
    restores; these leaves restore the same trees with ``weights_only=True``.)"""
    sampler = buffer.sampler
    index = torch.arange(n)
    value, where = sampler._max_priority
    return {
        "sum_tree": sampler._sum_tree[index] if n else torch.zeros(0),
        "min_tree": sampler._min_tree[index] if n else torch.zeros(0),
        "max_priority": None if value is None else torch.as_tensor(value),
        "max_priority_index": None if where is None else torch.as_tensor(where),
        "alpha": float(sampler._alpha),
        "beta": float(sampler._beta),
        "eps": float(sampler._eps),
    }


def _load_sampler_state(buffer, state: dict[str, Any], n: int) -> None:
    sampler = buffer.sampler
    if n:
        index = torch.arange(n)
        sampler._sum_tree[index] = state["sum_tree"]
        sampler._min_tree[index] = state["min_tree"]
    sampler._max_priority = (state["max_priority"], state["max_priority_index"])
    sampler._alpha, sampler._beta, sampler._eps = state["alpha"], state["beta"], state["eps"]


def save_buffer(buffer, path: Path) -> None:
    """The filled part of the storage and the writer's cursor (a full ``state_dict`` would
    include every preallocated, empty slot), and for a prioritized buffer its sampler's
    priorities as tensors: tensors and containers only, so ``load_buffer`` reads the file with
    ``weights_only=True`` and a file that is not what it claims cannot run code."""
    n = len(buffer)
    data = buffer.storage.get(torch.arange(n)).exclude("index").to_dict() if n else None
    saved = {"kind": "filled", "size": n, "data": data, "writer": replay_writer_state(buffer)}
    if _is_prioritized(buffer):
        saved["sampler"] = _sampler_state(buffer, n)
    atomic_torch_save(saved, path)


def load_buffer(buffer, path: Path) -> None:
    """Refill an empty buffer from ``save_buffer``'s file (read with ``weights_only=True``:
    nothing in it can choose code to run)."""
    from tensordict import TensorDict

    saved = torch.load(path, map_location="cpu", weights_only=True)
    if saved.get("kind") != "filled":
        raise ValueError(f"{path}: not a replay buffer file of this version (kind {saved.get('kind')!r})")
    if saved["data"] is not None:
        buffer.extend(TensorDict(saved["data"], batch_size=[saved["size"]]))
    if _is_prioritized(buffer):
        if "sampler" not in saved:
            raise ValueError(f"{path}: a prioritized buffer's file without its priorities")
        _load_sampler_state(buffer, saved["sampler"], saved["size"])
    load_replay_writer_state(buffer, saved["writer"])


# --------------------------------------------------------------------------- env snapshot


def _radiolocation_base(env):
    from bearingrl.envs.radiolocation import RadiolocationEnv

    base = getattr(env, "base_env", env)
    return base if isinstance(base, RadiolocationEnv) else None


def capture_env_snapshot(env, collector) -> dict[str, Any] | None:
    """The env's resume snapshot (simulator state, episode step counts, env generator) and the
    collector's next-step data; ``None`` for envs whose state cannot be read back (gymnasium)
    or that were never reset."""
    base = _radiolocation_base(env)
    if base is None or not base.is_reset:
        return None
    return {**base.get_resume_snapshot(), "carrier": collector_carrier(collector).exclude("collector").to_dict()}


def restore_env_snapshot(env, collector, snapshot: dict[str, Any] | None) -> bool:
    """Put back what ``capture_env_snapshot`` saved; returns False (episodes restart) if it can't."""
    from tensordict import TensorDict

    base = _radiolocation_base(env)
    if snapshot is None or base is None:
        return False
    base.restore_resume_snapshot(snapshot)
    carrier = collector_carrier(collector)
    carrier.update(TensorDict(snapshot["carrier"], batch_size=carrier.batch_size, device=carrier.device))
    return True


__all__ = [
    "buffer_path",
    "capture_env_snapshot",
    "checkpoint_path",
    "list_checkpoints",
    "load_checkpoint",
    "resolve_checkpoint",
    "load_buffer",
    "prune_checkpoints",
    "read_checkpoint_file",
    "remove_stale_temporaries",
    "restore_env_snapshot",
    "run_dir_of",
    "save_buffer",
]
