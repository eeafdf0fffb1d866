"""MuJoCo physics backend (``coopmanip.sim.mujoco_backend``, ``coopmanip.sim.mjcf``).

Tests that need MuJoCo skip without it (``pytest.importorskip("mujoco")``); the schema and
MJCF-text tests run everywhere.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import typing

import numpy as np
import pytest

from builders import preset_spec, run_preset
from coopmanip.errors import ScenarioError
from coopmanip.runner import mujoco_options, scenario_mjcf
from coopmanip.scenario.build import build_load
from coopmanip.scenario.loader import load_scenario
from coopmanip.scenario.models import Controller
from coopmanip.sim.mjcf import MujocoOptions, load_mjcf

#: the presets run the estimator then the robust law; these tests drive the partial law
PARTIAL = 'controller.type="partial"'

MJ = ['physics.engine="mujoco"']
CTRL = Controller.model_fields


def _mujoco():
    return pytest.importorskip("mujoco")


def _err(a, b) -> float:
    """Max |difference| of v_C and omega between two runs' arrays."""
    return float(max(np.max(np.abs(a["v_C"] - b["v_C"])), np.max(np.abs(a["omega"] - b["omega"]))))


@functools.cache
def _spec(preset: str, duration: float):
    return preset_spec(preset, [PARTIAL, f"duration={duration}"])


@functools.cache
def _builtin(preset: str, duration: float):
    from coopmanip.sim.engine import simulate

    arrays, completed = simulate(_spec(preset, duration))
    assert completed
    return arrays


def _run(overrides: list[str], preset: str = "paper-n4"):
    return run_preset(preset, [PARTIAL, *overrides])


def _error(run, t_from: float, t_to: float = math.inf) -> np.ndarray:
    """Max |e| per component [v_Cx, v_Cy, omega] over t_from <= t < t_to (true error)."""
    sel = (run.t >= t_from - 1e-9) & (run.t < t_to - 1e-9)
    e = np.column_stack([run.v_C_ref - run.v_C, run.omega_ref - run.omega])[sel]
    return np.max(np.abs(e), axis=0)


# ----------------------------------------------------------------------------------------
# scenario schema (no MuJoCo needed)
# ----------------------------------------------------------------------------------------


def test_schema_defaults_and_engine_choice():
    typed = load_scenario("paper-n4", [PARTIAL])
    s = typed.as_dict()
    assert s["physics"]["engine"] == "builtin"
    mj = s["physics"]["mujoco"]
    assert mj["integrator"] == "RK4" and mj["apply"] == "xfrc" and mj["actuator_lag"] == 0.0
    assert mj["friction"] == {
        "model": "joint",
        "coulomb": 0.0,
        "coulomb_rot": 0.0,
        "viscous": 0.0,
        "viscous_rot": 0.0,
    }
    assert mj["payload_change"] == {}
    assert load_scenario("paper-n4", [PARTIAL, *MJ]).physics.engine == "mujoco"
    assert mujoco_options(typed) == MujocoOptions()


@pytest.mark.parametrize(
    "override, field",
    [
        ("physics.mujoco.friction.viscous=3", "physics.mujoco.friction.viscous"),
        ("physics.mujoco.actuator_lag=0.1", "physics.mujoco.actuator_lag"),
        ('physics.mujoco.integrator="Euler"', "physics.mujoco.integrator"),
        ("physics.mujoco.payload_change.time=1", "physics.mujoco.payload_change.time"),
    ],
)
def test_mujoco_options_need_mujoco_engine(override, field):
    with pytest.raises(ScenarioError) as exc:
        load_scenario("paper-n4", [PARTIAL, override])
    assert exc.value.field == field
    assert "physics.engine = 'mujoco'" in str(exc.value)


