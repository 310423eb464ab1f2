"""Checks for config values: one message format, ``"<Class>.<field> must be <allowed>, got <value>"``.

Every config dataclass validates itself in ``__post_init__`` with these helpers, so a bad
value fails with a ``ValueError`` naming the field and its allowed range before anything is
built. ``bool`` is never accepted as a number (YAML's ``true`` is not 1).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, NoReturn


def is_number(value: Any) -> bool:
    """A finite ``int`` or ``float`` (not ``bool``, not NaN or inf)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def is_int(value: Any) -> bool:
    """An ``int`` that is not a ``bool``."""
    return isinstance(value, int) and not isinstance(value, bool)


def fail(where: str, allowed: str, value: Any) -> NoReturn:
    """Raise ``ValueError("<where> must be <allowed>, got <value!r>")``."""
    raise ValueError(f"{where} must be {allowed}, got {value!r}")


def check(ok: bool, where: str, allowed: str, value: Any) -> None:
    """``fail(where, allowed, value)`` unless ``ok``."""
    if not ok:
        fail(where, allowed, value)


def check_int(where: str, value: Any, low: int, high: int | None = None) -> None:
    """An integer ``>= low`` (and ``<= high`` when given)."""
    if high is None:
        check(is_int(value) and value >= low, where, f"an integer >= {low}", value)
    else:
        check(is_int(value) and low <= value <= high, where, f"an integer in [{low}, {high}]", value)


def check_choice(where: str, value: Any, choices: Iterable[Any]) -> None:
    """One of ``choices`` (listed in the message)."""
    choices = list(choices)
    check(value in choices, where, f"one of {choices}", value)


def check_bool(where: str, value: Any) -> None:
    """``True`` or ``False`` (YAML ``true`` / ``false``)."""
    check(isinstance(value, bool), where, "true or false", value)


def check_positive_ints(where: str, values: Any) -> None:
    """A list of integers ``>= 1`` (layer widths, channel counts)."""
    ok = isinstance(values, list) and all(is_int(v) and v > 0 for v in values)
    check(ok, where, "a list of positive integers", values)


__all__ = ["check", "check_bool", "check_choice", "check_int", "check_positive_ints", "fail", "is_int", "is_number"]
