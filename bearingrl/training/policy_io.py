"""Trained policies as files: export a checkpoint's policy, load one for evaluation.

``load_policy(path)`` reads a training checkpoint (a ``ckpt_*.pt`` file or a run directory)
or a file written by ``export_policy`` (format ``POLICY_FORMAT``: the policy's weights, the
training config and the frame count) and rebuilds the deterministic policy with the
observation transforms it was trained with. ``pretrained_path(name)`` finds the policies
shipped in ``bearingrl/data/policies/`` (policy spec ``pretrained:<name>``). Files are read
with ``weights_only=True``; the replay buffer is never read.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from bearingrl.config import EnvConfig
from bearingrl.files import atomic_torch_save
from bearingrl.training.checkpoint import (
    CHECKPOINT_DIR,
    FORMAT_VERSION,
    list_checkpoints,
    load_checkpoint,
    resolve_checkpoint,
    run_dir_of,
)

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
        return bool(self.config.task.shield.enabled)  # a config check keeps the shield to radiolocation

    def make_transform(self, backend: str | None = None):
        """The transforms (see the class docstring); ``backend`` (an ``EnvConfig.backend``) is
        the world's the shield computes in, default the training world's: a ``"fused"`` world
        gets the shield's numba kernel (``kernels.shield``)."""
        from torchrl.envs import Compose

        from bearingrl.envs.make import assemble_transforms
        from bearingrl.envs.shield import make_shield

        # the shield reads no randomized field: its world is one config whatever the training mix
        world = self.env_config if backend is None else replace(self.env_config, backend=backend, randomize=None)
        shield = make_shield(world, self.config.task.shield) if self.needs_state else None
        return Compose(*assemble_transforms(self.env_config, features=self.config.task.features, shield=shield))


def build_policy(cfg, device: str = "cpu"):
    """A fresh (untrained) policy for ``cfg``, built from the specs of a one-env radiolocation
    env with the config's observation transforms (or a one-env gymnasium env)."""
    from bearingrl.training.factory import make_algorithm
    from bearingrl.training.tasks import task_of

    env = task_of(cfg).spec_env(cfg)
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


def last_checkpoints(checkpoint: str | Path, count: int) -> list[Path]:
    """The ``count`` latest checkpoints of a run, oldest first, ending at ``checkpoint`` (a
    ``ckpt_*.pt`` file: it and the ones before it; a run directory: its latest). ``ValueError``
    when the run keeps fewer (``checkpoint.keep`` sets how many a run keeps)."""
    last = resolve_checkpoint(checkpoint)
    found = [p.resolve() for p in list_checkpoints(run_dir_of(last))]  # oldest first
    if last.resolve() not in found:
        raise ValueError(f"{last} is not one of its run's checkpoints ({run_dir_of(last)}/checkpoints/ckpt_*.pt)")
    upto = found[: found.index(last.resolve()) + 1]
    if len(upto) < count:
        raise ValueError(
            f"average={count} needs {count} checkpoints; {run_dir_of(last)} has {len(upto)} up to {last.name}"
        )
    return upto[-count:]


def _what_it_trains(config: dict[str, Any]) -> dict[str, Any]:
    """A saved config less where its run lives (``run_dir``): a run resumed by another spelling of
    its folder (``--resume`` names it absolutely) or moved is the same run."""
    return {k: v for k, v in config.items() if k != "run_dir"}


def average_policy_data(paths: list[str | Path]) -> dict[str, Any]:
    """The policy whose every floating-point weight is the mean of the policies in ``paths``
    (checkpoints of one run: the same config and network shapes; ``ValueError`` otherwise),
    named ``<run>_avg<K>``, with the latest one's config and frame count. Averaging the last
    few checkpoints of a run (weight averaging) smooths the checkpoint-to-checkpoint noise of
    a final policy (docs/results.md)."""
    datas = [_read_policy_data(p) for p in paths]
    last = datas[-1]
    for path, data in zip(paths, datas, strict=True):
        same = _what_it_trains(data["config"]) == _what_it_trains(last["config"])
        same = same and data["policy"].keys() == last["policy"].keys()
        same = same and all(data["policy"][k].shape == v.shape for k, v in last["policy"].items())
        if not same:
            raise ValueError(f"{path} is not a checkpoint of the same run as {paths[-1]} (config or shapes differ)")
    policy = {
        k: torch.stack([d["policy"][k].double() for d in datas]).mean(0).to(v.dtype) if v.is_floating_point() else v
        for k, v in last["policy"].items()
    }
    return {
        "config": last["config"],
        "policy": policy,
        "name": f"{last['name']}_avg{len(datas)}",
        "frames": last["frames"],
        "averaged_frames": [int(d["frames"]) for d in datas],
    }


