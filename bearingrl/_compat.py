"""The one place that imports torchrl names that churn between versions.

Pinned to torchrl 0.15. When upgrading, fix the imports here and nowhere else.
"""

from __future__ import annotations

from torchrl.data import Binary, Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase


def has_prioritized_replay() -> bool:
    """Whether torchrl's compiled extension (needed by prioritized replay) loads."""
    try:
        import torchrl._torchrl  # noqa: F401
    except ImportError:
        return False
    return True


__all__ = ["Binary", "Bounded", "Categorical", "Composite", "EnvBase", "OneHot", "Unbounded", "has_prioritized_replay"]
