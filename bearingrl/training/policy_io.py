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
from bearingrl.training.checkpoint import load_checkpoint

POLICY_FORMAT = "bearingrl-policy-1"  # an exported policy (``export_policy``)
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "data" / "policies"


@dataclass
class LoadedPolicy:
    """A trained policy, ready for ``bearingrl evaluate`` / ``compare``.

    ``policy`` writes ``"action"`` (deterministic: it holds no exploration module);
    ``make_transform()`` gives the observation transforms to put over a base
    ``RadiolocationEnv(env_config)`` before the policy reads it (an empty ``Compose`` when the
    policy reads the raw observation).
    """

    policy: Any
    env_config: EnvConfig
    name: str
    config: Any  # the TrainConfig it was trained with
    frames: int

    def make_transform(self):
        from bearingrl.training.factory import observation_transform

        return observation_transform(self.env_config, self.config.task.features)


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


def _read_policy_data(path: str | Path) -> dict[str, Any]:
    """``{"config", "policy", "name", "frames"}`` of an exported policy or a training checkpoint."""
    file = Path(path)
    if file.is_file():
        data = torch.load(file, map_location="cpu", weights_only=True)
        if isinstance(data, dict) and data.get("format") == POLICY_FORMAT:
            return data
    data = load_checkpoint(path)
    return {
        "config": data["config"],
        "policy": data["policy"],
        "name": data.get("run_name", Path(data["path"]).stem),
        "frames": int(data["counters"]["frames"]),
    }


def export_policy(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the policy of a training checkpoint (or of a run directory's latest) to ``out``:
    its weights, the resolved training config and the frame count, without the optimisers,
    target networks, replay buffer, RNG and env state a checkpoint carries for resuming (about
    a tenth of the size). ``load_policy`` and ``bearingrl compare`` read it like a checkpoint.
    Written atomically; loadable with ``weights_only=True``."""
    data = _read_policy_data(checkpoint)
    payload = {"format": POLICY_FORMAT, **{k: data[k] for k in ("config", "policy", "name", "frames")}}
    out = Path(out)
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
    "PRETRAINED_DIR",
    "LoadedPolicy",
    "build_policy",
    "export_policy",
    "load_policy",
    "pretrained_names",
    "pretrained_path",
]
