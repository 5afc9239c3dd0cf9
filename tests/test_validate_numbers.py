"""The boundary checks of vimocap._validate for numbers and flags: what they accept is exactly
the stated interval (open or closed at each end), against a plain comparison."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vimocap._validate import check_bool, check_number


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10), st.floats(0, 10), st.booleans(),
       st.booleans())
def test_check_number_accepts_exactly_its_interval(v, low, width, low_open, high_open):
    high = low + width
    inside = np.isfinite(v) and (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if inside:
        assert check_number(v, "x", low, high, low_open=low_open, high_open=high_open) == v
    else:
        with pytest.raises(ValueError, match=r"^x: expected a finite number in [\[(]"):
            check_number(v, "x", low, high, low_open=low_open, high_open=high_open)


def test_check_number_edges():
    assert check_number(0.0, "w", 0.0) == 0.0
    with pytest.raises(ValueError, match=r"w: expected a finite number > 0, got 0\.0"):
        check_number(0.0, "w", 0.0, low_open=True)
    for bad in (True, "1", None, [1.0]):
        with pytest.raises(ValueError, match="w: expected a finite number"):
            check_number(bad, "w")
    assert check_number(None, "w", optional=True) is None
    assert check_number(np.float32(0.5), "w", 0.0, 1.0) == 0.5


def test_check_bool_takes_only_booleans():
    assert check_bool(True, "f") is True and check_bool(np.bool_(False), "f") is False
    for bad in (0, 1, "yes", None, 1.0):
        with pytest.raises(ValueError, match="f: expected True or False"):
            check_bool(bad, "f")
