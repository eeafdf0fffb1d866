"""``model.geometry.anchored_cos_sin``: cosines of a slowly moving angle from an anchor.

The engine's sensors, its physics and the reference evaluator take the cosine and sine of
an angle that moves little from step to step (the load's attitude, a sinusoid's phase)
from an anchor they keep; the values must equal the direct ones to round-off, the anchor
must move only when the angle has left it, and a run must not depend on how it is chunked.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from builders import preset_spec
from coopmanip.model.geometry import ROT_TAYLOR_MAX, anchored_cos_sin, new_anchors
from coopmanip.sim.engine import simulate


def _close(c: float, s: float, angle: float) -> bool:
    tol = 4e-16 * (1.0 + abs(angle))
    return abs(c - math.cos(angle)) <= tol and abs(s - math.sin(angle)) <= tol


@given(
    a0=st.floats(-50.0, 50.0, allow_nan=False),
    rate=st.floats(-2e-3, 2e-3, allow_nan=False),
    jitter=st.floats(0.0, 1e-4),
)
def test_a_drifting_angle_matches_the_direct_cos_sin_and_rarely_moves_the_anchor(
    a0: float, rate: float, jitter: float
) -> None:
    rng = np.random.default_rng(0)
    anchors = new_anchors(2)
    angles = a0 + rate * np.arange(3000) + jitter * rng.standard_normal(3000)
    moved = 0
    for a in angles:
        before = anchors[3]
        c, s = anchored_cos_sin(anchors, 3, float(a))
        assert _close(c, s, float(a))
        moved += not before == anchors[3]
    assert np.isnan(anchors[:3]).all()  # only the anchor asked for is used
    # the anchor moves about once per ROT_TAYLOR_MAX of travel (and jitter), not per call
    travel = abs(rate) * 3000 + 6 * jitter * 3000
    assert moved <= 1 + travel / (0.5 * ROT_TAYLOR_MAX)


def test_a_fresh_cache_or_a_jump_gives_the_direct_values_and_a_new_anchor() -> None:
    anchors = new_anchors(1)
    assert anchored_cos_sin(anchors, 0, 0.3) == (math.cos(0.3), math.sin(0.3))
    assert tuple(anchors) == (0.3, math.cos(0.3), math.sin(0.3))
    # within reach: from the anchor (it stays)
    c, s = anchored_cos_sin(anchors, 0, 0.3 + 0.5 * ROT_TAYLOR_MAX)
    assert _close(c, s, 0.3 + 0.5 * ROT_TAYLOR_MAX) and anchors[0] == 0.3
    # out of reach: the direct values, and the angle is the new anchor
    b = 0.3 + 1.5 * ROT_TAYLOR_MAX
    assert anchored_cos_sin(anchors, 0, b) == (math.cos(b), math.sin(b))
    assert anchors[0] == b


def test_a_nan_angle_gives_nan_and_the_next_angle_its_direct_values() -> None:
    anchors = new_anchors(1)
    anchored_cos_sin(anchors, 0, 1.0)
    c, s = anchored_cos_sin(anchors, 0, float("nan"))
    assert math.isnan(c) and math.isnan(s)
    assert anchored_cos_sin(anchors, 0, 1.001) == (math.cos(1.001), math.sin(1.001))


def test_a_run_is_the_same_however_it_is_chunked() -> None:
    # the anchors live in the run's arrays from chunk to chunk: chunks of 100 steps give
    # the same run, bit for bit, as the default ones (the estimator, noise and the robust
    # law on; the reference a sinusoid, the load turning)
    spec = preset_spec("paper-n4", ["duration=2", "log.every=5"])
    ref, done = simulate(spec)
    fine, done_fine = simulate(spec, chunk_seconds=1e-6)
    assert done and done_fine
    assert np.ptp(ref["theta"]) > 1e-3 and np.ptp(ref["omega_ref"]) > 1e-3
    for key in ref:
        np.testing.assert_array_equal(fine[key], ref[key], err_msg=key)
