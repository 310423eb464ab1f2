"""Trained policies as files: export a checkpoint's policy, load one for evaluation.

``load_policy(path)`` reads a training checkpoint (a ``ckpt_*.pt`` file or a run directory)
or a file written by ``export_policy`` (format ``POLICY_FORMAT``: the policy's weights, the
training config and the frame count) and rebuilds the deterministic policy with the
observation transforms it was trained with. ``pretrained_path(name)`` finds the policies
shipped in ``bearingrl/data/policies/`` (policy spec ``pretrained:<name>``). Files are read
with ``weights_only=True``; the replay buffer is never read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from bearingrl.config import EnvConfig
from bearingrl.files import atomic_torch_save
from bearingrl.training.checkpoint import CHECKPOINT_DIR, FORMAT_VERSION, load_checkpoint

POLICY_FORMAT = "bearingrl-policy-1"  # an exported policy (``export_policy``)
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "data" / "policies"


@dataclass
class LoadedPolicy:
    """A trained policy, ready for ``bearingrl evaluate`` / ``compare``.

    ``policy`` writes ``"action"`` (deterministic: it holds no exploration module);
    ``make_transform()`` gives the observation transforms to put over a base
    ``RadiolocationEnv(env_config)`` before the policy reads it (an empty ``Compose`` when the
    policy reads the raw observation), followed by the ``SafetyShield`` of a run trained with
    ``task.shield`` on (its threshold, distance and mode; a mask-mode policy reads the mask it
    writes); ``needs_state`` says whether the base env must then emit the state keys.
    """

    policy: Any
    env_config: EnvConfig
    name: str
    config: Any  # the TrainConfig it was trained with
    frames: int

    @property
    def needs_state(self) -> bool:
        """Whether ``make_transform()`` holds a shield (the base env needs ``emit_state=True``)."""
        return bool(self.config.task.is_radiolocation and self.config.task.shield.enabled)

    def make_transform(self):
        from bearingrl.training.factory import observation_transform
        from bearingrl.training.shielding import make_shield

        features = observation_transform(self.env_config, self.config.task.features)
        shield = make_shield(self.env_config, self.config.task.shield) if self.needs_state else None
        if shield is None:
            return features
        from torchrl.envs import Compose

        return Compose(features, shield)


def build_policy(cfg, device: str = "cpu"):
    """A fresh (untrained) policy for ``cfg``, built from the specs of a one-env radiolocation
    env with the config's observation transforms (or a one-env gymnasium env)."""
    from torchrl.envs import TransformedEnv

    from bearingrl.training.factory import make_algorithm, make_env, observation_transform

    if cfg.task.is_radiolocation:
        from bearingrl.envs.radiolocation import RadiolocationEnv

        env = TransformedEnv(
            RadiolocationEnv(cfg.env, batch_size=[1], seed=0), observation_transform(cfg.env, cfg.task.features)
        )
    else:
        env = make_env(cfg, seed=0, num_envs=1)
    algo = make_algorithm(cfg, env)
    env.close()
    return algo.policy.to(device)


_POLICY_KEYS = ("config", "policy", "name", "frames")


