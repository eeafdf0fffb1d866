"""``estimation.common.min_flood``: one round of the probes' min-flooding (Steps 1 and 4)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.estimation import layout as E
from coopmanip.estimation.common import min_flood
from coopmanip.robot import layout as L

values = st.floats(-1e3, 1e3, allow_nan=False) | st.just(np.nan)


@settings(deadline=None, max_examples=50)
@given(
    own=st.floats(-1e3, 1e3, allow_nan=False),
    rows=st.lists(st.tuples(st.booleans(), values), min_size=0, max_size=E.DMAX),
)
def test_takes_the_smallest_valid_value_and_ignores_nan(own, rows) -> None:
    state = np.zeros(L.NSTATE)
    state[E.S_PROBE] = own
    inbox = np.zeros((E.DMAX, E.MSG_WIDTH_EST))
    inbox[:, E.MSG_PROBE] = -1e9  # rows past n_in hold a smaller value that must not count
    for i, (valid, v) in enumerate(rows):
        inbox[i, L.MSG_VALID] = 1.0 if valid else 0.0
        inbox[i, E.MSG_PROBE] = v
    min_flood(state, E.S_PROBE, inbox, len(rows), E.MSG_PROBE)
    seen = [v for valid, v in rows if valid and not np.isnan(v)]
    assert state[E.S_PROBE] == min([own, *seen])