@pytest.mark.parametrize(
    "overrides, field",
    [
        (['physics.engine="bullet"'], "physics.engine"),
        (['physics.mujoco.integrator="RK45"'], "physics.mujoco.integrator"),
        (['physics.mujoco.apply="magic"'], "physics.mujoco.apply"),
        (["physics.mujoco.friction.viscous=-1"], "physics.mujoco.friction.viscous"),
        (['physics.mujoco.friction.model="contact"'], "physics.mujoco.friction.model"),
        (["physics.mujoco.friction.stiction=1"], "physics.mujoco.friction.stiction"),
        (["physics.mujoco.actuator_lag=-0.1"], "physics.mujoco.actuator_lag"),
        (["physics.mujoco.actuator_lag=[0.1, 0.2]"], "physics.mujoco.actuator_lag"),
        (["physics.mujoco.actuator_lag=[0.1, 0.2, -1, 0]"], "physics.mujoco.actuator_lag[2]"),
        (["physics.mujoco.payload_change.mass=60"], "physics.mujoco.payload_change.time"),
        (["physics.mujoco.payload_change.time=5"], "physics.mujoco.payload_change"),
        (
            ["physics.mujoco.payload_change.time=500", "physics.mujoco.payload_change.mass=1"],
            "physics.mujoco.payload_change.time",
        ),
        (
            ["physics.mujoco.payload_change.time=5", "physics.mujoco.payload_change.mass=0"],
            "physics.mujoco.payload_change.mass",
        ),
    ],
)
def test_mujoco_options_validated(overrides, field):
    with pytest.raises(ScenarioError) as exc:
        load_scenario("paper-n4", [PARTIAL, *MJ, *overrides])
    assert exc.value.field == field


def test_mujoco_options_per_robot_lag_and_payload():
    s = load_scenario(
        "paper-n4",
        MJ
        + [
            "physics.mujoco.actuator_lag=[0.1, 0, 0.2, 0.05]",
            "physics.mujoco.payload_change.time=3",
            "physics.mujoco.payload_change.inertia=100",
            "physics.mujoco.friction.coulomb=2",
        ],
    )
    o = mujoco_options(s)
    np.testing.assert_array_equal(o.lag(4), [0.1, 0.0, 0.2, 0.05])
    assert o.payload_time == 3.0 and o.payload_inertia == 100.0 and o.payload_mass is None
    assert o.coulomb == 2.0 and o.has_payload_change


def test_mjcf_text_without_mujoco(monkeypatch):
    """Generating the model needs no MuJoCo; running one gives a clear error without it."""
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco -> ImportError
    s = load_scenario("paper-n4", [PARTIAL])
    xml = scenario_mjcf(s)
    assert 'mass="50.0"' in xml and 'diaginertia="43.455 43.455 86.91"' in xml
    assert xml.index('name="load_x"') < xml.index('name="load_y"') < xml.index("load_theta")
    from coopmanip.sim.mujoco_backend import simulate_mujoco

    with pytest.raises(ScenarioError, match="pip install"):
        simulate_mujoco(_spec("paper-n4", 1.0))


# ----------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------


def test_export_mjcf_cli_loads_with_mass_and_inertia(tmp_path, capsys):
    mujoco = _mujoco()
    from coopmanip.cli import main

    out = tmp_path / "load.xml"
    assert main(["export-mjcf", "paper-n10", "-o", str(out), "--set", "load.mass=42"]) == 0
    assert "wrote" in capsys.readouterr().out
    m = mujoco.MjModel.from_xml_path(str(out))
    s = load_scenario("paper-n10", [PARTIAL, "load.mass=42"])
    load = build_load(s).model
    b = m.body("load").id
    assert m.body_mass[b] == pytest.approx(42.0, rel=1e-12)
    assert m.body_inertia[b][2] == pytest.approx(s.load.inertia, rel=1e-12)
    np.testing.assert_allclose(m.body_ipos[b], 0.0, atol=1e-12)  # CoM at the body origin
    assert [m.joint(i).name for i in range(m.njnt)] == ["load_x", "load_y", "load_theta"]
    assert (m.nq, m.nv, m.nu) == (3, 3, 0)
    for i in range(load.n):
        np.testing.assert_allclose(m.site(f"contact_{i}").pos[:2], load.contacts_body[i])
    # user errors are one line, exit 2
    assert main(["export-mjcf", "no-such-preset", "-o", str(out)]) == 2