def _read_policy_data(path: str | Path) -> dict[str, Any]:
    """``{"config", "policy", "name", "frames"}`` of an exported policy or a training checkpoint;
    ``ValueError`` for a file that is neither (not a torch file, another format, keys missing)."""
    file = Path(path)
    if file.is_file():
        try:
            data = torch.load(file, map_location="cpu", weights_only=True)
        except Exception as err:  # not a torch file, truncated, or pickled objects beyond tensors
            raise ValueError(f"{file} is not a bearingrl policy or checkpoint ({type(err).__name__})") from None
        if not isinstance(data, dict) or data.get("format") not in (POLICY_FORMAT, FORMAT_VERSION):
            raise ValueError(
                f"{file} is not a bearingrl policy or checkpoint (format {POLICY_FORMAT!r} or {FORMAT_VERSION})"
            )
        if data["format"] == POLICY_FORMAT:
            _require_keys(file, data, _POLICY_KEYS)
            return data
    data = load_checkpoint(path)
    _require_keys(Path(data["path"]), data, ("config", "policy", "counters"))
    try:
        frames = int(data["counters"]["frames"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{data['path']} is not a complete bearingrl checkpoint (no frame count)") from None
    return {
        "config": data["config"],
        "policy": data["policy"],
        "name": data.get("run_name", Path(data["path"]).stem),
        "frames": frames,
    }


def _require_keys(file: Path, data: dict, keys: tuple[str, ...]) -> None:
    missing = [k for k in keys if k not in data]
    if missing:
        raise ValueError(f"{file} is not a complete bearingrl policy or checkpoint (missing {missing})")


def is_training_file(path: str | Path) -> bool:
    """Whether ``path`` is a training checkpoint or its replay buffer (``<run>/checkpoints/ckpt_*.pt``)."""
    path = Path(path)
    return path.parent.name == CHECKPOINT_DIR and path.name.startswith("ckpt_") and path.suffix == ".pt"


def check_export_target(checkpoint: str | Path, out: str | Path, force: bool = False) -> Path:
    """``out`` as ``export_policy`` may write it; ``ValueError`` if it is a training checkpoint
    (or its buffer), the file being read, a folder, or (without ``force``) any existing file."""
    out = Path(out)
    source = Path(checkpoint)
    if out.is_dir():
        raise ValueError(f"{out} is a folder; give the policy file's path (e.g. {out / 'policy.pt'})")
    if is_training_file(out) or (source.is_file() and out.exists() and out.resolve() == source.resolve()):
        raise ValueError(f"refusing to overwrite the training checkpoint {out}; write the policy elsewhere")
    if out.exists() and not force:
        raise ValueError(f"{out} exists; pass --force (force=True) to replace it")
    return out


def export_policy(checkpoint: str | Path, out: str | Path, force: bool = False) -> Path:
    """Write the policy of a training checkpoint (or of a run directory's latest) to ``out``:
    its weights, the resolved training config and the frame count, without the optimisers,
    target networks, replay buffer, RNG and env state a checkpoint carries for resuming (about
    a tenth of the size). ``load_policy`` and ``bearingrl compare`` read it like a checkpoint.
    Never overwrites a training checkpoint, nor any existing file unless ``force``
    (``check_export_target``). Written atomically; loadable with ``weights_only=True``."""
    out = check_export_target(checkpoint, out, force)
    data = _read_policy_data(checkpoint)
    payload = {"format": POLICY_FORMAT, **{k: data[k] for k in _POLICY_KEYS}}
    atomic_torch_save(payload, out)
    return out


def pretrained_names() -> list[str]:
    """The names of the shipped policies (``bearingrl/data/policies/<name>.pt``), sorted."""
    return sorted(p.stem for p in PRETRAINED_DIR.glob("*.pt")) if PRETRAINED_DIR.is_dir() else []


def pretrained_path(name: str) -> Path:
    """The shipped policy ``name`` (``bearingrl/data/policies/<name>.pt``); ``ValueError``
    listing the available names otherwise."""
    path = PRETRAINED_DIR / f"{name}.pt"
    if not path.is_file():
        raise ValueError(f"no pretrained policy {name!r}; available: {pretrained_names()}")
    return path


def load_policy(path: str | Path, device: str = "cpu") -> LoadedPolicy:
    """Load a learned policy: a training checkpoint (a ``ckpt_*.pt`` file or a run
    directory) or a policy written by ``export_policy``."""
    from bearingrl.training.config import config_from_saved

    data = _read_policy_data(path)
    cfg = config_from_saved(data["config"])
    policy = build_policy(cfg, device)
    policy.load_state_dict(data["policy"])
    policy.eval()
    name = f"{cfg.algorithm}:{data['name']}"
    return LoadedPolicy(policy=policy, env_config=cfg.env, name=name, config=cfg, frames=int(data["frames"]))


__all__ = [
    "POLICY_FORMAT",
    "check_export_target",
    "is_training_file",
    "PRETRAINED_DIR",
    "LoadedPolicy",
    "build_policy",
    "export_policy",
    "load_policy",
    "pretrained_names",
    "pretrained_path",
]
