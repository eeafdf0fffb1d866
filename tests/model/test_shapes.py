"""Tests for coopmanip.model.shapes: outlines, mass properties, sampling, containment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.model.shapes import (
    SHAPE_KEYS,
    SHAPE_KINDS,
    SHAPE_REQUIRED_KEYS,
    MassProperties,
    Shape,
    ShapeError,
    boundary_points,
    contains,
    disk,
    mass_properties,
    point_at,
    polygon,
    rectangle,
)
from coopmanip.scenario.raw import shape_from_dict

# a non-convex hexagon-ish outline (CCW), used for integration checks
ARBITRARY = np.array(
    [[0.0, 0.0], [3.0, -0.5], [2.5, 1.0], [3.5, 2.5], [1.0, 1.5], [-0.5, 2.0]], dtype=float
)
# L-shape = [0, 3] x [0, 1]  union  [0, 1] x [1, 2.5]
L_SHAPE = np.array(
    [[0.0, 0.0], [3.0, 0.0], [3.0, 1.0], [1.0, 1.0], [1.0, 2.5], [0.0, 2.5]], dtype=float
)


def _rot(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s], [s, c]])


def _edge_distance(points: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest edge of the closed polygon v."""
    a = v[None]
    e = (np.roll(v, -1, axis=0) - v)[None]
    w = points[:, None, :] - a
    u = np.clip(np.sum(w * e, -1) / np.sum(e * e, -1), 0.0, 1.0)
    return np.min(np.linalg.norm(w - u[..., None] * e, axis=-1), axis=1)


