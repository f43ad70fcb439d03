"""skinrender.checks: the one wording of number errors; NaN and infinities refused everywhere."""

import pytest

from skinrender import checks as C
from skinrender.errors import SkinrenderError


def test_positive_int():
    assert C.positive_int("--frames", "3") == 3 and C.positive_int("--frames", 3.0) == 3
    for bad in (0, -1, 2.5, "abc", None, float("nan"), float("inf"), "1e400"):
        with pytest.raises(SkinrenderError, match="--frames must be a whole number >= 1"):
            C.positive_int("--frames", bad)


def test_positive_and_finite_float():
    assert C.positive_float("--fps", "29.97") == 29.97
    assert C.finite_float("--x", -2) == -2.0
    for bad in (0, -1, "abc", None, float("nan"), float("inf")):
        with pytest.raises(SkinrenderError, match="--fps"):
            C.positive_float("--fps", bad)
    for bad in (float("nan"), float("-inf"), "nan"):
        with pytest.raises(SkinrenderError, match="finite"):
            C.finite_float("--x", bad)


def test_bounded_float_names_the_range_and_the_reason():
    assert C.bounded_float("--so2", 0.5, 0, 1) == 0.5
    with pytest.raises(SkinrenderError, match=r"\[0, 1\].*a fraction"):
        C.bounded_float("--so2", 2, 0, 1, why="a fraction")
    with pytest.raises(SkinrenderError):
        C.bounded_float("--so2", float("nan"), 0, 1)
