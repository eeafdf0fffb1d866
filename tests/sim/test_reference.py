"""Tests of coopmanip.sim.reference: desired twist references and their derivatives."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coopmanip.scenario.raw import read_reference_csv, reference_from_dict, reference_to_dict
from coopmanip.sim.reference import (
    KIND_CONSTANT,
    KIND_PWL,
    KIND_SINUSOID,
    TERM_WIDTH,
    Constant,
    PiecewiseLinear,
    Reference,
    ReferenceError,
    Sinusoid,
    Sum,
    bound_xdot,
    eval_reference,
    reference_anchors,
)

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ------------------------------------------------------------------------------------
# strategies
# ------------------------------------------------------------------------------------

num = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(num, num, num)
freq3 = st.tuples(*[st.floats(0.0, 2.0, allow_nan=False)] * 3)
phase3 = st.tuples(*[st.floats(-np.pi, np.pi, allow_nan=False)] * 3)

constants = st.builds(Constant, vec3)
sinusoids = st.builds(Sinusoid, vec3, freq3, phase3, vec3)


@st.composite
def pwls(draw: st.DrawFn, smooth: bool | None = None) -> PiecewiseLinear:
    p = draw(st.integers(1, 6))
    gaps = draw(st.lists(st.floats(0.1, 2.0), min_size=p - 1, max_size=p - 1))
    t0 = draw(st.floats(-3.0, 3.0))
    times = t0 + np.concatenate([[0.0], np.cumsum(gaps)])
    values = np.array(draw(st.lists(vec3, min_size=p, max_size=p)))
    use_smoothing = draw(st.booleans()) if smooth is None else smooth
    smoothing = 0.0
    if use_smoothing and p > 1:
        smoothing = draw(st.floats(0.05, 1.0)) * float(np.diff(times).min())
    elif use_smoothing:
        smoothing = draw(st.floats(0.05, 1.0))
    return PiecewiseLinear(times, values, smoothing)


elementary = st.one_of(constants, sinusoids, pwls())
references = st.recursive(
    elementary,
    lambda children: st.lists(children, min_size=1, max_size=3).map(lambda ts: Sum(tuple(ts))),
    max_leaves=5,
)
times = st.floats(-8.0, 12.0, allow_nan=False)


def compiled(ref: Reference, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Evaluate with eval_reference, one time at a time (one anchor cache for all: the
    sinusoids' cosines come from it whenever two times are close)."""
    terms, table_t, table_x = ref.to_arrays()
    anchors = reference_anchors(terms)
    out = np.empty(6)
    x = np.empty((ts.size, 3))
    xd = np.empty((ts.size, 3))
    for k, t in enumerate(ts):
        eval_reference(terms, table_t, table_x, float(t), out, anchors)
        x[k] = out[:3]
        xd[k] = out[3:]
    return x, xd


def sinusoids_of(ref: Reference) -> list[Sinusoid]:
    if isinstance(ref, Sinusoid):
        return [ref]
    if isinstance(ref, Sum):
        return [s for r in ref.terms for s in sinusoids_of(r)]
    return []