def _arc_position(points: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Arc length (from vertex 0, CCW) of points lying on the outline v."""
    e = np.roll(v, -1, axis=0) - v
    lengths = np.linalg.norm(e, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    out = []
    for p in points:
        w = p - v
        u = np.clip(np.sum(w * e, 1) / lengths**2, 0.0, 1.0)
        d = np.linalg.norm(w - u[:, None] * e, axis=1)
        k = int(np.argmin(d))
        out.append(cum[k] + u[k] * lengths[k])
    return np.array(out)


def _column_integrals(v: np.ndarray, about: np.ndarray, ncols: int = 20000):
    """Area, first moments and polar second moment by slicing into vertical columns.

    Midpoint rule in x; in each column the vertical line's intersection with the polygon is a
    union of intervals, integrated exactly in y. Independent of the shoelace formulas.
    """
    x0, x1 = v[:, 0].min(), v[:, 0].max()
    h = (x1 - x0) / ncols
    xs = x0 + h * (np.arange(ncols) + 0.5)
    a, b = v, np.roll(v, -1, axis=0)
    area = mx = my = j = 0.0
    for x in xs:
        straddle = (a[:, 0] > x) != (b[:, 0] > x)
        ya = a[straddle, 1] + (x - a[straddle, 0]) * (b[straddle, 1] - a[straddle, 1]) / (
            b[straddle, 0] - a[straddle, 0]
        )
        ys = np.sort(ya)
        lo, hi = ys[0::2], ys[1::2]
        length = np.sum(hi - lo)
        area += h * length
        mx += h * x * length
        my += h * np.sum(hi**2 - lo**2) / 2.0
        dx = x - about[0]
        j += h * (dx * dx * length + np.sum((hi - about[1]) ** 3 - (lo - about[1]) ** 3) / 3.0)
    return area, np.array([mx, my]) / area, j


# ------------------------------------------------------------------------------------------
# rectangle / disk basics
# ------------------------------------------------------------------------------------------


def test_rectangle_paper_campaign_values() -> None:
    s = rectangle(4.0, 2.2)
    assert s.kind == "rectangle"
    assert s.params == {"length": 4.0, "width": 2.2}
    assert s.outline.shape == (4, 2)
    assert s.area == pytest.approx(8.8, rel=1e-15)
    np.testing.assert_allclose(s.centroid, [0.0, 0.0], atol=1e-15)
    assert s.perimeter == pytest.approx(12.4)
    mp = mass_properties(s, 50.0)
    assert isinstance(mp, MassProperties)
    assert mp.mass == 50.0
    np.testing.assert_allclose(mp.com, [0.0, 0.0], atol=1e-15)
    assert mp.inertia == pytest.approx(50.0 * (4.0**2 + 2.2**2) / 12.0, rel=1e-13)
    assert mp.inertia == pytest.approx(86.8333333, rel=1e-8)


def test_rectangle_length_is_along_x_and_ccw() -> None:
    v = rectangle(4.0, 2.2).outline
    np.testing.assert_allclose(np.ptp(v, axis=0), [4.0, 2.2])
    np.testing.assert_allclose(v[0], [-2.0, -1.1])
    x, y = v[:, 0], v[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0


def test_disk_exact_mass_properties() -> None:
    s = disk(1.5, segments=12)
    assert s.kind == "disk"
    assert s.radius == 1.5
    assert s.outline.shape == (12, 2)
    np.testing.assert_allclose(np.linalg.norm(s.outline, axis=1), 1.5)
    np.testing.assert_allclose(s.outline[0], [1.5, 0.0])
    assert s.area == pytest.approx(math.pi * 1.5**2)
    assert s.perimeter == pytest.approx(2 * math.pi * 1.5)
    mp = mass_properties(s, 10.0)
    assert mp.inertia == pytest.approx(10.0 * 1.5**2 / 2.0, rel=1e-14)
    # second moment about an offset point: parallel axis on the true disk
    p = np.array([0.3, -0.4])
    assert s.second_moment_about(p) == pytest.approx(math.pi * 1.5**4 / 2 + math.pi * 1.5**2 * 0.25)


def test_outline_is_read_only_and_shape_is_hashable() -> None:
    s = rectangle(1.0, 2.0)
    with pytest.raises(ValueError):
        s.outline[0, 0] = 5.0
    assert s == rectangle(1.0, 2.0)
    assert hash(s) == hash(rectangle(1.0, 2.0))
    assert s != rectangle(2.0, 1.0)


# ------------------------------------------------------------------------------------------
# polygon mass properties
# ------------------------------------------------------------------------------------------


def test_polygon_against_column_integration() -> None:
    s = polygon(ARBITRARY)
    about = np.array([0.7, -0.2])
    area, centroid, j = _column_integrals(ARBITRARY, about)
    assert s.area == pytest.approx(area, rel=1e-6)
    np.testing.assert_allclose(s.centroid, centroid, rtol=1e-5)
    assert s.second_moment_about(about) == pytest.approx(j, rel=1e-6)


def test_polygon_against_grid_with_contains() -> None:
    s = polygon(ARBITRARY)
    n = 600
    (x0, y0), (x1, y1) = ARBITRARY.min(0), ARBITRARY.max(0)
    hx, hy = (x1 - x0) / n, (y1 - y0) / n
    gx, gy = np.meshgrid(x0 + hx * (np.arange(n) + 0.5), y0 + hy * (np.arange(n) + 0.5))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    inside = contains(s, pts)
    da = hx * hy
    area = inside.sum() * da
    c = pts[inside].mean(axis=0)
    j = np.sum(np.sum((pts[inside] - s.centroid) ** 2, axis=1)) * da
    assert s.area == pytest.approx(area, rel=2e-3)
    np.testing.assert_allclose(s.centroid, c, rtol=2e-3)
    assert s.second_moment_about(s.centroid) == pytest.approx(j, rel=2e-3)


def _rect_moment(x0, x1, y0, y1, p):
    a, b = x1 - x0, y1 - y0
    area = a * b
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return area, c, area * (a * a + b * b) / 12.0 + area * float((c - p) @ (c - p))


def test_l_shape_exact_by_decomposition() -> None:
    s = polygon(L_SHAPE)
    p = np.array([2.0, -1.0])
    a1, c1, j1 = _rect_moment(0.0, 3.0, 0.0, 1.0, p)
    a2, c2, j2 = _rect_moment(0.0, 1.0, 1.0, 2.5, p)
    assert s.area == pytest.approx(a1 + a2, rel=1e-14)
    np.testing.assert_allclose(s.centroid, (a1 * c1 + a2 * c2) / (a1 + a2), rtol=1e-14)
    assert s.second_moment_about(p) == pytest.approx(j1 + j2, rel=1e-13)
    # uniform-density inertia about the centroid
    c = s.centroid
    j_c = _rect_moment(0.0, 3.0, 0.0, 1.0, c)[2] + _rect_moment(0.0, 1.0, 1.0, 2.5, c)[2]
    mp = mass_properties(s, 7.0)
    assert mp.inertia == pytest.approx(7.0 * j_c / (a1 + a2), rel=1e-13)
    # points in each arm are inside; the notch is not
    assert contains(s, np.array([[0.5, 2.0], [2.5, 0.5]])).all()
    assert not contains(s, np.array([[2.0, 2.0]]))[0]


def test_rectangle_as_polygon_matches_rectangle() -> None:
    r = rectangle(4.0, 2.2)
    p = polygon(r.outline + [1.0, 2.0])
    assert p.area == pytest.approx(r.area)
    np.testing.assert_allclose(p.centroid, [1.0, 2.0], atol=1e-14)
    assert mass_properties(p, 50.0).inertia == pytest.approx(
        mass_properties(r, 50.0).inertia, rel=1e-12
    )


@st.composite
def star_polygons(draw):
    """Simple star-shaped polygons: increasing angles, every angular gap < pi."""
    n = draw(st.integers(3, 10))
    w = np.array(draw(st.lists(st.floats(1.0, 1.8), min_size=n, max_size=n)))
    ang = draw(st.floats(0, 2 * math.pi)) + 2 * math.pi * np.cumsum(w) / w.sum()
    r = np.array(draw(st.lists(st.floats(0.2, 2.0), min_size=n, max_size=n)))
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


@settings(max_examples=60, deadline=None)
@given(
    v=star_polygons(),
    theta=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
)
def test_mass_properties_invariant_under_rigid_motion(v, theta, shift) -> None:
    s0 = polygon(v)
    rot = _rot(theta)
    t = np.array(shift)
    s1 = polygon(v @ rot.T + t)
    assert s1.area == pytest.approx(s0.area, rel=1e-9)
    np.testing.assert_allclose(s1.centroid, rot @ s0.centroid + t, atol=1e-9)
    j0 = s0.second_moment_about(s0.centroid)
    j1 = s1.second_moment_about(s1.centroid)
    assert j1 == pytest.approx(j0, rel=1e-7)
    assert mass_properties(s1, 3.0).inertia == pytest.approx(
        mass_properties(s0, 3.0).inertia, rel=1e-7
    )
    # parallel-axis rule holds for the polygon formula itself
    p = np.array([0.3, -1.2])
    d = p - s0.centroid
    assert s0.second_moment_about(p) == pytest.approx(j0 + s0.area * (d @ d), rel=1e-9)


def test_cw_input_is_reversed_keeping_vertex_zero() -> None:
    cw = ARBITRARY[::-1].copy()
    s = polygon(cw)
    assert s.area > 0
    np.testing.assert_array_equal(s.outline[0], cw[0])
    ccw = polygon(ARBITRARY)
    assert s.area == pytest.approx(ccw.area)
    np.testing.assert_allclose(s.centroid, ccw.centroid)
    # same cyclic vertex sequence as the CCW input
    k = int(np.flatnonzero(np.all(ARBITRARY == cw[0], axis=1))[0])
    np.testing.assert_array_equal(s.outline, np.roll(ARBITRARY, -k, axis=0))


def test_closing_vertex_is_dropped() -> None:
    closed = np.concatenate([L_SHAPE, L_SHAPE[:1]])
    assert polygon(closed) == polygon(L_SHAPE)


# ------------------------------------------------------------------------------------------
# mass_properties options and errors
# ------------------------------------------------------------------------------------------


def test_parallel_axis_for_given_com() -> None:
    s = rectangle(4.0, 2.2)
    com = np.array([0.4, -0.3])
    mp = mass_properties(s, 50.0, com=com)
    np.testing.assert_allclose(mp.com, com)
    expected = 50.0 * (16.0 + 2.2**2) / 12.0 + 50.0 * 0.25
    assert mp.inertia == pytest.approx(expected, rel=1e-13)
    # explicit inertia wins
    mp2 = mass_properties(s, 50.0, com=com, inertia=86.91)
    assert mp2.inertia == 86.91


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"mass": -1}, r"^load\.mass: must be a finite number > 0 kg, got -1$"),
        ({"mass": 0.0}, r"^load\.mass: .*> 0 kg"),
        ({"mass": float("nan")}, r"^load\.mass: .*got nan"),
        ({"mass": True}, r"^load\.mass:"),
        ({"mass": "50"}, r"^load\.mass:"),
        ({"mass": 1.0, "inertia": -2.0}, r"^load\.inertia: must be a finite number > 0 kg m\^2"),
        ({"mass": 1.0, "inertia": float("inf")}, r"^load\.inertia:"),
        ({"mass": 1.0, "com": [0.0, float("nan")]}, r"^load\.com:"),
        ({"mass": 1.0, "com": [0.0, 1.0, 2.0]}, r"^load\.com:"),
    ],
)
def test_mass_properties_errors_name_fields(kwargs, pattern) -> None:
    with pytest.raises(ShapeError, match=pattern):
        mass_properties(rectangle(1.0, 1.0), **kwargs)


def test_error_prefix_is_configurable() -> None:
    with pytest.raises(ShapeError, match=r"^loads\[1\]\.mass:"):
        mass_properties(rectangle(1.0, 1.0), -3.0, prefix="loads[1]")


def test_shape_error_is_value_error() -> None:
    assert issubclass(ShapeError, ValueError)


# ------------------------------------------------------------------------------------------
# constructor errors
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("vertices", "pattern"),
    [
        ([[0, 0], [1, 0]], r"at least 3"),
        ([[0, 0], [1, 0], [1, 0], [0, 0]], r"at least 3"),
        ([[0, 0], [1, 0], [2, 0]], r"zero area"),
        ([[0, 0], [1, 0], [float("nan"), 1]], r"^vertices\[2\]: must be finite"),
        ([[0, 0], [1, 0], [float("inf"), 1]], r"^vertices\[2\]"),
        ([[0, 0], [1, 1], [1, 0], [0, 1]], r"not simple"),  # bow-tie
        ([[0, 0], [2, 0], [2, 2], [1, 0], [0, 2]], r"not simple"),  # vertex touches an edge
        ([[0, 0], [2, 0], [2, 1], [2, 0.5], [0, 1]], r"not simple"),  # fold-back spike
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], r"^vertices: must be a list"),
        ([["a", "b"], ["c", "d"], ["e", "f"]], r"^vertices: must be a list"),
        ([[0, 0], [1, 0], [0]], r"^vertices: must be a list"),
    ],
)
def test_polygon_rejects(vertices, pattern) -> None:
    with pytest.raises(ShapeError, match=pattern):
        polygon(vertices)


def test_collinear_middle_vertex_is_fine() -> None:
    s = polygon([[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]])
    assert s.area == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda: rectangle(-1.0, 1.0), r"^length: must be a finite number > 0 m, got -1.0$"),
        (lambda: rectangle(1.0, float("inf")), r"^width:"),
        (lambda: disk(0.0), r"^radius:"),
        (lambda: disk(1.0, segments=2), r"^segments:"),
        (lambda: disk(1.0, segments=3.5), r"^segments:"),
    ],
)
def test_constructor_errors(call, pattern) -> None:
    with pytest.raises(ShapeError, match=pattern):
        call()


def test_direct_construction_checks() -> None:
    with pytest.raises(ShapeError, match="counter-clockwise"):
        Shape(outline=np.array([[0, 0], [0, 1], [1, 0]]), kind="polygon")
    with pytest.raises(ShapeError, match="kind"):
        Shape(outline=np.array([[0, 0], [1, 0], [0, 1]]), kind="blob")


# ------------------------------------------------------------------------------------------
# boundary sampling
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("verts", [ARBITRARY, L_SHAPE, rectangle(4.0, 2.2).outline])
@pytest.mark.parametrize("n", [1, 4, 7, 10, 33])
@pytest.mark.parametrize("start", [0.0, 0.13, 0.999])
def test_boundary_points_on_outline_and_equally_spaced(verts, n, start) -> None:
    s = polygon(verts)
    pts = boundary_points(s, n, start=start)
    assert pts.shape == (n, 2)
    assert np.max(_edge_distance(pts, s.outline)) < 1e-12
    pos = _arc_position(pts, s.outline)
    expected = np.mod(start + np.arange(n) / n, 1.0) * s.perimeter
    gap = np.mod(pos - expected + s.perimeter / 2, s.perimeter) - s.perimeter / 2
    np.testing.assert_allclose(gap, 0.0, atol=1e-12)
    assert contains(s, pts).all()


def test_boundary_points_rectangle_corners() -> None:
    s = rectangle(4.0, 2.2)
    # 0, 4, 6.2, 10.2 of 12.4: the four corners in CCW order from vertex 0
    pts = point_at(s, np.array([0.0, 4.0, 6.2, 10.2]) / 12.4)
    np.testing.assert_allclose(pts, s.outline, atol=1e-12)
    np.testing.assert_allclose(point_at(s, 1.0), s.outline[0], atol=1e-12)
    np.testing.assert_allclose(point_at(s, 2.0 / 12.4), [0.0, -1.1], atol=1e-12)


def test_boundary_points_disk_on_true_circle() -> None:
    s = disk(1.2, segments=8)
    pts = boundary_points(s, 5, start=0.25)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.2, rtol=1e-15)
    np.testing.assert_allclose(pts[0], [0.0, 1.2], atol=1e-15)
    ang = np.unwrap(np.arctan2(pts[:, 1], pts[:, 0]))
    np.testing.assert_allclose(np.diff(ang), 2 * math.pi / 5, atol=1e-12)
    assert contains(s, pts).all()
    assert not contains(s, pts * (1 + 1e-6)).any()


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"n": 0}, r"^n:"),
        ({"n": 2.0}, r"^n:"),
        ({"n": 3, "start": 1.0}, r"^start:"),
        ({"n": 3, "start": -0.1}, r"^start:"),
        ({"n": 3, "jitter": 0.1}, r"^jitter:"),
    ],
)
def test_boundary_points_errors(kwargs, pattern) -> None:
    with pytest.raises(ShapeError, match=pattern):
        boundary_points(rectangle(1.0, 1.0), **kwargs)


# ------------------------------------------------------------------------------------------
# contains
# ------------------------------------------------------------------------------------------


def test_contains_rectangle_with_tolerance() -> None:
    s = rectangle(4.0, 2.2)
    pts = np.array(
        [
            [0.0, 0.0],  # inside
            [2.0, 0.3],  # on the boundary
            [2.0, 1.1],  # a corner
            [2.0 + 5e-10, 0.0],  # just outside, within tolerance
            [2.0 + 1e-6, 0.0],  # outside
            [-3.0, 0.0],  # outside
            [0.0, -1.1 - 1e-8],  # outside
        ]
    )
    np.testing.assert_array_equal(contains(s, pts), [1, 1, 1, 1, 0, 0, 0])
    assert contains(s, [0.0, 0.0]).shape == ()
    assert contains(s, np.zeros((3, 4, 2))).shape == (3, 4)
    assert contains(s, np.zeros((0, 2))).shape == (0,)


def test_contains_nonconvex_and_vertices() -> None:
    s = polygon(L_SHAPE)
    assert contains(s, L_SHAPE).all()
    mids = (L_SHAPE + np.roll(L_SHAPE, -1, axis=0)) / 2
    assert contains(s, mids).all()
    # points level with a horizontal edge / a vertex, left and right of the shape
    assert not contains(s, np.array([[-1.0, 1.0], [4.0, 1.0], [-1.0, 0.0], [4.0, 2.5]])).any()


# ------------------------------------------------------------------------------------------
# shape_from_dict
# ------------------------------------------------------------------------------------------


def test_shape_from_dict_kinds_and_round_trip() -> None:
    r = shape_from_dict({"shape": "rectangle", "length": 4.0, "width": 2.2, "mass": 50.0})
    assert r == rectangle(4.0, 2.2)
    p = shape_from_dict({"shape": "polygon", "vertices": L_SHAPE.tolist()})
    assert p == polygon(L_SHAPE)
    d = shape_from_dict({"shape": "disk", "radius": 1.0})
    assert d == disk(1.0)
    assert shape_from_dict({"shape": "disk", "radius": 1, "segments": 16}).outline.shape == (
        16,
        2,
    )
    for s in (r, p, d, polygon(ARBITRARY[::-1])):
        assert shape_from_dict(s.to_dict()) == s
        assert set(s.params) <= SHAPE_KEYS[s.kind]


def test_shape_keys_constants() -> None:
    assert set(SHAPE_KEYS) == set(SHAPE_KINDS) == set(SHAPE_REQUIRED_KEYS)
    assert SHAPE_KEYS["rectangle"] == {"length", "width"}
    assert SHAPE_KEYS["polygon"] == {"vertices"}
    assert {"radius"} <= SHAPE_KEYS["disk"]
    for kind in SHAPE_KINDS:
        assert SHAPE_REQUIRED_KEYS[kind] <= SHAPE_KEYS[kind]


@pytest.mark.parametrize(
    ("d", "pattern"),
    [
        ({}, r"^load\.shape: required"),
        (
            {"shape": "hexagon"},
            r"^load\.shape: unknown shape 'hexagon'; allowed: 'disk', 'polygon', 'rectangle'",
        ),
        ({"shape": 3}, r"^load\.shape: unknown"),
        ({"shape": "rectangle", "length": 4.0}, r"^load\.width: required"),
        ({"shape": "rectangle", "length": 4.0, "width": -2.2}, r"^load\.width: must be"),
        ({"shape": "rectangle", "length": "4", "width": 2.2}, r"^load\.length: must be"),
        ({"shape": "disk"}, r"^load\.radius: required"),
        ({"shape": "disk", "radius": 1.0, "segments": 1}, r"^load\.segments:"),
        ({"shape": "polygon"}, r"^load\.vertices: required"),
        ({"shape": "polygon", "vertices": [[0, 0], [1, 1]]}, r"^load\.vertices: .*at least 3"),
        (
            {"shape": "polygon", "vertices": [[0, 0], [1, 0], [1, float("nan")]]},
            r"^load\.vertices\[2\]:",
        ),
        (
            {"shape": "polygon", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]},
            r"^load\.vertices: polygon is not simple",
        ),
    ],
)
def test_shape_from_dict_errors_name_fields(d, pattern) -> None:
    with pytest.raises(ShapeError, match=pattern):
        shape_from_dict(d)


def test_shape_from_dict_prefix() -> None:
    with pytest.raises(ShapeError, match=r"^scenario\.load\.width:"):
        shape_from_dict({"shape": "rectangle", "length": 1.0}, prefix="scenario.load")
    with pytest.raises(ShapeError):
        shape_from_dict([("shape", "disk")])  # type: ignore[arg-type]
