"""The compiled evaluator of a reference: :func:`eval_reference` reads the flat arrays of
:meth:`coopmanip.sim.reference.Reference.to_arrays` inside the simulation loop.

A term row is ``TERM_WIDTH`` floats, its kind code in column 0 (``KIND_*``); a
piecewise-linear term points into the shared knot table (``table_t`` s, ``table_x``
m/s and rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from coopmanip._jit import njit
from coopmanip.model.geometry import anchored_cos_sin, new_anchors

__all__ = [
    "KIND_CONSTANT",
    "KIND_PWL",
    "KIND_SINUSOID",
    "TERM_WIDTH",
    "TWO_PI",
    "eval_reference",
    "reference_anchors",
]

#: Kind code (column 0 of a term row) of a constant term.
KIND_CONSTANT = 0
#: Kind code of a sinusoid term.
KIND_SINUSOID = 1
#: Kind code of a piecewise-linear (table) term.
KIND_PWL = 2
#: Number of columns of the ``terms`` array produced by :meth:`Reference.to_arrays`.
TERM_WIDTH = 12

#: 2 pi, the one value both evaluation paths use
TWO_PI = 2.0 * math.pi


def reference_anchors(terms: np.ndarray) -> np.ndarray:
    """A fresh anchor cache for :func:`eval_reference` of ``terms``: ``(9 T,)`` NaN, one
    anchor (3 floats) per component of each term row."""
    return new_anchors(3 * max(int(np.shape(terms)[0]), 1))


# --------------------------------------------------------------------------------------
# compiled evaluator
# --------------------------------------------------------------------------------------


@njit
def _pwl_slope(table_t, table_x, start, count, seg, k):  # pragma: no cover - compiled
    """Slope of segment ``seg`` of component k; 0 outside the table."""
    if seg < 0 or seg >= count - 1:
        return 0.0
    a = start + seg
    return (table_x[a + 1, k] - table_x[a, k]) / (table_t[a + 1] - table_t[a])


@njit
def _accumulate_pwl(table_t, table_x, start, count, h, t, out):  # pragma: no cover - compiled
    """Add one piecewise-linear term (knots ``start .. start+count-1``) into ``out``."""
    lo = 0
    hi = count
    while lo < hi:  # bisect right: first knot with time > t
        mid = (lo + hi) // 2
        if t < table_t[start + mid]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1  # last knot <= t; -1 if none
    j = -1
    if i >= 0 and t - table_t[start + i] < h:
        j = i
    elif i + 1 <= count - 1 and table_t[start + i + 1] - t < h:
        j = i + 1
    if j >= 0:
        d = t - table_t[start + j]
        u = (d + h) / (2.0 * h)
        u2 = u * u
        u3 = u2 * u
        w1 = u3 - 0.5 * (u3 * u)
        w2 = 3.0 * u2 - 2.0 * u3
        for k in range(3):
            sp = _pwl_slope(table_t, table_x, start, count, j - 1, k)
            ds = _pwl_slope(table_t, table_x, start, count, j, k) - sp
            out[k] += table_x[start + j, k] + sp * d + (ds * (2.0 * h)) * w1
            out[3 + k] += sp + ds * w2
    elif i < 0:
        for k in range(3):
            out[k] += table_x[start, k]
    elif i >= count - 1:
        for k in range(3):
            out[k] += table_x[start + count - 1, k]
    else:
        a = start + i
        for k in range(3):
            s = (table_x[a + 1, k] - table_x[a, k]) / (table_t[a + 1] - table_t[a])
            out[k] += table_x[a, k] + s * (t - table_t[a])
            out[3 + k] += s


@njit
def eval_reference(terms, table_t, table_x, t, out, anchors):  # pragma: no cover - compiled
    """Evaluate a flattened reference at one time, without allocating.

    Parameters
    ----------
    terms, table_t, table_x : numpy.ndarray
        The arrays from :meth:`Reference.to_arrays`.
    t : float
        Time (s).
    out : numpy.ndarray
        float64, shape (>= 6,), written in place: ``out[0:3] = x^d(t)`` (m/s, m/s, rad/s)
        and ``out[3:6] = xdot^d(t)`` (m/s^2, m/s^2, rad/s^2).
    anchors : numpy.ndarray
        float64, shape (9 T,) (:func:`reference_anchors`), kept by the caller from call
        to call: the cosine and sine of each sinusoid component's recent phase, from
        which the next ones follow without a libm call while the phase moves less than
        ``ROT_TAYLOR_MAX`` rad (``model.geometry.anchored_cos_sin``).

    Notes
    -----
    Plain Python under ``NUMBA_DISABLE_JIT=1``. Agrees with :meth:`Reference.evaluate` to
    rounding: the same operations are done in the same order, the sinusoids' cosine and
    sine equal to round-off.
    """
    for k in range(6):
        out[k] = 0.0
    for r in range(terms.shape[0]):
        kind = int(terms[r, 0])
        if kind == KIND_CONSTANT:
            for k in range(3):
                out[k] += terms[r, 1 + k]
        elif kind == KIND_SINUSOID:
            for k in range(3):
                a = terms[r, 1 + k]
                w = TWO_PI * terms[r, 4 + k]
                arg = w * t + terms[r, 7 + k]
                c, s = anchored_cos_sin(anchors, 3 * (3 * r + k), arg)
                out[k] += a * s
                out[3 + k] += (a * w) * c
        elif kind == KIND_PWL:
            _accumulate_pwl(
                table_t, table_x, int(terms[r, 1]), int(terms[r, 2]), 0.5 * terms[r, 3], t, out
            )
