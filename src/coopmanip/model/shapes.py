"""Planar load outlines and their mass properties.

A :class:`Shape` is a simple polygon (or a disk) written in the *shape frame*: the frame the
user writes coordinates in (for :func:`rectangle` and :func:`disk` it is centred at the
geometric centre, axes along the body axes). The shape frame is **not** the load body frame of
``docs/architecture.md`` (origin at the CoM); the two differ by the translation
``MassProperties.com``, and the caller (``scenario/build.py``) converts between them.

Units are SI throughout: lengths in m, areas in m^2, second moments of area in m^4, masses in
kg, polar moments of inertia in kg m^2.

Mass properties of polygons are exact (Green's theorem / shoelace formulas). A disk's outline
is the inscribed regular polygon (for drawing and sampling vertices), but its mass properties,
its perimeter, :func:`boundary_points`, :func:`point_at` and :func:`contains` use the true
circle of radius ``params["radius"]``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmanip.model.boundary import (
    BOUNDARY_TOL,
    boundary_points,
    contains,
    point_at,
    segment_distance,
)
from coopmanip.model.shape_checks import (
    ShapeError,
    as_point,
    dotted,
    edge_lengths,
    first_self_intersection,
    positive,
    signed_area,
    vertices_array,
)

__all__ = [
    "BOUNDARY_TOL",
    "SHAPE_KEYS",
    "SHAPE_KINDS",
    "SHAPE_REQUIRED_KEYS",
    "MassProperties",
    "Shape",
    "ShapeError",
    "boundary_points",
    "contains",
    "disk",
    "mass_properties",
    "point_at",
    "polygon",
    "rectangle",
    "segment_distance",
]

#: Allowed values of ``Shape.kind`` (and of the ``shape`` key in a scenario's load table).
SHAPE_KINDS: tuple[str, ...] = ("disk", "polygon", "rectangle")

#: Keys a shape table consumes for each kind, besides the discriminator ``"shape"``
#: (``coopmanip.scenario.raw.shape_from_dict``).
#: A caller validating a whole table (e.g. ``[load]``, which also holds ``mass`` etc.) should
#: treat ``{"shape"} | SHAPE_KEYS[kind]`` as the shape's keys and reject what nobody consumes.
SHAPE_KEYS: dict[str, frozenset[str]] = {
    "rectangle": frozenset({"length", "width"}),
    "polygon": frozenset({"vertices"}),
    "disk": frozenset({"radius", "segments"}),
}

#: The subset of :data:`SHAPE_KEYS` that must be present (``disk.segments`` defaults to 64).
SHAPE_REQUIRED_KEYS: dict[str, frozenset[str]] = {
    "rectangle": frozenset({"length", "width"}),
    "polygon": frozenset({"vertices"}),
    "disk": frozenset({"radius"}),
}

_DEFAULT_SEGMENTS = 64


# --------------------------------------------------------------------------------------------
# constructors (validated)
# --------------------------------------------------------------------------------------------
def _polygon(vertices: object, name: str) -> Shape:
    v = vertices_array(vertices, name)
    # drop exact consecutive repeats, including a closing copy of vertex 0
    keep = np.any(v != np.roll(v, 1, axis=0), axis=1)
    keep[0] = True
    v = v[keep]
    if len(v) >= 2 and np.array_equal(v[-1], v[0]):
        v = v[:-1]
    if len(v) < 3:
        raise ShapeError(f"{name}: a polygon needs at least 3 distinct vertices, got {len(v)}")
    extent = float(np.max(np.ptp(v, axis=0)))
    eps = 1e-12 * extent * extent
    d = v - v[0]
    if np.max(np.abs(d[1:, 0] * d[1, 1] - d[1:, 1] * d[1, 0]), initial=0.0) <= eps:
        raise ShapeError(f"{name}: polygon has zero area (vertices are collinear)")
    hit = first_self_intersection(v)
    if hit is not None:
        raise ShapeError(
            f"{name}: polygon is not simple (edges {hit[0]} and {hit[1]} intersect); "
            "give the vertices of a non-self-intersecting outline in order"
        )
    area = signed_area(v)
    if abs(area) <= eps:  # unreachable for a simple polygon; kept as a guard
        raise ShapeError(f"{name}: polygon has zero area")
    if area < 0.0:
        # clockwise: reverse, keeping the user's vertex 0 first
        v = np.concatenate([v[:1], v[:0:-1]], axis=0)
    return Shape(outline=v, kind="polygon", params={"vertices": v.tolist()})


def _rectangle(length: object, width: object, prefix: str) -> Shape:
    a = positive(length, dotted(prefix, "length"), "m")
    b = positive(width, dotted(prefix, "width"), "m")
    v = np.array(
        [[-a / 2, -b / 2], [a / 2, -b / 2], [a / 2, b / 2], [-a / 2, b / 2]], dtype=np.float64
    )
    return Shape(outline=v, kind="rectangle", params={"length": a, "width": b})


def _disk(radius: object, segments: object, prefix: str) -> Shape:
    r = positive(radius, dotted(prefix, "radius"), "m")
    if not (isinstance(segments, numbers.Integral) and not isinstance(segments, bool | np.bool_)):
        raise ShapeError(f"{dotted(prefix, 'segments')}: must be an integer >= 3, got {segments!r}")
    k = int(segments)
    if k < 3:
        raise ShapeError(f"{dotted(prefix, 'segments')}: must be an integer >= 3, got {k}")
    ang = 2.0 * np.pi * np.arange(k) / k
    v = r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return Shape(outline=v, kind="disk", params={"radius": r, "segments": k})


# --------------------------------------------------------------------------------------------
# Shape
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Shape:
    """A planar load outline in the shape frame.

    Build it with :func:`rectangle`, :func:`polygon`, :func:`disk` or
    ``coopmanip.scenario.raw.shape_from_dict``
    rather than directly; direct construction checks only array shape, finiteness, the kind
    and counter-clockwise orientation (not simplicity).

    Attributes
    ----------
    outline : ndarray, shape (V, 2), float64
        Polygon vertices (m), counter-clockwise, shape frame, without a closing repeat of
        vertex 0. Read-only. For a disk: the inscribed regular polygon, vertex 0 at
        ``(radius, 0)``.
    kind : str
        One of :data:`SHAPE_KINDS`: ``"rectangle"``, ``"polygon"`` or ``"disk"``.
    params : dict
        What built it, in the keys of :data:`SHAPE_KEYS` (``length``/``width``; ``vertices``
        as CCW ``[[x, y], ...]``; ``radius``/``segments``). ``{"shape": kind, **params}``
        (see :meth:`to_dict`) rebuilds the same shape through
        ``coopmanip.scenario.raw.shape_from_dict``.
    """

    outline: NDArray[np.float64]
    kind: str
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.array(self.outline, dtype=np.float64)  # always a private copy
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ShapeError(f"outline: must have shape (V, 2) with V >= 3, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ShapeError("outline: vertices must be finite")
        if self.kind not in SHAPE_KINDS:
            raise ShapeError(f"kind: must be one of {_allowed()}, got {self.kind!r}")
        if signed_area(v) <= 0.0:
            raise ShapeError("outline: vertices must be counter-clockwise with area > 0")
        if self.kind == "disk":
            positive(self.params.get("radius"), "params.radius", "m")
        v.setflags(write=False)
        object.__setattr__(self, "outline", v)
        object.__setattr__(self, "params", dict(self.params))

    # ndarray fields: value equality and a hash consistent with it
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Shape):
            return NotImplemented
        return (
            self.kind == other.kind
            and self.params == other.params
            and np.array_equal(self.outline, other.outline)
        )

    def __hash__(self) -> int:
        return hash((self.kind, self.outline.shape, self.outline.tobytes()))

    @property
    def radius(self) -> float | None:
        """Disk radius (m), or ``None`` for polygonal kinds."""
        return float(self.params["radius"]) if self.kind == "disk" else None

    @property
    def area(self) -> float:
        """Area (m^2): exact for polygons, ``pi r^2`` for a disk."""
        if self.kind == "disk":
            return math.pi * self.params["radius"] ** 2
        return signed_area(self.outline)

    @property
    def centroid(self) -> NDArray[np.float64]:
        """Geometric centroid (m), shape (2,), shape frame (the origin for a disk)."""
        if self.kind == "disk":
            return np.zeros(2)
        v0 = self.outline[0]
        d = self.outline - v0
        x, y = d[:, 0], d[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        c = x * yn - xn * y
        a6 = 3.0 * float(np.sum(c))  # 6 * area
        return v0 + np.array([np.sum((x + xn) * c), np.sum((y + yn) * c)]) / a6

    def second_moment_about(self, point: ArrayLike) -> float:
        """Polar second moment of area ``integral ||r - point||^2 dA`` (m^4).

        Parameters
        ----------
        point : array_like, shape (2,)
            Reference point (m), shape frame.

        Returns
        -------
        float
            Exact for polygons (Green's theorem); ``pi r^4 / 2 + pi r^2 ||point||^2`` for a
            disk. Divide by :attr:`area` and multiply by a mass to get a moment of inertia.
        """
        p = as_point(point, "point")
        if self.kind == "disk":
            r = self.params["radius"]
            return math.pi * r**4 / 2.0 + math.pi * r**2 * float(p @ p)
        d = self.outline - p
        x, y = d[:, 0], d[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        c = x * yn - xn * y
        return float(np.sum(c * (x * x + x * xn + xn * xn + y * y + y * yn + yn * yn))) / 12.0

    @property
    def perimeter(self) -> float:
        """Length of the boundary (m): the outline's, or ``2 pi r`` for a disk."""
        if self.kind == "disk":
            return 2.0 * math.pi * self.params["radius"]
        return float(np.sum(edge_lengths(self.outline)))

    def to_dict(self) -> dict[str, Any]:
        """``{"shape": kind, **params}``: the TOML-ready form read by
        ``coopmanip.scenario.raw.shape_from_dict``."""
        return {"shape": self.kind, **self.params}


def _allowed() -> str:
    return ", ".join(repr(k) for k in SHAPE_KINDS)


# --------------------------------------------------------------------------------------------
# constructors
# --------------------------------------------------------------------------------------------


def rectangle(length: float, width: float, *, field: str = "") -> Shape:
    """Axis-aligned rectangle centred at the shape-frame origin.

    Parameters
    ----------
    length : float
        Side along the body x axis (m), finite and > 0.
    width : float
        Side along the body y axis (m), finite and > 0.

    Returns
    -------
    Shape
        ``kind="rectangle"``; vertices CCW from the corner ``(-length/2, -width/2)``.

    ``field`` (e.g. ``"load"``) prefixes the names in error messages (``load.length``).
    """
    return _rectangle(length, width, field)


def polygon(vertices: ArrayLike, *, field: str = "") -> Shape:
    """Simple polygon from its vertices.

    Parameters
    ----------
    vertices : array_like, shape (V, 2)
        Vertices (m) in the shape frame, in order around the outline, clockwise or
        counter-clockwise. Exact consecutive repeats (including a closing copy of the first
        vertex) are dropped.

    Returns
    -------
    Shape
        ``kind="polygon"``, outline counter-clockwise. A clockwise input is reversed keeping
        its first vertex as vertex 0.

    Raises
    ------
    ShapeError
        Fewer than 3 distinct vertices, non-finite coordinates, zero area, or a
        self-intersecting (non-simple) outline; ``field`` (e.g. ``"load"``) prefixes the
        name in its message (``load.vertices``).
    """
    return _polygon(vertices, dotted(field, "vertices"))


def disk(radius: float, segments: int = _DEFAULT_SEGMENTS, *, field: str = "") -> Shape:
    """Disk of ``radius`` centred at the shape-frame origin.

    Parameters
    ----------
    radius : float
        Radius (m), finite and > 0.
    segments : int, optional
        Number of vertices of the inscribed regular polygon used as ``outline`` (>= 3). It does
        not affect mass properties, perimeter, boundary points or containment, which use the
        true circle.

    Returns
    -------
    Shape
        ``kind="disk"``, ``params={"radius": radius, "segments": segments}``.

    ``field`` (e.g. ``"load"``) prefixes the names in error messages (``load.radius``).
    """
    return _disk(radius, segments, field)


# --------------------------------------------------------------------------------------------
# mass properties
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MassProperties:
    """Rigid-body mass properties of a planar load.

    Attributes
    ----------
    mass : float
        Mass m (kg).
    com : ndarray, shape (2,)
        Centre of mass (m) in the shape frame. Read-only.
    inertia : float
        Polar moment of inertia J about the CoM (kg m^2).
    """

    mass: float
    com: NDArray[np.float64]
    inertia: float

    def __post_init__(self) -> None:
        c = np.array(self.com, dtype=np.float64)
        c.setflags(write=False)
        object.__setattr__(self, "com", c)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MassProperties):
            return NotImplemented
        return (
            self.mass == other.mass
            and self.inertia == other.inertia
            and np.array_equal(self.com, other.com)
        )

    def __hash__(self) -> int:
        return hash((self.mass, self.inertia, self.com.tobytes()))