@pytest.mark.parametrize("shape", ["polygon", "disk"])
def test_export_other_shapes_compile(tmp_path, shape):
    mujoco = _mujoco()
    from coopmanip.sim.mjcf import export_mjcf

    if shape == "polygon":  # non-convex: split into convex triangles
        over = ['load.shape="polygon"', "load.vertices=[[0,0],[2,0],[2,2],[1,1],[0,2]]"]
    else:
        over = ['load.shape="disk"', "load.radius=0.7", "load.com=[0.1, 0.0]"]
    raw = {
        "duration": 1.0,
        "load": {"mass": 10.0},
        "team": {"n": 4},
        "physics": {"engine": "mujoco", "mujoco": {"apply": "actuators", "actuator_lag": 0.1}},
    }
    from coopmanip.scenario.loader import apply_overrides, resolve_table

    s = resolve_table(apply_overrides(raw, over))
    p = export_mjcf(scenario_mjcf(s), tmp_path / f"{shape}.xml")
    m = mujoco.MjModel.from_xml_path(str(p))
    assert m.body_mass[m.body("load").id] == pytest.approx(10.0)
    assert m.nu == 12 and m.na == 12  # 3 lagged actuators per robot
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    if shape == "polygon":
        assert m.ngeom == 1 + 3  # floor + 3 triangles
        pts = []
        for g in range(1, m.ngeom):
            mid = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
            pts.append(d.geom_xpos[g] + v @ d.geom_xmat[g].reshape(3, 3).T)
        xy = np.vstack(pts)[:, :2] - d.xpos[1][:2]
        outline = build_load(s).model.outline_body
        dist = np.linalg.norm(xy[:, None, :] - outline[None, :, :], axis=2)
        assert np.all(dist.min(axis=1) < 1e-6)  # mesh vertices (float32) are outline vertices
        assert np.all(dist.min(axis=0) < 1e-6)  # and every outline vertex is used
    else:
        g = m.geom("load_shape").id
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        np.testing.assert_allclose(m.geom_pos[g][:2], [-0.1, 0.0], atol=1e-12)


