"""Checks of shape input (positive lengths, points, simple polygons) and
:class:`ShapeError`, used by :mod:`coopmanip.model.shapes`. Lengths in m; each check
raises a :class:`ShapeError` naming the field."""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import NDArray

from coopmanip.errors import CoopmanipError

__all__ = [
    "ShapeError",
    "dotted",
    "edge_lengths",
    "first_self_intersection",
    "is_real",
    "as_point",
    "positive",
    "signed_area",
    "vertices_array",
]


class ShapeError(CoopmanipError):
    """Invalid shape or mass-property input; the message names the offending field."""


def dotted(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def positive(value: object, name: str, unit: str) -> float:
    """Return ``value`` as a float, or raise naming ``name`` if it is not finite and > 0."""
    if is_real(value):
        x = float(value)  # type: ignore[arg-type]
        if math.isfinite(x) and x > 0.0:
            return x
    raise ShapeError(f"{name}: must be a finite number > 0 {unit}, got {value!r}")


def as_point(value: object, name: str) -> NDArray[np.float64]:
    """Return ``value`` as a finite (2,) float64 array, or raise naming ``name``."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raw = None
    if raw is None or raw.shape != (2,) or raw.dtype.kind not in "iuf":
        raise ShapeError(f"{name}: must be a pair [x, y] of finite numbers (m), got {value!r}")
    p = raw.astype(np.float64)
    if not np.all(np.isfinite(p)):
        raise ShapeError(f"{name}: must be a pair [x, y] of finite numbers (m), got {value!r}")
    return p


def vertices_array(value: object, name: str) -> NDArray[np.float64]:
    """Return ``value`` as a finite (V, 2) float64 array (no geometric checks)."""
    msg = f"{name}: must be a list of at least 3 [x, y] pairs of finite numbers (m)"
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ShapeError(f"{msg}, got {value!r}") from None
    if raw.ndim != 2 or raw.shape[1] != 2 or raw.dtype.kind not in "iuf":
        raise ShapeError(f"{msg}, got {value!r}")
    v = raw.astype(np.float64)
    bad = ~np.all(np.isfinite(v), axis=1)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ShapeError(f"{name}[{i}]: must be finite numbers (m), got {raw[i].tolist()!r}")
    return v


def signed_area(v: NDArray[np.float64]) -> float:
    """Shoelace signed area (m^2), positive for counter-clockwise ``v`` (V, 2)."""
    d = v - v[0]
    x, y = d[:, 0], d[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def first_self_intersection(v: NDArray[np.float64]) -> tuple[int, int] | None:
    """Indices ``(i, j)`` of two edges that cross or touch improperly, or ``None``.

    Edge ``k`` joins vertex ``k`` to vertex ``k + 1`` (cyclically). Non-adjacent edges may not
    share any point; adjacent edges may not fold back onto each other. Orientation tests use a
    tolerance of ``1e-12 * extent^2``. O(V^2), meant for the small outlines of a load.
    """
    n = len(v)
    extent = float(np.max(np.ptp(v, axis=0)))
    eps = 1e-12 * extent * extent
    a = v
    b = np.roll(v, -1, axis=0)

    # adjacent edges k and k+1 meeting at vertex k+1: a collinear fold-back (spike)
    e0 = b - a
    e1 = np.roll(e0, -1, axis=0)
    cross = e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0]
    dot = np.sum(e0 * e1, axis=1)
    spike = (np.abs(cross) <= eps) & (dot < 0.0)
    if np.any(spike):
        k = int(np.flatnonzero(spike)[0])
        return k, (k + 1) % n

    if n < 4:
        return None

    def orient(p: NDArray, q: NDArray, r: NDArray) -> NDArray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    def on_segment(p: NDArray, q: NDArray, r: NDArray) -> NDArray:
        # r (collinear with p, q) within the bounding box of segment pq
        lo = np.minimum(p, q) - math.sqrt(eps)
        hi = np.maximum(p, q) + math.sqrt(eps)
        return np.all((r >= lo) & (r <= hi), axis=-1)

    ai, bi = a[:, None, :], b[:, None, :]
    aj, bj = a[None, :, :], b[None, :, :]
    o1 = orient(ai, bi, aj)
    o2 = orient(ai, bi, bj)
    o3 = orient(aj, bj, ai)
    o4 = orient(aj, bj, bi)
    proper = (o1 * o2 < 0.0) & (o3 * o4 < 0.0)
    z1, z2, z3, z4 = (np.abs(o) <= eps for o in (o1, o2, o3, o4))
    touch = (
        (z1 & on_segment(ai, bi, aj))
        | (z2 & on_segment(ai, bi, bj))
        | (z3 & on_segment(aj, bj, ai))
        | (z4 & on_segment(aj, bj, bi))
    )
    idx = np.arange(n)
    i_, j_ = np.meshgrid(idx, idx, indexing="ij")
    non_adjacent = (j_ > i_ + 1) & ~((i_ == 0) & (j_ == n - 1))
    hit = (proper | touch) & non_adjacent
    if np.any(hit):
        i, j = np.argwhere(hit)[0]
        return int(i), int(j)
    return None


def edge_lengths(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1)
