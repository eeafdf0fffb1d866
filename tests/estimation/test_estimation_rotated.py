"""``model.geometry.rotated``: cos/sin of a + d by angle addition equal the direct ones."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from coopmanip.model.geometry import ROT_TAYLOR_MAX, rotated

angles = st.floats(-50.0, 50.0, allow_nan=False)
small = st.floats(-0.999 * ROT_TAYLOR_MAX, 0.999 * ROT_TAYLOR_MAX, allow_nan=False)


@given(a=angles, d=small)
def test_small_increment_matches_direct_cos_sin(a: float, d: float) -> None:
    b = a + d
    c, s = rotated(np.cos(a), np.sin(a), b - a, b)
    assert abs(c - np.cos(b)) <= 4e-16 * (1.0 + abs(b))
    assert abs(s - np.sin(b)) <= 4e-16 * (1.0 + abs(b))


@given(a=angles, d=st.floats(ROT_TAYLOR_MAX, 10.0) | st.floats(-10.0, -ROT_TAYLOR_MAX))
def test_large_increment_is_the_direct_call(a: float, d: float) -> None:
    b = a + d
    c, s = rotated(np.cos(a), np.sin(a), d, b)
    assert (c, s) == (np.cos(b), np.sin(b))


def test_nan_increment_gives_nan() -> None:
    c, s = rotated(1.0, 0.0, np.nan, np.nan)
    assert np.isnan(c) and np.isnan(s)