def test_state_and_wrench_conventions():
    """qpos/qvel are [p_C, theta], [v_C, omega]; the CoM reduction of the team's wrench
    equals MuJoCo's own moment arms (mj_applyFT at every contact site)."""
    mujoco = _mujoco()
    from coopmanip.model.load import contact_points, contact_velocities, wrench_moments

    spec = _spec("paper-n10", 1.0)
    m = mujoco.MjModel.from_xml_string(load_mjcf(spec.load, spec.q0, spec.dt))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    q = np.array([0.7, -1.2, 2.1, 0.3, -0.2, 0.4])
    d.qpos[:], d.qvel[:] = q[:3], q[3:]
    mujoco.mj_forward(m, d)
    b = m.body("load").id
    np.testing.assert_allclose(d.xipos[b][:2], q[:2], atol=1e-12)
    n = spec.n
    pts, vel = np.zeros((n, 2)), np.zeros((n, 2))
    contact_points(q, spec.load.contacts_body, pts)
    contact_velocities(q, spec.load.contacts_body, vel)
    v6 = np.zeros(6)
    for i in range(n):
        sid = m.site(f"contact_{i}").id
        np.testing.assert_allclose(d.site_xpos[sid][:2], pts[i], atol=1e-12)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, sid, v6, 0)
        np.testing.assert_allclose(v6[3:5], vel[i], atol=1e-12)  # world-frame linear vel
    w = rng.normal(size=(n, 3)) * [5.0, 5.0, 1.0]
    qfrc = np.zeros(m.nv)
    for i in range(n):
        pt = d.site_xpos[m.site(f"contact_{i}").id].copy()
        mujoco.mj_applyFT(m, d, [w[i, 0], w[i, 1], 0], [0, 0, w[i, 2]], pt, b, qfrc)
    fx, fy, a, bb, tt = wrench_moments(spec.load.contacts_body, w)
    tau = a * math.cos(q[2]) - bb * math.sin(q[2]) + tt
    np.testing.assert_allclose(qfrc, [fx, fy, tau], rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------------------
# agreement with the built-in engine (no friction)
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("apply", ["xfrc", "actuators"])
def test_agrees_with_builtin_paper_n4(apply):
    """paper-n4, partial controller, 20 s at 1 kHz: |dv_C|, |domega| < 1e-6 (measured:
    1.0e-10 with xfrc, 6e-17 with actuators)."""
    _mujoco()
    from coopmanip.sim.mujoco_backend import simulate_mujoco

    ref = _builtin("paper-n4", 20.0)
    arrays, completed = simulate_mujoco(_spec("paper-n4", 20.0), MujocoOptions(apply=apply))
    assert completed
    assert set(arrays) >= set(ref) and arrays["t"].shape == ref["t"].shape
    np.testing.assert_array_equal(arrays["t"], ref["t"])
    assert _err(arrays, ref) < 1e-6
    assert np.max(np.abs(arrays["p_C"] - ref["p_C"])) < 1e-6


def test_convergence_in_dt():
    """Error against the built-in engine vs the physics step h = dt / substeps (paper-n4,
    5 s): the torque held at each substep's start is first order in h (measured over 20 s:
    8.2e-8, 4.1e-8, 2.0e-8 for 1, 2, 4 substeps); the midpoint rule (default) is second
    order (1.0e-10, 2.6e-11, 6.5e-12)."""
    _mujoco()
    from coopmanip.sim.mujoco_backend import simulate_mujoco

    spec, ref = _spec("paper-n4", 5.0), _builtin("paper-n4", 5.0)
    for rule, order in (("start", 1), ("midpoint", 2)):
        errs = []
        for sub in (1, 2, 4):
            sp = dataclasses.replace(spec, substeps=sub)
            errs.append(_err(simulate_mujoco(sp, MujocoOptions(torque_rule=rule))[0], ref))
        rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all(np.abs(rates - order) < 0.15), (rule, errs, rates)
        assert errs[0] < 1e-6


# ----------------------------------------------------------------------------------------
# unmodelled effects
# ----------------------------------------------------------------------------------------


def _first_order_peak(gain: float, kv: float, offset: float, amp: float, w: float) -> float:
    """Peak steady-state |e| of e' = -(kv + gain) e + gain x^d(t), x^d = offset + amp sin."""
    K = kv + gain
    return gain * (abs(offset) / K + amp / math.hypot(K, w))


def test_viscous_friction_partial_law_error():
    """Viscous floor friction c: the partial law (which does not model it) tracks with the
    error of e' = -(k_v + c/m) e + (c/m) x^d -- measured on paper-n4, t in [10, 20] s,
    c = 20 N s/m, c_rot = 30 N m s: max |e| = (0.0143 m/s, 0.0071 m/s, 0.0041 rad/s)
    against (4.9e-6, 3.7e-6, 2.5e-6) without friction."""
    _mujoco()
    s = load_scenario("paper-n4", [PARTIAL])
    kv, kw = s.controller.kv, s.controller.kw
    m, J = s.load.mass, s.load.inertia
    r = s.reference.model_dump()
    w = 2 * math.pi * r["frequency_hz"][0]
    c, c_rot = 20.0, 30.0
    base = MJ + ["duration=20"]
    clean = _error(_clean_run(), 10.0)
    fric = _run(
        base
        + [f"physics.mujoco.friction.viscous={c}", f"physics.mujoco.friction.viscous_rot={c_rot}"]
    )
    e = _error(fric, 10.0)
    pred = [
        _first_order_peak(c / m, kv, r["offset"][0], r["amplitude"][0], w),
        _first_order_peak(c / m, kv, r["offset"][1], r["amplitude"][1], w),
        _first_order_peak(c_rot / J, kw, r["offset"][2], r["amplitude"][2], w),
    ]
    np.testing.assert_allclose(e, pred, rtol=0.01)
    assert np.all(e > 100 * clean)  # the unmodelled force shows
    assert np.all(clean < 1e-4)
    assert fric.metrics["ss_max_error"] < 0.02  # bounded


def test_coulomb_friction_partial_law_error():
    """Coulomb friction F_c per axis while sliding: error F_c / (m k_v) (0.0125 m/s here)."""
    _mujoco()
    s = load_scenario("paper-n4", [PARTIAL])
    kv, m = s.controller.kv, s.load.mass
    e = _error(_run(MJ + ["duration=20", "physics.mujoco.friction.coulomb=5"]), 10.0)
    np.testing.assert_allclose(e[:2], 5.0 / (m * kv), rtol=0.03)


@pytest.mark.skipif(
    "robust" not in typing.get_args(Controller.model_fields["type"].annotation),
    reason="controller.type = 'robust' not implemented yet",
)
def test_viscous_friction_robust_beats_partial():
    """With viscous floor friction the robust law (Prop. IV.1) tracks better than the
    partial law, whose error shows the unmodelled force. Measured (paper-n4, c = 20 N s/m,
    c_rot = 30 N m s, t in [10, 20] s, max ||e||): partial 0.0148; robust with
    delta = 0.01 and no x_hat low-pass 0.0025 (with the defaults delta = 0.05,
    xhat_tau = 0.05 s: 0.0142, the filter's lag on the sinusoid dominating)."""
    _mujoco()
    over = MJ + [
        "duration=20",
        "physics.mujoco.friction.viscous=20",
        "physics.mujoco.friction.viscous_rot=30",
    ]
    partial = _error(_run(over + ['controller.type="partial"']), 10.0)
    tuned = [f"controller.{k}={v}" for k, v in (("delta", 0.01), ("xhat_tau", 0.0)) if k in CTRL]
    robust = _error(
        _run(over + ['controller.type="robust"', "estimator.enabled=false"] + tuned), 10.0
    )
    assert np.linalg.norm(robust) < 0.5 * np.linalg.norm(partial)


def test_actuator_lag_xfrc_and_actuators_agree():
    """First-order actuator lag, per robot: coopmanip's exact per-substep lag (xfrc) and
    MuJoCo's own filter actuators give the same trajectory; the lag shows in the error."""
    _mujoco()
    from coopmanip.sim.mujoco_backend import simulate_mujoco

    spec = _spec("paper-n4", 5.0)
    lag = (0.05, 0.0, 0.02, 0.1)
    a = simulate_mujoco(spec, MujocoOptions(apply="xfrc", actuator_lag=lag))[0]
    b = simulate_mujoco(spec, MujocoOptions(apply="actuators", actuator_lag=lag))[0]
    assert _err(a, b) < 1e-8
    assert _err(a, _builtin("paper-n4", 5.0)) > 1e-4


def test_payload_change():
    _mujoco()
    over = MJ + [
        "duration=20",
        "physics.mujoco.payload_change.time=10",
        "physics.mujoco.payload_change.mass=75",
        "physics.mujoco.payload_change.inertia=130",
    ]
    run = _run(over)
    before = run.t < 10.0 - 1e-9
    np.testing.assert_array_equal(run.extras["mass_true"], np.where(before, 50.0, 75.0))
    np.testing.assert_array_equal(run.extras["inertia_true"], np.where(before, 86.91, 130.0))
    assert run.mass == 50.0  # the scenario's (initial) value
    ref = _builtin("paper-n4", 20.0)
    k = int(np.argmax(~before))
    assert np.max(np.abs(run.v_C[:k] - ref["v_C"][:k])) < 1e-9  # identical before
    e_before, e_after = _error(run, 5.0, 10.0), _error(run, 12.0)
    # robots still use m = 50 kg, J = 86.91: the heavier load lags the reference
    assert np.all(e_after > 10 * _error(_clean_run(), 12.0))
    assert np.max(e_after) > 1e-3 and np.max(e_before) < 1e-4


@functools.cache
def _clean_run():
    return _run(MJ + ["duration=20"])


# ----------------------------------------------------------------------------------------
# runner, CLI, progress, interrupt
# ----------------------------------------------------------------------------------------


def test_cli_run_mujoco_writes_run_directory(tmp_path):
    _mujoco()
    from coopmanip.cli import main
    from coopmanip.results import load_run

    out = tmp_path / "run"
    argv = [
        "run",
        "paper-n4",
        "-o",
        str(out),
        "-q",
        "--no-plots",
        "--set",
        "duration=2",
        "--set",
        PARTIAL,
    ]
    assert main(argv + ["--set", 'physics.engine="mujoco"']) == 0
    back = load_run(out)
    assert back.K == 101 and back.metrics["completed"] is True  # log.every = 20
    assert 'engine = "mujoco"' in back.scenario_text
    ref = _builtin("paper-n4", 2.0)
    assert np.max(np.abs(back.v_C - ref["v_C"])) < 1e-6


def test_progress_and_interrupt():
    _mujoco()
    from coopmanip.sim.mujoco_backend import simulate_mujoco

    spec = _spec("paper-n4", 5.0)
    calls = []

    def progress(done, total):
        calls.append((done, total))
        if len(calls) == 1:
            raise KeyboardInterrupt

    arrays, completed = simulate_mujoco(spec, progress=progress)
    assert not completed
    K = arrays["t"].shape[0]
    assert 1 < K < spec.n_log
    assert calls[0][1] == spec.n_steps + 1
    ref = _builtin("paper-n4", 5.0)
    np.testing.assert_allclose(arrays["v_C"], ref["v_C"][:K], atol=1e-6)
    done = []
    arrays, completed = simulate_mujoco(spec, progress=lambda d, t: done.append(d))
    assert completed and done[-1] == spec.n_steps + 1 and arrays["t"].shape[0] == spec.n_log


def test_timings_are_reported():
    _mujoco()
    from coopmanip.sim.mujoco_backend import simulate_mujoco

    tm: dict[str, float] = {}
    simulate_mujoco(_spec("paper-n4", 1.0), timings=tm)
    assert set(tm) == {"control", "mj_step", "total"}
    assert 0 < tm["mj_step"] < tm["total"] and 0 < tm["control"] < tm["total"]
