"""Planar geometry: the ``perp`` operator, rotations and the rigid transport of eq. (8).

Conventions (``docs/architecture.md``): ``a^perp = [-a_y, a_x]`` (rotation by +90 deg), so
the planar cross product is ``r x f = (r^perp)^T f`` and the velocity of a body point P is
``v_P = v_C + omega (p_P - p_C)^perp``. ``R(theta)`` rotates counter-clockwise by
``theta``: body-frame vectors become world-frame vectors as ``R(theta) a``. Angles in rad,
lengths in m. :func:`rot` is the rotation every module outside the compiled kernels uses;
the numba kernels (``sim/sensors.py``, ``sim/mujoco_backend.py``, ``sim/engine.py``'s log,
``estimation/``, ``robot/``) write the same two lines inline on scalars, and get the cosine
and sine of an angle a small increment away from one they hold from :func:`rotated`
(angle addition, no libm call). An angle that moves slowly from step to step (the load's
attitude, a sinusoid's phase) keeps an anchor (:func:`anchored_cos_sin`): the cosine and
sine of an angle it passed, from which the next ones follow by :func:`rotated`.
:func:`world_points` and :func:`centroid_offsets` are compiled loops over many poses at
once (a run's logged contact points, and their offsets from the centroid).
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit, njit_inline

__all__ = [
    "ROT_TAYLOR_MAX",
    "anchored_cos_sin",
    "centroid_offsets",
    "gamma",
    "new_anchors",
    "perp",
    "rot",
    "rotated",
    "world_points",
]

#: below this angle increment (rad) ``rotated`` uses its Taylor series (truncation error
#: under 3e-21, far below the round-off of the cos/sin themselves)
ROT_TAYLOR_MAX = 1e-2


def perp(a: np.ndarray) -> np.ndarray:
    """Return ``a^perp = [-a_y, a_x]`` for one vector ``(2,)`` or a stack ``(..., 2)``."""
    a = np.asarray(a, dtype=np.float64)
    out = np.empty_like(a)
    out[..., 0] = -a[..., 1]
    out[..., 1] = a[..., 0]
    return out


def rot(theta: float | np.ndarray, a: np.ndarray) -> np.ndarray:
    """Rotate planar vector(s) ``a`` (..., 2) by ``theta`` (rad), counter-clockwise.

    ``theta`` may be an array; it broadcasts against ``a[..., 0]`` (e.g. ``theta[:, None]``
    with ``a[None]`` rotates one outline ``(V, 2)`` by every angle: ``(K, V, 2)``).
    """
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty(np.broadcast_shapes(np.shape(c) + (2,), a.shape))
    out[..., 0] = c * a[..., 0] - s * a[..., 1]
    out[..., 1] = s * a[..., 0] + c * a[..., 1]
    return out


def gamma(p1_then: np.ndarray, p2_then: np.ndarray, p1_now: np.ndarray) -> np.ndarray:
    """Rigid transport, eq. (8) as corrected in docs/paper-notes.md, "Correction 3".

    ``p1`` and ``p2`` are vectors between body points (e.g. ``z_ij`` and ``z_C``), world
    frame, m. Writing ``p2 = alpha p1 + beta p1^perp`` at time ``t'`` with
    ``alpha = p2.p1/|p1|^2`` and ``beta = p2.p1^perp/|p1|^2``, the rotation that maps
    ``p1(t')`` to ``p1(t'')`` maps ``p2`` to ``alpha p1(t'') + beta p1(t'')^perp``.
    """
    p1_then = np.asarray(p1_then, dtype=np.float64)
    p2_then = np.asarray(p2_then, dtype=np.float64)
    p1_now = np.asarray(p1_now, dtype=np.float64)
    nrm2 = float(p1_then @ p1_then)
    if not nrm2 > 0.0:
        raise ValueError("gamma: the reference vector p1(t') must be non-zero")
    alpha = float(p2_then @ p1_then) / nrm2
    beta = float(p2_then @ perp(p1_then)) / nrm2
    return alpha * p1_now + beta * perp(p1_now)


@njit_inline
def rotated(c: float, s: float, d: float, angle: float) -> tuple:
    """``(cos(angle), sin(angle))`` for ``angle = a + d`` from ``c, s = cos(a), sin(a)``.

    For a small increment (``|d| < ROT_TAYLOR_MAX`` rad) by angle addition, with the
    cosine and sine of ``d`` from their Taylor series (no libm call); the result equals
    the direct one to round-off. Otherwise (or for a NaN) the direct ``cos``/``sin``.
    """
    if abs(d) < ROT_TAYLOR_MAX:
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
        return c * cd - s * sd, s * cd + c * sd
    return np.cos(angle), np.sin(angle)


def new_anchors(count: int) -> np.ndarray:
    """A fresh cache of ``count`` anchors for :func:`anchored_cos_sin`: ``(3 count,)``
    float64 of NaN (no anchor yet)."""
    return np.full(3 * int(count), np.nan)


@njit_inline
def anchored_cos_sin(anchors: np.ndarray, i: int, angle: float) -> tuple:
    """``(cos(angle), sin(angle))`` using the anchor ``anchors[i : i + 3]`` =
    ``(angle_a, cos(angle_a), sin(angle_a))`` (a cache of :func:`new_anchors`, or three
    floats of a robot's own record, NaN when empty).

    While ``angle`` is within ``ROT_TAYLOR_MAX`` rad of the anchor they follow from its
    cosine and sine by :func:`rotated` (no libm call); otherwise (also for a NaN anchor or
    angle) they are computed directly and ``angle`` becomes the anchor. The result equals
    the direct one to round-off; it depends only on the sequence of angles asked for, so a
    run's values do not depend on how it is chunked. For an angle that advances by less
    than ``ROT_TAYLOR_MAX`` per call (the load's attitude, a sinusoid's phase at the
    control rate) most calls make no libm call.
    """
    d = angle - anchors[i]
    if abs(d) < ROT_TAYLOR_MAX:
        return rotated(anchors[i + 1], anchors[i + 2], d, angle)
    c = np.cos(angle)
    s = np.sin(angle)
    anchors[i] = angle
    anchors[i + 1] = c
    anchors[i + 2] = s
    return c, s


@njit
def world_points(
    p: np.ndarray, c: np.ndarray, s: np.ndarray, body: np.ndarray, out: np.ndarray
) -> None:
    """World-frame positions of the body-frame points ``body`` (m, 2) of a rigid body at
    the poses ``p`` (K, >= 2: positions in its first two columns, m) with attitude cosines
    and sines ``c, s`` (K,): ``out[j, i] = p[j, 0:2] + R(theta_j) body[i]`` (K, m, 2), m.
    The same operations, in the same order, as numpy's broadcasting of that expression;
    the compiler may fuse a product and a sum into one rounding (``coopmanip._jit``), so
    the two agree to round-off."""
    for j in range(p.shape[0]):
        px = p[j, 0]
        py = p[j, 1]
        cj = c[j]
        sj = s[j]
        for i in range(body.shape[0]):
            out[j, i, 0] = px + cj * body[i, 0] - sj * body[i, 1]
            out[j, i, 1] = py + sj * body[i, 0] + cj * body[i, 1]


@njit
def centroid_offsets(points: np.ndarray, p_C: np.ndarray, z_i: np.ndarray, z_C: np.ndarray) -> None:
    """For world-frame points ``points`` (K, m, 2) and the centre of mass ``p_C`` (K, 2), m:
    each point's offset from their centroid ``p_G``, ``z_i = points - p_G`` (K, m, 2), and
    ``z_C = p_G - p_C`` (K, 2). ``p_G`` is summed in the points' order and divided by m,
    as numpy's ``points.mean(axis=1)`` does."""
    m = points.shape[1]
    for j in range(points.shape[0]):
        for a in range(2):
            g = points[j, 0, a]
            for i in range(1, m):
                g += points[j, i, a]
            g /= m
            for i in range(m):
                z_i[j, i, a] = points[j, i, a] - g
            z_C[j, a] = g - p_C[j, a]