def mass_properties(
    shape: Shape,
    mass: float,
    com: ArrayLike | None = None,
    inertia: float | None = None,
    *,
    prefix: str = "load",
) -> MassProperties:
    """Mass properties of a load with the given outline.

    Parameters
    ----------
    shape : Shape
        The load's outline.
    mass : float
        Mass (kg), finite and > 0.
    com : array_like, shape (2,), optional
        Centre of mass (m) in the shape frame. Default: ``shape.centroid`` (uniform density).
    inertia : float, optional
        Polar moment of inertia about the CoM (kg m^2), finite and > 0. Default: that of the
        uniform-density lamina about ``com`` by the parallel-axis rule,
        ``J = m * second_moment_about(centroid) / area + m * ||com - centroid||^2``
        (for a rectangle ``m (a^2 + b^2) / 12``, for a disk ``m r^2 / 2``, when ``com`` is the
        centroid). With a non-default ``com`` this is the uniform lamina's polar moment about
        the point ``com``: a modelling default, not the inertia of a body whose mass is really
        distributed around ``com``; pass ``inertia`` when it is known.
    prefix : str, optional
        Dotted prefix for error messages (``"load"`` gives ``"load.mass: ..."``).

    Returns
    -------
    MassProperties

    Raises
    ------
    ShapeError
        Naming the field, e.g. ``"load.mass: must be a finite number > 0 kg, got -1"``.
    """
    m = positive(mass, dotted(prefix, "mass"), "kg")
    centroid = shape.centroid
    c = centroid.copy() if com is None else as_point(com, dotted(prefix, "com"))
    if inertia is None:
        d = c - centroid
        j = m * shape.second_moment_about(centroid) / shape.area + m * float(d @ d)
    else:
        j = positive(inertia, dotted(prefix, "inertia"), "kg m^2")
    return MassProperties(mass=m, com=c, inertia=j)