def phase_rounding(ref: Reference, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (per time, per component) on how far two evaluations may differ that round
    a sinusoid's phase ``2 pi f t + phi`` differently (the compiled kernels may fuse its
    product and sum, ``coopmanip._jit``): a few ulps of the phase, times the amplitude
    (and times ``2 pi f`` for the derivative)."""
    eps = np.finfo(np.float64).eps
    bx = np.zeros((t.size, 3))
    bxd = np.zeros((t.size, 3))
    for sn in sinusoids_of(ref):
        w = 2 * np.pi * np.asarray(sn.frequency_hz)
        dphase = 4 * eps * (np.abs(w)[None, :] * np.abs(t)[:, None] + np.abs(sn.phase) + 1.0)
        bx += np.abs(sn.amplitude) * dphase
        bxd += np.abs(sn.amplitude) * np.abs(w) * dphase
    return bx, bxd


def knots_of(ref: Reference) -> np.ndarray:
    if isinstance(ref, PiecewiseLinear):
        return np.asarray(ref.times)
    if isinstance(ref, Sum):
        parts = [knots_of(r) for r in ref.terms]
        return np.concatenate(parts) if parts else np.zeros(0)
    return np.zeros(0)


def has_kinks(ref: Reference) -> bool:
    if isinstance(ref, PiecewiseLinear):
        return ref.smoothing == 0.0
    if isinstance(ref, Sum):
        return any(has_kinks(r) for r in ref.terms)
    return False


# ------------------------------------------------------------------------------------
# derivatives
# ------------------------------------------------------------------------------------


@SETTINGS
@given(ref=references, t=times)
def test_derivative_matches_central_difference(ref: Reference, t: float) -> None:
    h = 1e-6
    if has_kinks(ref):
        knots = knots_of(ref)
        if knots.size and np.min(np.abs(knots - t)) < 10 * h:
            t = t + 20 * h  # the derivative jumps at a kink; stay off it
    xp, _ = ref.evaluate(t + h)
    xm, _ = ref.evaluate(t - h)
    _, xd = ref.evaluate(t)
    fd = (xp - xm) / (2 * h)
    np.testing.assert_allclose(xd, fd, rtol=1e-5, atol=1e-5)


@SETTINGS
@given(ref=pwls(smooth=True))
def test_smoothed_pwl_is_c1_and_exact(ref: PiecewiseLinear) -> None:
    half = 0.5 * ref.smoothing
    eps = 1e-9
    # around each knot and each blend-window edge the derivative has no jump
    points = np.concatenate([ref.times, ref.times - half, ref.times + half])
    _, d_left = ref.evaluate(points - eps)
    _, d_right = ref.evaluate(points + eps)
    slopes = np.abs(np.diff(ref.values, axis=0) / np.diff(ref.times)[:, None])
    max_slope = float(slopes.max()) if slopes.size else 0.0
    # |xddot| <= 1.5 |jump| / smoothing inside a blend
    lip = 1.5 * 2.0 * max(max_slope, 1e-12) / ref.smoothing
    assert np.all(np.abs(d_right - d_left) <= 2 * eps * lip + 1e-9)
    # and x is continuous there too
    x_left, _ = ref.evaluate(points - eps)
    x_right, _ = ref.evaluate(points + eps)
    assert np.all(np.abs(x_right - x_left) <= 2 * eps * (max_slope + 1e-9) + 1e-12)
    # derivative equals a central difference everywhere, including inside the blends
    ts = np.linspace(ref.times[0] - ref.smoothing, ref.times[-1] + ref.smoothing, 401)
    h = 1e-6
    _, xd = ref.evaluate(ts)
    fd = (ref.evaluate(ts + h)[0] - ref.evaluate(ts - h)[0]) / (2 * h)
    np.testing.assert_allclose(xd, fd, rtol=1e-5, atol=1e-5)


def test_unsmoothed_pwl_derivative_jumps_and_uses_right_derivative() -> None:
    ref = PiecewiseLinear([0.0, 1.0, 3.0], [[0, 0, 0], [2, 0, 1], [0, 0, 1]])
    _, d0 = ref.evaluate(0.0)
    _, d1 = ref.evaluate(1.0)
    _, d3 = ref.evaluate(3.0)
    np.testing.assert_array_equal(d0, [2.0, 0.0, 1.0])  # right derivative at first knot
    np.testing.assert_array_equal(d1, [-1.0, 0.0, 0.0])  # right derivative at a knot
    np.testing.assert_array_equal(d3, [0.0, 0.0, 0.0])  # held after the last knot
    _, before = ref.evaluate(1.0 - 1e-9)
    np.testing.assert_allclose(before, [2.0, 0.0, 1.0])


def test_smoothed_pwl_formula_at_a_corner() -> None:
    # corner at t=1 from slope 1 to slope 0, smoothing 0.4: x(1) = 1 - 3/32 * 1 * 0.4
    ref = PiecewiseLinear([0.0, 1.0, 2.0], [[0, 0, 0], [1, 0, 0], [1, 0, 0]], smoothing=0.4)
    x, xd = ref.evaluate(1.0)
    assert x[0] == pytest.approx(1.0 - 3.0 / 32.0 * 0.4, abs=1e-15)
    assert xd[0] == pytest.approx(0.5, abs=1e-15)
    # outside the blend windows the smoothed curve is the plain interpolant
    plain = PiecewiseLinear(ref.times, ref.values)
    ts = np.array([0.25, 0.5, 0.79, 1.21, 1.5, 1.79, 2.3, -1.0])
    np.testing.assert_allclose(ref.evaluate(ts)[0], plain.evaluate(ts)[0], atol=1e-15)


# ------------------------------------------------------------------------------------
# compiled evaluator
# ------------------------------------------------------------------------------------


@SETTINGS
@given(ref=references, ts=st.lists(times, min_size=1, max_size=20))
def test_compiled_matches_numpy(ref: Reference, ts: list[float]) -> None:
    t = np.array(ts)
    knots = knots_of(ref)
    if knots.size:  # also hit the knots and blend edges exactly
        t = np.concatenate([t, knots, knots + 0.05, knots - 0.05])
    x, xd = ref.evaluate(t)
    cx, cxd = compiled(ref, t)
    bx, bxd = phase_rounding(ref, t)
    assert np.all(np.abs(cx - x) <= 1e-14 + 1e-14 * np.abs(x) + bx)
    assert np.all(np.abs(cxd - xd) <= 1e-14 + 1e-14 * np.abs(xd) + bxd)


def test_compiled_runs_without_jit(tmp_path: Path) -> None:
    code = (
        "import numpy as np\n"
        "from coopmanip.sim.reference import *\n"
        "r = Sinusoid((1, 2, 3), (0.5, 1, 2), offset=(1, 0, 0)) + PiecewiseLinear("
        "[0, 1, 2], [[0, 0, 0], [1, 2, 3], [0, 1, 0]], smoothing=0.5) + Constant((1, 1, 1))\n"
        "out = np.empty(6)\n"
        "a = reference_anchors(r.to_arrays()[0])\n"
        "for t in np.linspace(-1, 3, 401):\n"
        "    eval_reference(*r.to_arrays(), float(t), out, a)\n"
        "    x, xd = r.evaluate(t)\n"
        "    assert np.allclose(out, np.concatenate([x, xd]), rtol=1e-14, atol=1e-14)\n"
        "print('ok')\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_to_arrays_layout() -> None:
    a = PiecewiseLinear([0.0, 1.0], [[0, 0, 0], [1, 1, 1]], smoothing=0.2)
    b = PiecewiseLinear([0.0, 2.0, 3.0], [[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    s = Sinusoid((1, 2, 3), (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (7, 8, 9))
    ref = a + (Constant((1, 2, 3)) + s) + b
    terms, table_t, table_x = ref.to_arrays()
    assert terms.dtype == np.float64 and terms.shape == (5, TERM_WIDTH)
    np.testing.assert_array_equal(
        terms[:, 0], [KIND_PWL, KIND_CONSTANT, KIND_CONSTANT, KIND_SINUSOID, KIND_PWL]
    )
    np.testing.assert_array_equal(terms[0, 1:4], [0, 2, 0.2])
    np.testing.assert_array_equal(terms[4, 1:4], [2, 3, 0.0])
    np.testing.assert_array_equal(terms[2, 1:4], [7, 8, 9])  # the sinusoid's offset
    np.testing.assert_array_equal(terms[3, 1:10], [1, 2, 3, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    np.testing.assert_array_equal(table_t, [0, 1, 0, 2, 3])
    assert table_x.shape == (5, 3) and table_x.dtype == np.float64
    # no tables: fixed-type dummies
    terms, table_t, table_x = Constant((1, 2, 3)).to_arrays()
    assert terms.shape == (1, TERM_WIDTH)
    assert table_t.shape == (1,) and table_x.shape == (1, 3)
    assert table_t.dtype == np.float64 and table_x.dtype == np.float64


# ------------------------------------------------------------------------------------
# semantics
# ------------------------------------------------------------------------------------


@SETTINGS
@given(parts=st.lists(elementary, min_size=1, max_size=4), ts=st.lists(times, max_size=10))
def test_sum_equals_sum_of_parts(parts: list[Reference], ts: list[float]) -> None:
    t = np.array(ts)
    total = Sum(tuple(parts))
    x, xd = total.evaluate(t)
    ex = sum(p.evaluate(t)[0] for p in parts)
    exd = sum(p.evaluate(t)[1] for p in parts)
    np.testing.assert_allclose(x, ex, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(xd, exd, rtol=1e-13, atol=1e-13)
    assert sum(parts) == (parts[0] if len(parts) == 1 else Sum(tuple(parts)))


def test_sinusoid_and_constant_values() -> None:
    s = Sinusoid((1.0, 2.0, 0.5), (0.5, 0.25, 1.0), (0.1, 0.0, -0.3), (0.2, 0.0, 1.0))
    t = 0.7
    x, xd = s.evaluate(t)
    w = 2 * np.pi * np.array([0.5, 0.25, 1.0])
    arg = w * t + np.array([0.1, 0.0, -0.3])
    np.testing.assert_allclose(x, [0.2, 0.0, 1.0] + np.array([1.0, 2.0, 0.5]) * np.sin(arg))
    np.testing.assert_allclose(xd, np.array([1.0, 2.0, 0.5]) * w * np.cos(arg))
    x, xd = Constant((1.0, -2.0, 0.5)).evaluate(np.array([0.0, 3.0]))
    assert x.shape == (2, 3) and xd.shape == (2, 3)
    np.testing.assert_array_equal(x, [[1.0, -2.0, 0.5]] * 2)
    np.testing.assert_array_equal(xd, np.zeros((2, 3)))


@SETTINGS
@given(ref=pwls())
def test_pwl_interpolates_knots_and_holds_ends(ref: PiecewiseLinear) -> None:
    plain = PiecewiseLinear(ref.times, ref.values)
    x, _ = plain.evaluate(ref.times)
    np.testing.assert_array_equal(x, ref.values)
    pad = ref.smoothing + 1.0
    x, xd = ref.evaluate(np.array([ref.times[0] - pad, ref.times[0] - 0.5 * pad - 1.0]))
    np.testing.assert_array_equal(x, [ref.values[0]] * 2)
    np.testing.assert_array_equal(xd, np.zeros((2, 3)))
    x, xd = ref.evaluate(np.array([ref.times[-1] + pad, ref.times[-1] + 100.0]))
    np.testing.assert_array_equal(x, [ref.values[-1]] * 2)
    np.testing.assert_array_equal(xd, np.zeros((2, 3)))
    # mid-segment points of the plain interpolant
    if ref.times.size > 1:
        tm = 0.5 * (ref.times[1:] + ref.times[:-1])
        xm, _ = plain.evaluate(tm)
        np.testing.assert_allclose(xm, 0.5 * (ref.values[1:] + ref.values[:-1]), atol=1e-14)


def test_evaluate_shapes() -> None:
    ref = Constant((1, 2, 3)) + Sinusoid((1, 1, 1), (1, 1, 1))
    x, xd = ref.evaluate(0.5)
    assert x.shape == (3,) and xd.shape == (3,)
    x, xd = ref.evaluate(np.linspace(0, 1, 7))
    assert x.shape == (7, 3) and xd.shape == (7, 3)
    with pytest.raises(ValueError, match="1-D"):
        ref.evaluate(np.zeros((2, 2)))


@SETTINGS
@given(ref=references, t0=times, dt=st.floats(0.0, 5.0))
def test_bound_xdot_is_an_upper_bound(ref: Reference, t0: float, dt: float) -> None:
    b = bound_xdot(ref, t0, t0 + dt)
    _, xd = ref.evaluate(np.linspace(t0, t0 + dt, 201))
    assert np.linalg.norm(xd, axis=1).max() <= b * (1 + 1e-12) + 1e-12


def test_bound_xdot_values() -> None:
    s = Sinusoid((1.0, 2.0, 0.0), (0.5, 0.25, 3.0))
    assert bound_xdot(s, 0.0, 10.0) == pytest.approx(np.hypot(np.pi, np.pi))
    p = PiecewiseLinear([0.0, 1.0, 2.0, 3.0], [[0, 0, 0], [3, 4, 0], [3, 4, 0], [3, 4, 10]])
    assert bound_xdot(p, 0.0, 1.0) == pytest.approx(5.0)
    assert bound_xdot(p, 1.2, 1.8) == pytest.approx(0.0)
    assert bound_xdot(p, 0.0, 3.0) == pytest.approx(10.0)
    assert bound_xdot(p, 5.0, 9.0) == 0.0
    assert bound_xdot(Constant((1, 2, 3)), 0.0, 1.0) == 0.0
    assert bound_xdot(s + p, 0.0, 0.5) <= np.hypot(np.pi, np.pi) + 5.0 + 1e-12
    with pytest.raises(ValueError, match="t0 <= t1"):
        bound_xdot(s, 1.0, 0.0)


# ------------------------------------------------------------------------------------
# validation, CSV and dictionaries
# ------------------------------------------------------------------------------------


def test_constructor_validation() -> None:
    with pytest.raises(ReferenceError, match="value: expected 3 numbers, got 2"):
        Constant((1.0, 2.0))  # type: ignore[arg-type]
    with pytest.raises(ReferenceError, match=r"amplitude\[1\]: expected a finite number"):
        Sinusoid((1.0, float("nan"), 0.0), (1.0, 1.0, 1.0))
    with pytest.raises(ReferenceError, match="frequency_hz"):
        Sinusoid((1.0, 1.0, 1.0), (1.0, -1.0, 1.0))
    with pytest.raises(ReferenceError, match=r"times\[2\]: times must be strictly increasing"):
        PiecewiseLinear([0.0, 1.0, 1.0], np.zeros((3, 3)))
    with pytest.raises(ReferenceError, match="values: expected shape"):
        PiecewiseLinear([0.0, 1.0], np.zeros((2, 2)))
    with pytest.raises(ReferenceError, match="smoothing: must not exceed"):
        PiecewiseLinear([0.0, 1.0, 1.5], np.zeros((3, 3)), smoothing=0.6)
    with pytest.raises(ReferenceError, match="smoothing"):
        PiecewiseLinear([0.0, 1.0], np.zeros((2, 3)), smoothing=-0.1)
    # a nominal spacing shortened by rounding is accepted as the smoothing width
    PiecewiseLinear([0.0, 0.1, 0.2, 0.3], np.zeros((4, 3)), smoothing=0.1)
    with pytest.raises(ReferenceError, match="at least one"):
        Sum(())
    assert issubclass(ReferenceError, ValueError)


def test_pwl_is_immutable_and_hashable() -> None:
    a = PiecewiseLinear([0.0, 1.0], [[0, 0, 0], [1, 1, 1]])
    with pytest.raises(ValueError):
        a.times[0] = 5.0
    b = PiecewiseLinear(np.array([0.0, 1.0]), np.array([[0, 0, 0], [1, 1, 1]]))
    assert a == b and hash(a) == hash(b)
    assert a != PiecewiseLinear([0.0, 1.0], [[0, 0, 0], [1, 1, 1]], smoothing=0.5)


@SETTINGS
@given(ref=pwls(), header=st.booleans())
def test_csv_round_trip(
    tmp_path_factory: pytest.TempPathFactory, ref: PiecewiseLinear, header: bool
) -> None:
    path = tmp_path_factory.mktemp("csv") / "ref.csv"
    ref.to_csv(path, header=header)
    back = read_reference_csv(path, smoothing=ref.smoothing)
    assert back == ref


def test_csv_comments_and_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    path.write_text("# my reference\nt, vx, vy, omega\n\n0, 0, 0, 0\n 1.5 ,1,2, 3\n")
    ref = read_reference_csv(path)
    np.testing.assert_array_equal(ref.times, [0.0, 1.5])
    np.testing.assert_array_equal(ref.values, [[0, 0, 0], [1, 2, 3]])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,vx,vy,omega\n0,0,0,0\n1,0,0\n", r"line 3: expected 4 columns"),
        ("0,0,0,0\n1,0,abc,0\n", r"line 2: column vy: cannot parse 'abc'"),
        ("0,0,0,0\n1,0,inf,0\n", r"line 2: column vy: expected a finite number"),
        ("0,0,0,0\n\n1,0,0,0\n1,1,1,1\n", r"line 4: times must be strictly increasing"),
        ("t,vx,vy,omega\n0,0,0,0\nt,vx,vy,omega\n", r"line 3: column t: cannot parse"),
        ("time,v\n0,0,0,0\n", r"line 1: header has 2 columns"),
        ("t,vx,vy,omega\n", r"no data rows"),
    ],
)
def test_bad_csv_names_file_and_line(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ReferenceError, match=match) as info:
        read_reference_csv(path)
    assert str(path) in str(info.value)


@SETTINGS
@given(ref=references)
def test_dict_round_trip(ref: Reference) -> None:
    d = reference_to_dict(ref)
    back = reference_from_dict(d)
    assert back == ref
    assert reference_to_dict(back) == d


def test_dict_forms_and_defaults(tmp_path: Path) -> None:
    s = reference_from_dict({"type": "sinusoid", "amplitude": [1, 2, 3], "frequency_hz": [1, 1, 1]})
    assert s == Sinusoid((1, 2, 3), (1, 1, 1), (0, 0, 0), (0, 0, 0))
    csv = tmp_path / "table.csv"
    PiecewiseLinear([0.0, 2.0], [[0, 0, 0], [1, 0, 0]]).to_csv(csv)
    t1 = reference_from_dict(
        {"type": "table", "csv": "table.csv", "smoothing": 0.5}, base_dir=tmp_path
    )
    t2 = reference_from_dict({"type": "table", "csv": str(csv), "smoothing": 0.5})
    assert t1 == t2 == PiecewiseLinear([0.0, 2.0], [[0, 0, 0], [1, 0, 0]], smoothing=0.5)
    # the resolved form is inline
    assert reference_to_dict(t1)["times"] == [0.0, 2.0]


@pytest.mark.parametrize(
    ("d", "match"),
    [
        (
            {
                "type": "sum",
                "terms": [
                    {"type": "constant", "value": [0, 0, 0]},
                    {"type": "sinusoid", "amplitude": [1, 2], "frequency_hz": [1, 1, 1]},
                ],
            },
            r"^reference\.terms\[1\]\.amplitude: expected 3 numbers, got 2$",
        ),
        ({"type": "ramp"}, r"^reference\.type: unknown type 'ramp'; allowed: 'constant', "),
        ({"value": [0, 0, 0]}, r"^reference\.type: missing; allowed: 'constant'"),
        (
            {"type": "constant", "value": [0, 0, 0], "vlaue": 1},
            r"^reference: unknown key 'vlaue' for type 'constant'; allowed keys: type, value$",
        ),
        ({"type": "constant"}, r"^reference\.value: missing"),
        (
            {"type": "constant", "value": [0, float("inf"), 0]},
            r"^reference\.value\[1\]: expected a finite number, got inf",
        ),
        ({"type": "constant", "value": [0, True, 0]}, r"^reference\.value\[1\]: expected a finite"),
        ({"type": "constant", "value": "0 0 0"}, r"^reference\.value: expected 3 numbers, got str"),
        ({"type": "sinusoid", "amplitude": [1, 1, 1]}, r"^reference\.frequency_hz: missing"),
        (
            {"type": "sinusoid", "amplitude": [1, 1, 1], "frequency_hz": [1, -1, 1]},
            r"^reference\.frequency_hz\[1\]: expected a number >= 0",
        ),
        ({"type": "table", "times": [0, 1]}, r"^reference\.values: missing"),
        (
            {"type": "table", "times": [0, 1], "values": [[0, 0, 0]]},
            r"^reference\.values: expected 2 rows",
        ),
        (
            {"type": "table", "times": [0, 1], "values": [[0, 0, 0], [0, 0]]},
            r"^reference\.values\[1\]: expected 3 numbers, got 2",
        ),
        (
            {"type": "table", "times": [0, 0], "values": [[0, 0, 0], [0, 0, 0]]},
            r"^reference\.times\[1\]: times must be strictly increasing",
        ),
        (
            {"type": "table", "times": [0, 1], "values": [[0, 0, 0]] * 2, "smoothing": 2.0},
            r"^reference\.smoothing: must not exceed",
        ),
        ({"type": "table", "csv": "x.csv", "times": [0]}, r"^reference\.times: give either"),
        ({"type": "table", "csv": "/nonexistent/x.csv"}, r"^reference\.csv: file not found"),
        ({"type": "table"}, r"^reference: type 'table' needs either 'csv'"),
        ({"type": "sum", "terms": []}, r"^reference\.terms: expected at least one"),
        ({"type": "sum", "terms": [[1, 2]]}, r"^reference\.terms\[0\]: expected a table"),
        ([1, 2], r"^reference: expected a table"),
    ],
)
def test_dict_errors_name_the_field(d: object, match: str) -> None:
    with pytest.raises(ReferenceError, match=match):
        reference_from_dict(d)  # type: ignore[arg-type]


def test_dict_error_prefix_and_csv_line(tmp_path: Path) -> None:
    with pytest.raises(ReferenceError, match=r"^scenario\.reference\.value: expected 3"):
        reference_from_dict({"type": "constant", "value": [1]}, prefix="scenario.reference")
    (tmp_path / "bad.csv").write_text("0,0,0,0\n1,0,0\n")
    with pytest.raises(ReferenceError, match=r"^reference\.csv: .*bad\.csv: line 2: expected 4"):
        reference_from_dict({"type": "table", "csv": "bad.csv"}, base_dir=tmp_path)
