"""Raster drawing helpers of the follow view (:mod:`coopmanip.viz.follow`): fonts, colours,
RGBA canvases drawn into through PIL, arrows, and the outward directions of a polygon's
edges used to place labels outside it. Coordinates are pixels (x right, y down) unless a
docstring says metres.
"""

from __future__ import annotations

import os
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = ["arrow", "canvas", "font", "mpl_color", "outward_normals", "rgb"]


@lru_cache(maxsize=16)
def font(size_px: int, bold: bool = False) -> Any:
    """DejaVu Sans (shipped with matplotlib) at ``size_px`` pixels."""
    import matplotlib
    from PIL import ImageFont

    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    path = os.path.join(matplotlib.get_data_path(), "fonts", "ttf", name)
    return ImageFont.truetype(path, max(int(size_px), 6))


def rgb(color: Any) -> tuple[int, int, int]:
    """A matplotlib RGB(A) colour (floats in [0, 1]) as 8-bit RGB."""
    return tuple(int(round(255 * float(c))) for c in color[:3])  # type: ignore[return-value]


def mpl_color(color: tuple[int, int, int]) -> tuple[float, float, float]:
    """An 8-bit RGB colour as matplotlib's floats in [0, 1] (the inverse of :func:`rgb`)."""
    return (color[0] / 255, color[1] / 255, color[2] / 255)


def outward_normals(outline: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each point (on or near the polygon ``outline``, body frame): the outward unit
    normal of the nearest edge (bisector at a vertex) and ``1 / cos`` of the angle between
    that direction and the edges' normals (>= 1; how much farther to go along it to be
    as far from both edges)."""
    V = outline.shape[0]
    a = outline
    b = np.roll(outline, -1, axis=0)
    d = b - a
    length = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
    # outward normal: the polygon's orientation decides the side
    area2 = float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
    nrm = np.column_stack([d[:, 1], -d[:, 0]]) / length[:, None]
    if area2 < 0:
        nrm = -nrm
    out = np.zeros_like(points, dtype=float)
    stretch = np.ones(points.shape[0])
    for j, p in enumerate(points):
        u = np.clip(np.einsum("ij,ij->i", p - a, d) / length**2, 0.0, 1.0)
        dist = np.linalg.norm(a + u[:, None] * d - p, axis=1)
        e = int(np.argmin(dist))
        near = [e]
        if u[e] < 1e-6:
            near.append((e - 1) % V)
        elif u[e] > 1 - 1e-6:
            near.append((e + 1) % V)
        # also any other edge within a hair (a contact exactly at a vertex)
        near += [int(k) for k in np.flatnonzero(dist < dist[e] + 1e-9) if k not in near]
        v = nrm[near].sum(axis=0)
        v /= max(float(np.linalg.norm(v)), 1e-12)
        out[j] = v
        cos = min(float(np.min(nrm[near] @ v)), 1.0)
        stretch[j] = 1.0 / max(cos, 0.2)
    return out, stretch


def canvas(width: int, height: int) -> tuple[np.ndarray, Any]:
    """An ``(height, width, 4)`` uint8 array and a PIL RGBA image drawing into it."""
    from PIL import Image

    arr = np.zeros((height, width, 4), dtype=np.uint8)
    img = Image.frombuffer("RGBA", (width, height), arr, "raw", "RGBA", 0, 1)
    img.readonly = 0  # draw into ``arr`` itself (frombuffer maps it read-only)
    return arr, img


def arrow(d: Any, p: np.ndarray, q: np.ndarray, color: tuple, width: int) -> None:
    """An arrow from ``p`` to ``q`` (pixels) on the PIL draw ``d``: a line and a filled
    head (nothing for arrows shorter than a pixel)."""
    v = q - p
    L = float(np.hypot(*v))
    if L < 1.0:
        return
    u = v / L
    head = min(max(3.0 * width, 6.0), 0.6 * L)
    base = q - head * u
    nrm = np.array([-u[1], u[0]]) * 0.45 * head
    d.line((*p, *base), fill=color, width=width)
    d.polygon([tuple(q), tuple(base + nrm), tuple(base - nrm)], fill=color)
