"""The shared value checks: one message format naming the field, the allowed range and the value."""

from __future__ import annotations

import math

import pytest

from bearingrl.validation import check, check_bool, check_choice, check_int, check_positive_ints, is_int, is_number


def test_numbers_are_finite_ints_or_floats_and_never_bools():
    assert is_number(1) and is_number(-2.5)
    assert not any(is_number(x) for x in (True, False, math.nan, math.inf, "1", None))
    assert is_int(3) and not is_int(True) and not is_int(3.0)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: check(False, "A.x", "in (0, 1]", 2.0), r"^A\.x must be in \(0, 1\], got 2\.0$"),
        (lambda: check_int("A.n", 0, 1), r"^A\.n must be an integer >= 1, got 0$"),
        (lambda: check_int("A.n", True, 0), r"^A\.n must be an integer >= 0, got True$"),
        (lambda: check_int("A.n", 11, 1, 10), r"^A\.n must be an integer in \[1, 10\], got 11$"),
        (lambda: check_choice("A.mode", "x", ("a", "b")), r"^A\.mode must be one of \['a', 'b'\], got 'x'$"),
        (lambda: check_bool("A.flag", 1), r"^A\.flag must be true or false, got 1$"),
        (lambda: check_positive_ints("A.hidden", [32, 0]), r"^A\.hidden must be a list of positive integers"),
    ],
)
def test_a_failed_check_names_the_field_the_range_and_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_values_inside_the_range_pass():
    check(True, "A.x", "anything", 1)
    check_int("A.n", 10, 1, 10)
    check_choice("A.mode", "b", ("a", "b"))
    check_bool("A.flag", False)
    check_positive_ints("A.hidden", [1, 256])
