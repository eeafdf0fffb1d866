"""``model.geometry.rotated``: cos/sin of a + d by angle addition equal the direct ones."""

from __future__ import annotations

import math

import numpy as np
import pytest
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


def test_attitude_cos_sin_starts_from_the_kept_pair_only_while_it_belongs_to_s_psi():
    from coopmanip.estimation import layout as E
    from coopmanip.estimation.common import attitude_cos_sin
    from coopmanip.estimation.robot import init_state
    from coopmanip.robot import layout as L

    state = np.zeros(L.NSTATE)
    init_state(state)
    state[E.S_PSI] = 0.7
    a = 0.7 + 3e-4
    # nothing kept yet (NaN): the direct cos/sin
    assert attitude_cos_sin(state, a) == (math.cos(a), math.sin(a))
    # a kept pair of S_PSI: the result is rotated from it (marked by an offset of 1e-6)
    state[E.S_PSI_CS : E.S_PSI_CS + 3] = 0.7, math.cos(0.7) + 1e-6, math.sin(0.7)
    c, s = attitude_cos_sin(state, a)
    assert abs(c - math.cos(a)) == pytest.approx(1e-6 * math.cos(3e-4), rel=1e-6)
    assert abs(s - math.sin(a)) == pytest.approx(1e-6 * math.sin(3e-4), rel=1e-3)
    # S_PSI changed since (another writer): the kept pair is not used
    state[E.S_PSI] = 0.71
    assert attitude_cos_sin(state, a) == (math.cos(a), math.sin(a))
