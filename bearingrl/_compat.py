"""The one place that imports torchrl names that churn between versions.

Pinned to torchrl 0.15. When upgrading, fix the imports here and nowhere else.
"""

from __future__ import annotations

from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase


def new_tensordict(source: dict, batch_size, device) -> TensorDict:
    """A TensorDict of ``source`` (nested dicts become nested TensorDicts) *without* the
    constructor's checks of every value's batch dims and device (tensordict's ``_new_unsafe``;
    some 40 us per env step at B = 1). Only for values built to fit ``batch_size`` and
    ``device``; falls back to the checked constructor where ``_new_unsafe`` is gone."""
    unsafe = getattr(TensorDict, "_new_unsafe", None)
    if unsafe is None:  # pragma: no cover - tensordict 0.15 has it
        return TensorDict(source, batch_size=batch_size, device=device)
    nested = {
        key: unsafe(value, batch_size=batch_size, device=device) if isinstance(value, dict) else value
        for key, value in source.items()
    }
    return unsafe(nested, batch_size=batch_size, device=device)


def has_prioritized_replay() -> bool:
    """Whether torchrl's compiled extension (needed by prioritized replay) loads."""
    try:
        import torchrl._torchrl  # noqa: F401
    except ImportError:
        return False
    return True


__all__ = [
    "Binary",
    "Bounded",
    "Categorical",
    "Composite",
    "EnvBase",
    "OneHot",
    "Unbounded",
    "has_prioritized_replay",
    "new_tensordict",
]
