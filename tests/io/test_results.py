"""Run-directory schema: round trips, validation, and every corruption case."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from builders import rot, synthetic_run
from coopmanip.results import (
    ESTIMATOR_ARRAYS,
    METRICS_FILE,
    OPTIONAL_ARRAYS,
    REQUIRED_ARRAYS,
    SCENARIO_FILE,
    SCHEMA_DOC,
    TRAJECTORY_FILE,
    RunFormatError,
    RunResult,
    load_run,
    save_run,
    to_jsonable,
)


def make_run(K: int = 101, n: int = 4, dt: float = 0.01, optional: bool = False) -> RunResult:
    """A load translating and rotating at constant rates; contacts on the rectangle."""
    run = synthetic_run(
        n,
        dt=dt,
        K=K,
        t0=1.0,
        v=(0.3, -0.2),
        omega=0.4,
        p0=(1.0, 2.0),
        theta0=0.2,
        ref_error=(0.01, 0.01, -0.01),
        t_control=1.5 if optional else None,
        phase=30 if optional else None,
        estimates=optional,
        all_fields=optional,
        seed=12345,
    )
    if optional:
        run.m_hat[:10] = np.nan  # not estimated yet
    return run


# ----------------------------------------------------------------------------------------
# schema bookkeeping
# ----------------------------------------------------------------------------------------


def test_fields_match_schema_and_doc():
    names = [f.name for f in dataclasses.fields(RunResult)]
    schema = list(REQUIRED_ARRAYS) + list(OPTIONAL_ARRAYS)
    assert names[: len(schema)] == schema
    assert names[len(schema) :] == ["directory", "scenario_text", "metrics", "extras"]
    for name in schema:
        assert f"| `{name}` |" in SCHEMA_DOC
    assert "| array | shape | dtype | unit | required | meaning |" in SCHEMA_DOC
    assert "| `contacts` | (K, n, 2) | float | m | yes |" in SCHEMA_DOC
    assert set(ESTIMATOR_ARRAYS) <= set(OPTIONAL_ARRAYS)


def test_derived_quantities_match_geometry():
    run = make_run()
    assert (run.K, run.n) == (101, 4)
    np.testing.assert_allclose(run.e, np.tile([0.01, 0.01, -0.01], (run.K, 1)), atol=1e-12)
    np.testing.assert_allclose(run.e_norm, math.sqrt(3) * 0.01, rtol=1e-9)
    # z_C = p_G - p_C rotates with the load: R(theta) * (body centroid of contacts)
    zc_body = run.contacts_body.mean(axis=0)
    expected = np.einsum("kab,b->ka", rot(run.theta), zc_body)
    np.testing.assert_allclose(run.z_C_true, expected, atol=1e-12)
    assert np.linalg.norm(zc_body) > 0.1  # CoM is not the contacts' centroid
    np.testing.assert_allclose(run.z_i_true.sum(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(
        run.outline_world(3), run.p_C[3] + run.outline_body @ rot(run.theta[3]).T
    )
    # stored truths win over the computed ones
    run.z_C = np.zeros((run.K, 2))
    assert not run.z_C_true.any()
    assert run.control_start is None and not run.has_estimates


# ----------------------------------------------------------------------------------------
# round trips
# ----------------------------------------------------------------------------------------


def test_round_trip_required_only(tmp_path):
    run = make_run()
    out = save_run(tmp_path / "a" / "b", run)
    assert out == tmp_path / "a" / "b"
    assert (out / TRAJECTORY_FILE).is_file()
    assert not (out / SCENARIO_FILE).exists() and not (out / METRICS_FILE).exists()
    back = load_run(out)
    assert back.equals(run)
    for name in OPTIONAL_ARRAYS:
        if name != "schema_version":
            assert getattr(back, name) is None, name
    assert back.scenario_text is None and back.metrics is None and back.extras == {}
    assert back.directory == out
    assert sorted(p.name for p in out.iterdir()) == [TRAJECTORY_FILE]  # no temp files


def test_round_trip_everything(tmp_path):
    run = make_run(optional=True)
    text = 'name = "x"\n[load]\nmass = 50.0\n'
    metrics = {"a": 1.5, "b": float("nan"), "c": [np.float64(2.0), None], "d": np.int64(3)}
    save_run(tmp_path, run, scenario_text=text, metrics=metrics)
    back = load_run(tmp_path)
    assert back.equals(run)
    assert back.scenario_text == text
    assert back.metrics == {"a": 1.5, "b": None, "c": [2.0, None], "d": 3}
    assert back.phase.dtype.kind == "i" and back.edges.dtype.kind == "i"
    assert back.saturated.dtype == np.bool_
    assert np.isnan(back.m_hat[:10]).all()
    assert back.t_control == 1.5 and back.log_every == 10 and back.seed == 12345
    assert isinstance(back.mass, float) and isinstance(back.seed, int)
    np.testing.assert_array_equal(back.extras["debug_counter"], np.arange(run.K))
    assert back.has_estimates and back.control_start == 1.5


def test_save_dict_and_overwrite(tmp_path):
    run = make_run(optional=True)
    arrays = run.arrays() | {"engine_extra": np.ones((run.K, 2))}
    save_run(tmp_path, arrays, scenario_text="a = 1\n")
    first = load_run(tmp_path)
    assert set(first.extras) == {"engine_extra"}
    # overwrite with a different run: files are replaced, the untouched scenario stays
    smaller = make_run(K=11, n=3)
    save_run(tmp_path, smaller, metrics={"x": 1})
    back = load_run(tmp_path)
    assert back.equals(smaller) and back.scenario_text == "a = 1\n" and back.metrics == {"x": 1}
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_from_dict_strict_and_lists():
    run = make_run(K=5, n=2)
    data = {k: v.tolist() for k, v in run.arrays().items()}
    back = RunResult.from_dict(data).validate()
    assert back.equals(run)
    with pytest.raises(RunFormatError, match="unknown run field.*'m_hats'"):
        RunResult.from_dict(data | {"m_hats": [1]})
    assert "m_hats" in RunResult.from_arrays(data | {"m_hats": [1]}).extras
    with pytest.raises(RunFormatError, match=r"missing required array 'forces' \(K, n, 2\)"):
        RunResult.from_dict({k: v for k, v in data.items() if k != "forces"})


def test_save_rejects_invalid(tmp_path):
    run = make_run()
    run.forces = run.forces[:, :, :1]
    with pytest.raises(RunFormatError, match="'forces'.*expected \\(K, n, 2\\)"):
        save_run(tmp_path / "x", run)
    assert not (tmp_path / "x" / TRAJECTORY_FILE).exists()


@settings(max_examples=15, deadline=None)
@given(
    K=st.integers(1, 30),
    n=st.integers(1, 6),
    optional=st.booleans(),
    t_control=st.one_of(st.none(), st.just(float("nan")), st.floats(0, 10)),
)
def test_round_trip_property(K, n, optional, t_control):
    run = make_run(K=K, n=n, optional=optional and K > 10)
    run.t_control = t_control
    with tempfile.TemporaryDirectory() as d:
        back = load_run(save_run(d, run))
    assert back.equals(run)
    if t_control is None:
        assert back.t_control is None
    elif math.isnan(t_control):
        assert math.isnan(back.t_control) and back.control_start is None


# ----------------------------------------------------------------------------------------
# validation messages
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "value", "pattern"),
    [
        (
            "forces",
            np.zeros((101, 4, 3)),
            r"'forces' has shape \(101, 4, 3\), expected \(K, n, 2\)",
        ),
        ("torques", np.zeros((101,)), r"'torques' has shape \(101,\), expected \(K, n\)"),
        ("v_C", np.zeros((100, 2)), r"'v_C' has shape \(100, 2\), expected \(K, 2\) = \(101, 2\)"),
        ("m_hat", np.zeros((101, 5)), r"'m_hat'.*expected \(K, n\) = \(101, 4\)"),
        ("G_hat", np.zeros((101, 3, 2)), r"'G_hat'.*expected \(K, 3, 3\)"),
        ("edges", np.zeros((3, 2)), r"'edges' has dtype float64, expected an integer"),
        ("edges", np.array([[0, 4]]), r"'edges'.*outside \[0, n\)"),
        ("edges", np.array([[1, 1]]), r"'edges'.*self-loop"),
        ("phase", np.zeros((101, 4)), r"'phase' has dtype float64"),
        ("saturated", np.zeros((101, 4), int), r"'saturated'.*expected dtype bool"),
        ("omega", np.full(101, np.inf), r"'omega' holds non-finite values"),
        ("forces", np.full((101, 4, 2), np.nan), r"'forces' holds non-finite values"),
        ("m_hat", np.full((101, 4), np.inf), r"'m_hat' holds infinite values"),
        ("t", np.zeros(101), r"'t' must be strictly increasing"),
        ("outline_body", np.zeros((2, 2)), r"'outline_body'.*polygon"),
        ("mass", -1.0, r"'mass' must be > 0"),
        ("inertia", float("nan"), r"'inertia' must be finite"),
        ("mass", np.ones(2), r"scalar 'mass' has shape \(2,\), expected \(\)"),
        ("log_every", 2.5, r"'log_every' must be an integer"),
        ("dt", 0.0, r"'dt' must be > 0"),
        ("t_control", float("inf"), r"'t_control' must be finite"),
        ("schema_version", 2, r"unsupported schema_version 2"),
        ("contacts", "abc", r"'contacts'"),
    ],
)
def test_validate_names_array_and_shape(name, value, pattern):
    run = make_run()
    setattr(run, name, value)
    run.__post_init__()
    with pytest.raises(RunFormatError, match=pattern) as info:
        run.validate()
    assert "\n" not in str(info.value)


def test_validate_accepts_nan_in_estimates_and_t_control():
    run = make_run(optional=True)
    run.omega_hat[:] = np.nan
    run.t_control = float("nan")
    run.validate()


# ----------------------------------------------------------------------------------------
# corrupt run directories -> RunFormatError naming the path
# ----------------------------------------------------------------------------------------


def _rewrite_npz(path: Path, **changes):
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _expect_error(directory, named: Path, *patterns: str) -> str:
    with pytest.raises(RunFormatError) as info:
        load_run(directory)
    msg = str(info.value)
    assert str(named) in msg
    assert "\n" not in msg
    for pattern in patterns:
        assert pattern in msg, msg
    assert info.value.__cause__ is None  # no numpy/zipfile traceback attached
    return msg


def test_missing_directory(tmp_path):
    _expect_error(tmp_path / "nope", tmp_path / "nope", "does not exist")


def test_directory_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    _expect_error(f, f, "not a directory")


def test_missing_trajectory(tmp_path):
    _expect_error(tmp_path, tmp_path / TRAJECTORY_FILE, "missing")


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.95])
def test_truncated_npz(tmp_path, keep):
    save_run(tmp_path, make_run(optional=True))
    path = tmp_path / TRAJECTORY_FILE
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    _expect_error(tmp_path, path, "npz")


def test_garbage_and_empty_npz(tmp_path):
    path = tmp_path / TRAJECTORY_FILE
    path.write_bytes(b"this is not a zip file at all")
    _expect_error(tmp_path, path, "not a readable .npz archive")
    path.write_bytes(b"")
    _expect_error(tmp_path, path, "npz")
    with open(path, "wb") as fh:
        np.save(fh, np.zeros(3))
    _expect_error(tmp_path, path, ".npy")


def test_corrupt_member_crc(tmp_path):
    save_run(tmp_path, make_run())
    path = tmp_path / TRAJECTORY_FILE
    buf = io.BytesIO()
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(buf, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
    data = bytearray(buf.getvalue())
    i = data.index(b"\x93NUMPY") + 200  # flip bytes inside the first array's data
    data[i : i + 8] = b"\xff" * 8
    path.write_bytes(bytes(data))
    _expect_error(tmp_path, path, "corrupt")


def test_missing_required_array(tmp_path):
    save_run(tmp_path, make_run())
    path = tmp_path / TRAJECTORY_FILE
    _rewrite_npz(path, forces=None, torques=None)
    _expect_error(tmp_path, path, "missing required arrays 'forces' (K, n, 2), 'torques' (K, n)")


def test_wrong_shape_in_file(tmp_path):
    run = make_run()
    save_run(tmp_path, run)
    path = tmp_path / TRAJECTORY_FILE
    _rewrite_npz(path, contacts=np.zeros((run.K, run.n, 3)))
    _expect_error(tmp_path, path, "'contacts'", "(K, n, 2)", f"({run.K}, {run.n}, 2)")


def test_wrong_optional_shape_and_object_array(tmp_path):
    run = make_run()
    save_run(tmp_path, run)
    path = tmp_path / TRAJECTORY_FILE
    _rewrite_npz(path, z_i_hat=np.zeros((run.K, 2)))
    _expect_error(tmp_path, path, "'z_i_hat'", "(K, n, 2)")
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["seed"] = np.array([{"a": 1}], dtype=object)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    _expect_error(tmp_path, path, "seed")


def test_bad_schema_version_and_nan(tmp_path):
    save_run(tmp_path, make_run())
    path = tmp_path / TRAJECTORY_FILE
    _rewrite_npz(path, schema_version=np.asarray(7))
    _expect_error(tmp_path, path, "unsupported schema_version 7")
    _rewrite_npz(path, schema_version=np.asarray(1), theta=np.full(101, np.nan))
    _expect_error(tmp_path, path, "'theta' holds non-finite values")


def test_corrupt_metrics_and_scenario(tmp_path):
    save_run(tmp_path, make_run(), scenario_text="a = 1\n", metrics={"x": 1})
    (tmp_path / METRICS_FILE).write_text("{not json")
    _expect_error(tmp_path, tmp_path / METRICS_FILE, "invalid JSON")
    (tmp_path / METRICS_FILE).write_text("{}")
    (tmp_path / SCENARIO_FILE).write_bytes(b"\xff\xfe\xfa")
    _expect_error(tmp_path, tmp_path / SCENARIO_FILE, "unreadable")


def test_to_jsonable():
    value = {"a": np.float32(1.5), "b": np.array([1.0, np.nan]), "c": (np.inf, 2), 3: True}
    out = to_jsonable(value)
    assert out == {"a": 1.5, "b": [1.0, None], "c": [None, 2], "3": True}
    json.dumps(out, allow_nan=False)
    with pytest.raises(TypeError):
        to_jsonable(object())