def with_shield(config: dict[str, Any], shield: dict[str, Any]) -> dict[str, Any]:
    """A policy's saved training ``config`` with its evaluation shield changed: ``shield`` maps
    ``ShieldConfig`` fields (``threshold``, ``distance_m``; ``evaluation.spec_modifiers.shield_params``
    reads them from ``threshold=X,d=Y``) to new values; the shield is switched on, its mode kept
    (the mask mode's network reads the mask, so the mode is part of the policy). ``ValueError``
    or ``TypeError`` naming the field on an unknown field or a value out of range."""
    from bearingrl.config import renamed_fields
    from bearingrl.envs.shield import ShieldConfig

    task = dict(config.get("task") or {})
    current = {**renamed_fields(ShieldConfig, task.get("shield") or {}), **shield, "enabled": True}
    ShieldConfig(**current)  # the fields and their ranges, before anything is written
    task["shield"] = current
    return {**config, "task": task}


def write_policy_file(
    out: str | Path, config: dict[str, Any], weights: dict[str, Any], name: str, frames: int, **extra: Any
) -> Path:
    """Write an exported policy (format ``POLICY_FORMAT``) atomically: the saved training
    ``config`` (``config_to_dict``), the policy's ``weights``, its ``name``, the ``frames`` it
    learned from, and any ``extra`` entries (e.g. ``averaged_frames``); ``load_policy`` reads it."""
    payload = {"format": POLICY_FORMAT, "config": config, "policy": weights, "name": name, "frames": int(frames)}
    return atomic_torch_save({**payload, **extra}, out)


def export_policy(
    checkpoint: str | Path,
    out: str | Path,
    force: bool = False,
    average: int = 1,
    shield: dict[str, Any] | None = None,
) -> Path:
    """Write the policy of a training checkpoint (or of a run directory's latest) to ``out``:
    its weights, the resolved training config and the frame count, without the optimisers,
    target networks, replay buffer, RNG and env state a checkpoint carries for resuming (about
    a tenth of the size). ``load_policy`` and ``bearingrl compare`` read it like a checkpoint.
    ``average=K > 1`` writes the mean of the weights of the run's last ``K`` checkpoints up to
    that one instead (``average_policy_data``). Never overwrites a training checkpoint, nor any
    existing file unless ``force`` (``check_export_target``). Written atomically; loadable
    with ``weights_only=True``. ``shield`` (``{"threshold": ..., "d": ...}``) changes the shield
    the policy is evaluated with (``with_shield``); the weights are unchanged."""
    if isinstance(average, bool) or not isinstance(average, int) or average < 1:
        raise ValueError(f"average must be an integer >= 1, got {average!r}")
    out = check_export_target(checkpoint, out, force)
    if average == 1:
        data = {k: v for k, v in _read_policy_data(checkpoint).items() if k in _POLICY_KEYS}
    else:
        data = average_policy_data(last_checkpoints(checkpoint, average))
    config = with_shield(data.pop("config"), shield) if shield else data.pop("config")
    return write_policy_file(out, config, data.pop("policy"), data.pop("name"), data.pop("frames"), **data)


def export_loadable_policy(checkpoint: str | Path, out: str | Path, **options: Any) -> LoadedPolicy:
    """``export_policy`` and then ``load_policy`` of the written file, so that it counts as
    exported only once its policy rebuilds; otherwise the file is removed and ``ValueError``
    says why. ``options`` go to ``export_policy`` (``force``, ``average``, ``shield``)."""
    path = export_policy(checkpoint, out, **options)
    try:
        return load_policy(path)
    except Exception as err:
        Path(path).unlink(missing_ok=True)
        raise ValueError(f"its policy cannot be rebuilt ({type(err).__name__}: {err})") from None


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
    "average_policy_data",
    "build_policy",
    "export_loadable_policy",
    "export_policy",
    "write_policy_file",
    "last_checkpoints",
    "load_policy",
    "pretrained_names",
    "pretrained_path",
]
