"""The one place that imports torchrl names that churn between versions, and the only place
that reads torchrl's (or tensordict's) private attributes.

Pinned to torchrl 0.15. When upgrading, fix the imports and the small accessors here and
nowhere else; ``tests/test_compat.py`` fails loudly where one of them no longer holds.
"""

from __future__ import annotations

from tensordict import TensorDict, TensorDictBase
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


def collector_carrier(collector) -> TensorDictBase:
    """The TensorDict a torchrl ``Collector`` feeds its policy at the next step (the current
    observations and step counts of every env; torchrl 0.15 keeps it private as ``_carrier``).
    A checkpoint saves it so that a resumed run continues the very same episodes."""
    carrier = getattr(collector, "_carrier", None)
    if not isinstance(carrier, TensorDictBase):
        raise RuntimeError(
            f"{type(collector).__name__} has no next-step TensorDict '_carrier' (torchrl changed?): "
            "update bearingrl._compat.collector_carrier"
        )
    return carrier


def replay_writer_state(buffer) -> dict:
    """The state of a replay buffer's writer (its cursor and write count; torchrl 0.15 keeps the
    writer private as ``_writer``)."""
    return _replay_writer(buffer).state_dict()


def load_replay_writer_state(buffer, state: dict) -> None:
    """Put back what ``replay_writer_state`` returned."""
    _replay_writer(buffer).load_state_dict(state)


def _replay_writer(buffer):
    writer = getattr(buffer, "_writer", None)
    if writer is None or not hasattr(writer, "state_dict"):
        raise RuntimeError(
            f"{type(buffer).__name__} has no writer '_writer' (torchrl changed?): update bearingrl._compat"
        )
    return writer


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
    "collector_carrier",
    "has_prioritized_replay",
    "load_replay_writer_state",
    "new_tensordict",
    "replay_writer_state",
]
