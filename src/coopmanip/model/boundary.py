"""Points on a load outline and containment: :func:`point_at` (arc-length fraction),
:func:`boundary_points` (evenly spaced), :func:`segment_distance`, :func:`contains`.
Shape frame, m. A disk uses its true circle (``params["radius"]``), a polygon its edges.
Re-exported by :mod:`coopmanip.model.shapes`."""

from __future__ import annotations

import numbers
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmanip.model.shape_checks import ShapeError, edge_lengths, is_real

if TYPE_CHECKING:
    from coopmanip.model.shapes import Shape

__all__ = ["BOUNDARY_TOL", "boundary_points", "contains", "point_at", "segment_distance"]

#: Distance (m) within which a point counts as on the boundary in :func:`contains`.
BOUNDARY_TOL: float = 1e-9


def point_at(shape: Shape, s: ArrayLike) -> NDArray[np.float64]:
    """Point(s) on the boundary at arc-length fraction ``s``.

    Parameters
    ----------
    shape : Shape
        The outline.
    s : array_like of float
        Arc-length fraction(s) measured counter-clockwise from vertex 0 (0 is vertex 0, 0.5 is
        half the perimeter further on); taken modulo 1. For a disk, along the true circle
        (``s`` maps to the angle ``2 pi s`` from the +x axis).

    Returns
    -------
    ndarray, shape ``np.shape(s) + (2,)``
        Boundary point(s) (m), shape frame.
    """
    s_arr = np.asarray(s, dtype=np.float64)
    if not np.all(np.isfinite(s_arr)):
        raise ShapeError(f"s: arc-length fractions must be finite, got {s!r}")
    frac = np.mod(s_arr, 1.0)
    if shape.kind == "disk":
        r = shape.params["radius"]
        ang = 2.0 * np.pi * frac
        return r * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    v = shape.outline
    lengths = edge_lengths(v)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    t = frac * cum[-1]
    k = np.clip(np.searchsorted(cum, t, side="right") - 1, 0, len(v) - 1)
    # zero-length edges cannot occur (consecutive repeats are removed), but stay safe
    u = np.clip((t - cum[k]) / np.where(lengths[k] > 0.0, lengths[k], 1.0), 0.0, 1.0)
    a = v[k]
    b = v[(k + 1) % len(v)]
    return a + u[..., None] * (b - a)


def boundary_points(
    shape: Shape, n: int, start: float = 0.0, jitter: None = None
) -> NDArray[np.float64]:
    """``n`` points equally spaced by arc length along the boundary.

    Parameters
    ----------
    shape : Shape
        The outline (for a disk, the true circle).
    n : int
        Number of points, >= 1.
    start : float, optional
        Arc-length fraction in [0, 1) of the first point, from vertex 0, counter-clockwise.
    jitter : None
        Reserved; must be ``None``.

    Returns
    -------
    ndarray, shape (n, 2)
        Point ``k`` is at arc-length fraction ``start + k / n`` (m, shape frame), CCW order.
    """
    if jitter is not None:
        raise ShapeError(f"jitter: not supported yet, must be None, got {jitter!r}")
    if not isinstance(n, numbers.Integral) or isinstance(n, bool | np.bool_) or n < 1:
        raise ShapeError(f"n: must be an integer >= 1, got {n!r}")
    if not is_real(start) or not (0.0 <= float(start) < 1.0):
        raise ShapeError(f"start: must be a number in [0, 1), got {start!r}")
    s = float(start) + np.arange(int(n)) / int(n)
    return point_at(shape, s)


def segment_distance(p: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance (m) from each point of ``p`` (N, 2) to the closed polygon ``v`` (V, 2)."""
    a = v[None, :, :]
    e = (np.roll(v, -1, axis=0) - v)[None, :, :]
    w = p[:, None, :] - a
    ee = np.sum(e * e, axis=-1)
    u = np.clip(np.sum(w * e, axis=-1) / np.where(ee > 0.0, ee, 1.0), 0.0, 1.0)
    d = w - u[..., None] * e
    return np.sqrt(np.min(np.sum(d * d, axis=-1), axis=1))


def contains(shape: Shape, points: ArrayLike) -> NDArray[np.bool_]:
    """Whether points lie inside or on the boundary of the shape.

    Parameters
    ----------
    shape : Shape
        The outline (for a disk, the true circle, not the inscribed polygon).
    points : array_like, shape (..., 2)
        Points (m), shape frame.

    Returns
    -------
    ndarray of bool, shape ``points.shape[:-1]``
        True inside, or within :data:`BOUNDARY_TOL` (1e-9 m) of the boundary.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 2:
        raise ShapeError(f"points: must have shape (..., 2), got {p.shape}")
    lead = p.shape[:-1]
    q = p.reshape(-1, 2)
    if shape.kind == "disk":
        r = shape.params["radius"]
        inside = np.hypot(q[:, 0], q[:, 1]) <= r + BOUNDARY_TOL
        return inside.reshape(lead)
    v = shape.outline
    # crossing number (even-odd) with half-open edges in y
    a = v[None, :, :]
    b = np.roll(v, -1, axis=0)[None, :, :]
    x, y = q[:, None, 0], q[:, None, 1]
    ay, by = a[..., 1], b[..., 1]
    straddle = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[..., 0] + (y - ay) * (b[..., 0] - a[..., 0]) / (by - ay)
    crossings = np.sum(straddle & (x < x_cross), axis=1)
    inside = (crossings % 2) == 1
    if q.shape[0]:
        inside |= segment_distance(q, v) <= BOUNDARY_TOL
    return inside.reshape(lead)
