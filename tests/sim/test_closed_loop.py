"""Prop. III.1: with exact knowledge the closed loop is exactly dv_C/dt = u_C, dw/dt = u_w.

The oracle is the rigid-body equation (1) evaluated here independently, in numpy, from the
wrenches the robots compute.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from builders import simulate_preset
from coopmanip.robot import layout as L
from coopmanip.robot.step import team_step


def perp(a):
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


def rhs_eq1(m, J, p_C, contacts_world, forces, torques):
    """Eq. (1): (dv_C/dt, dw/dt) from world-frame forces at world contact points."""
    vdot = forces.sum(axis=0) / m
    r = contacts_world - p_C
    wdot = (np.sum(perp(r) * forces) + torques.sum()) / J
    return vdot, wdot


def make_cfg(n, m, J, contacts_body, kv, kw):
    z = contacts_body - contacts_body.mean(axis=0)
    cfg = np.zeros((n, L.NCFG))
    cfg[:, L.C_INDEX] = np.arange(n)
    cfg[:, L.C_N] = n
    cfg[:, L.C_CONTROLLER] = L.CTRL_PARTIAL
    cfg[:, L.C_KV] = kv
    cfg[:, L.C_KW] = kw
    cfg[:, L.C_M] = m
    cfg[:, L.C_J] = J
    cfg[:, L.C_S] = np.sum(z**2)
    cfg[:, L.C_ZI : L.C_ZI + 2] = z
    cfg[:, L.C_ZC : L.C_ZC + 2] = contacts_body.mean(axis=0)
    return cfg


def robots_wrench(cfg, theta, v, w, task):
    n = cfg.shape[0]
    meas = np.zeros((n, L.NMEAS))
    meas[:, L.M_OVX], meas[:, L.M_OVY], meas[:, L.M_OW] = v[0], v[1], w
    meas[:, L.M_OCOS], meas[:, L.M_OSIN] = np.cos(theta), np.sin(theta)
    state = np.zeros((n, L.NSTATE))
    inbox = np.zeros((n, 1, L.MSG_WIDTH_CORE))
    wrench = np.zeros((n, 3))
    out = np.zeros((n, L.MSG_WIDTH_CORE))
    team_step(0.0, task, cfg, state, meas, inbox, np.zeros(n, np.int64), wrench, out)
    return wrench


finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(2, 12),
    seed=st.integers(0, 2**32 - 1),
    m=st.floats(0.5, 500.0, **finite),
    J=st.floats(0.05, 500.0, **finite),
    theta=st.floats(-10.0, 10.0, **finite),
)
def test_exact_knowledge_gives_xdot_equal_u(n, seed, m, J, theta):
    rng = np.random.default_rng(seed)
    contacts_body = rng.uniform(-3, 3, size=(n, 2)) + rng.uniform(-2, 2, size=2)  # CoM off G
    if np.sum((contacts_body - contacts_body.mean(0)) ** 2) < 1e-6:
        return
    kv, kw = rng.uniform(0.1, 10, size=2)
    cfg = make_cfg(n, m, J, contacts_body, kv, kw)
    v = rng.normal(size=2)
    w = rng.normal()
    task = rng.normal(size=6)
    wrench = robots_wrench(cfg, theta, v, w, task)
    p_C = rng.normal(size=2) * 10
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s], [s, c]])
    contacts_world = p_C + contacts_body @ R.T
    vdot, wdot = rhs_eq1(m, J, p_C, contacts_world, wrench[:, :2], wrench[:, 2])
    u_C = task[3:5] + kv * (task[0:2] - v)
    u_w = task[5] + kw * (task[2] - w)
    # round-off relative to the terms summed: sum f_i / m cancels n forces of size |f|
    fmax = np.abs(wrench[:, :2]).max()
    scale_v = 1 + np.abs(u_C).max() + n * fmax / m
    np.testing.assert_allclose(vdot, u_C, rtol=0, atol=1e-12 * scale_v)
    rmax = np.abs(contacts_world - p_C).max()
    scale_w = 1 + abs(u_w) + n * fmax * rmax / J
    assert abs(wdot - u_w) <= 1e-11 * scale_w
    assert np.all(wrench[:, 2] == 0.0)  # eq. (4)


def test_wrong_knowledge_breaks_the_identity():
    """The identity above is not vacuous: a wrong belief of J changes dw/dt."""
    n = 4
    cb = np.array([[1.0, 0.5], [-1.0, 0.6], [-0.9, -0.5], [1.1, -0.4]])
    cfg = make_cfg(n, 10.0, 3.0, cb, 2.0, 2.0)
    cfg[:, L.C_J] = 6.0
    task = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    wrench = robots_wrench(cfg, 0.0, np.zeros(2), 0.0, task)
    _, wdot = rhs_eq1(10.0, 3.0, np.zeros(2), cb, wrench[:, :2], wrench[:, 2])
    assert abs(wdot - 2.0) < 1e-9  # twice the commanded 1 rad/s^2


def _const_run(kv, kw, duration=3.0, dt=1e-3):
    arrays, ok = simulate_preset(
        "paper-n4-const",
        [
            'controller.type="partial"',
            f"controller.kv={kv}",
            f"controller.kw={kw}",
            f"duration={duration}",
            f"dt={dt}",
            "log.every=1",
            "sensors.sigma=0.0",
        ],
    )
    assert ok
    return arrays


def test_errors_decay_at_rates_kv_kw():
    kv, kw = 3.0, 1.5
    a = _const_run(kv, kw)
    t = a["t"]
    ev = a["v_C_ref"] - a["v_C"]
    ew = a["omega_ref"] - a["omega"]
    # Sampled loop with exact translation: e_{k+1} = (1 - kv dt) e_k exactly.
    dt = t[1] - t[0]
    k = np.arange(len(t))
    np.testing.assert_allclose(ev, ev[0] * (1 - kv * dt) ** k[:, None], rtol=1e-9, atol=1e-14)
    # and that is the analytic exponential up to the O(dt) sampling error
    np.testing.assert_allclose(ev, ev[0] * np.exp(-kv * t)[:, None], rtol=5 * kv * dt * kv * 3)
    # Rotation: the torque changes within a step as the load turns, so compare with the
    # continuous-time exponential at O(dt) tolerance.
    np.testing.assert_allclose(ew, ew[0] * np.exp(-kw * t), rtol=0, atol=2e-3 * abs(ew[0]))
    # measured rates from a log-linear fit
    sl_v = np.polyfit(t, np.log(np.abs(ev[:, 0])), 1)[0]
    sl_w = np.polyfit(t, np.log(np.abs(ew)), 1)[0]
    assert abs(sl_v + kv) < 0.01 * kv
    assert abs(sl_w + kw) < 0.01 * kw
