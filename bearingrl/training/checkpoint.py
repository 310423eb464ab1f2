"""Checkpoints: the run layout, atomic saves and exact resume.

A checkpoint is ``<run>/checkpoints/ckpt_<frames>.pt`` (a plain ``torch.save`` of tensors
and containers, loadable with ``weights_only=True``) holding the resolved config, the policy,
the algorithm state (parameters and targets through the loss, optimisers, exploration,
counters), the trainer counters, the global torch RNG, the collector's state and, for the
radiolocation env, the simulator state, the env generator and the collector's current
step data, so a resumed run continues the very same episodes. The replay buffer goes to a
sibling ``ckpt_<frames>.buffer.pt`` (written first, so a checkpoint file implies a complete
buffer file), which ``bearingrl.training.policy_io.load_policy`` never reads.

Every file is written atomically (``bearingrl.files``), so a run killed mid-save leaves the
previous checkpoint intact.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import torch

from bearingrl.files import atomic_torch_save

FORMAT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"
_NAME = re.compile(r"^ckpt_(\d+)\.pt$")


# --------------------------------------------------------------------------- files


def checkpoint_path(run_dir: Path, frames: int) -> Path:
    return Path(run_dir) / CHECKPOINT_DIR / f"ckpt_{frames:010d}.pt"


def buffer_path(checkpoint: Path) -> Path:
    return checkpoint.with_name(checkpoint.name.replace(".pt", ".buffer.pt"))


def list_checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoints, oldest first."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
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
        raise FileNotFoundError(f"no checkpoints under {path} (expected {path}/{CHECKPOINT_DIR}/ckpt_*.pt)")
    raise FileNotFoundError(f"checkpoint {path} does not exist")


def run_dir_of(checkpoint: Path) -> Path:
    """``<run>/checkpoints/ckpt_*.pt`` -> ``<run>``."""
    checkpoint = Path(checkpoint).resolve()
    return checkpoint.parent.parent if checkpoint.parent.name == CHECKPOINT_DIR else checkpoint.parent


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint (tensors and containers only: ``weights_only=True``)."""
    path = resolve_checkpoint(path)
    data = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(data, dict) or data.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path} is not a bearingrl checkpoint (format {FORMAT_VERSION})")
    data["path"] = str(path)
    return data


def prune_checkpoints(run_dir: Path, keep: int) -> None:
    for old in list_checkpoints(run_dir)[:-keep]:
        buffer_path(old).unlink(missing_ok=True)
        old.unlink(missing_ok=True)


# --------------------------------------------------------------------------- replay buffer


def _is_prioritized(buffer) -> bool:
    from torchrl.data import PrioritizedSampler

    return isinstance(buffer.sampler, PrioritizedSampler)


def save_buffer(buffer, path: Path) -> None:
    """Uniform buffers: only the filled part of the storage and the writer's cursor (a full
    ``state_dict`` would include every preallocated, empty slot). Prioritized: ``state_dict``."""
    if _is_prioritized(buffer):
        atomic_torch_save({"kind": "state_dict", "state": buffer.state_dict()}, path)
        return
    n = len(buffer)
    data = buffer.storage.get(torch.arange(n)).exclude("index").to_dict() if n else None
    # torchrl 0.15 keeps the writer (cursor, write count) private
    atomic_torch_save({"kind": "filled", "size": n, "data": data, "writer": buffer._writer.state_dict()}, path)


def load_buffer(buffer, path: Path) -> None:
    """Refill an empty buffer from ``save_buffer``'s file."""
    from tensordict import TensorDict

    # A prioritized buffer's state holds torchrl's segment-tree objects, which only a full
    # unpickle restores: load buffer files you wrote yourself.
    prioritized = _is_prioritized(buffer)
    saved = torch.load(path, map_location="cpu", weights_only=not prioritized)
    if saved["kind"] == "state_dict":
        buffer.load_state_dict(saved["state"])
        return
    if saved["data"] is not None:
        buffer.extend(TensorDict(saved["data"], batch_size=[saved["size"]]))
    buffer._writer.load_state_dict(saved["writer"])


# --------------------------------------------------------------------------- global RNGs


def capture_rng() -> dict[str, Any]:
    """torch's, numpy's (prioritized replay samples with it) and Python's global RNG states."""
    import random

    import numpy as np

    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "python": random.getstate(),
    }


def restore_rng(state: dict[str, Any]) -> None:
    import random

    import numpy as np

    torch.set_rng_state(state["torch"])
    if "numpy" in state:
        n = state["numpy"]
        np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    if "python" in state:
        version, internal, gauss = state["python"]
        random.setstate((version, tuple(internal), gauss))


# --------------------------------------------------------------------------- env runtime state


def _radiolocation_base(env):
    from bearingrl.envs.radiolocation import RadiolocationEnv

    base = getattr(env, "base_env", env)
    return base if isinstance(base, RadiolocationEnv) else None


def capture_env_runtime(env, collector) -> dict[str, Any] | None:
    """The simulator state, episode step counts, env generator and the collector's current
    step data; ``None`` for envs whose state cannot be read back (gymnasium)."""
    base = _radiolocation_base(env)
    carrier = getattr(collector, "_carrier", None)  # torchrl 0.15: the data of the next step
    if base is None or carrier is None or base._state is None:  # not reset yet: nothing to keep
        return None
    return {**base.get_runtime_state(), "carrier": carrier.exclude("collector").to_dict()}


def restore_env_runtime(env, collector, state: dict[str, Any] | None) -> bool:
    """Put back what ``capture_env_runtime`` saved; returns False (episodes restart) if it can't."""
    from tensordict import TensorDict

    base = _radiolocation_base(env)
    if state is None or base is None or getattr(collector, "_carrier", None) is None:
        return False
    base.set_runtime_state(state)
    carrier = TensorDict(state["carrier"], batch_size=collector._carrier.batch_size, device=collector._carrier.device)
    collector._carrier.update(carrier)
    return True


__all__ = [
    "capture_env_runtime",
    "checkpoint_path",
    "list_checkpoints",
    "load_checkpoint",
    "resolve_checkpoint",
    "restore_env_runtime",
    "run_dir_of",
]
