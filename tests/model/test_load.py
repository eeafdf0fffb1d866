"""The load integrator against closed forms, an independent ODE solver and conservation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from coopmanip.model.geometry import new_anchors
from coopmanip.model.load import contact_points, contact_velocities, load_step

M, J = 7.0, 2.5
RB = np.array([[1.0, 0.2], [-0.7, 0.9], [-0.3, -1.1]])


def run(q0, wrench, dt, steps, substeps=1):
    q = np.array(q0, dtype=float)
    anchors = new_anchors(1)
    for _ in range(steps):
        load_step(q, RB, wrench, M, J, dt, substeps, anchors)
    return q


def test_constant_wrench_closed_form():
    """Forces whose moments cancel plus pure torques: constant accelerations."""
    # forces only at contacts in a configuration with zero moment: put all force on the
    # CoM line by using pure torques and a force at a point at the CoM.
    rb = np.array([[0.0, 0.0], [1.0, 0.0]])
    wrench = np.array([[3.0, -2.0, 0.0], [0.0, 0.0, 0.7]])
    q0 = np.array([1.0, 2.0, 0.3, 0.5, -0.2, 0.1])
    dt, steps = 0.01, 300
    q = q0.copy()
    anchors = new_anchors(1)
    for _ in range(steps):
        load_step(q, rb, wrench, M, J, dt, 1, anchors)
    T = dt * steps
    ax, ay, al = 3.0 / M, -2.0 / M, 0.7 / J
    expect = [
        1.0 + 0.5 * T + 0.5 * ax * T**2,
        2.0 - 0.2 * T + 0.5 * ay * T**2,
        0.3 + 0.1 * T + 0.5 * al * T**2,
        0.5 + ax * T,
        -0.2 + ay * T,
        0.1 + al * T,
    ]
    np.testing.assert_allclose(q, expect, rtol=1e-12, atol=1e-12)


def _rhs(_t, y, wrench):
    th = y[2]
    c, s = np.cos(th), np.sin(th)
    r = RB @ np.array([[c, s], [-s, c]])  # R r_i as rows
    f = wrench[:, :2]
    torque = np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]) + wrench[:, 2].sum()
    return [y[3], y[4], y[5], f[:, 0].sum() / M, f[:, 1].sum() / M, torque / J]


def test_matches_independent_solver_and_is_fourth_order():
    wrench = np.array([[2.0, 1.0, 0.0], [-0.5, 3.0, 0.2], [1.0, -2.0, 0.0]])
    q0 = np.array([0.0, 0.0, 0.4, 0.1, 0.0, 1.5])
    T = 2.0
    ref = solve_ivp(_rhs, (0, T), q0, args=(wrench,), rtol=1e-13, atol=1e-13, method="DOP853")
    qT = ref.y[:, -1]
    errs = []
    for steps in (50, 100, 200):
        q = run(q0, wrench, T / steps, steps)
        errs.append(np.abs(q - qT).max())
    assert errs[-1] < 1e-7
    order = np.log2(errs[0] / errs[1]), np.log2(errs[1] / errs[2])
    assert min(order) > 3.7, order
    # substeps refine the rotation the same way
    q_sub = run(q0, wrench, T / 50, 50, substeps=4)
    assert np.abs(q_sub - qT).max() < errs[2] * 1.5


@settings(max_examples=50, deadline=None)
@given(
    v=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    w=st.floats(-20, 20),
    th=st.floats(-3, 3),
)
def test_zero_wrench_conserves_momentum_and_energy(v, w, th):
    q0 = np.array([0.0, 0.0, th, v[0], v[1], w])
    q = run(q0, np.zeros((3, 3)), 0.01, 500)
    p0 = M * q0[3:5]
    ke0 = 0.5 * M * q0[3:5] @ q0[3:5] + 0.5 * J * q0[5] ** 2
    np.testing.assert_array_equal(M * q[3:5], p0)
    ke = 0.5 * M * q[3:5] @ q[3:5] + 0.5 * J * q[5] ** 2
    assert ke == pytest.approx(ke0, rel=1e-14, abs=1e-14)
    assert q[2] == pytest.approx(th + 5.0 * w, rel=1e-12, abs=1e-11)


def test_contact_points_keep_body_distances():
    wrench = np.array([[5.0, 1.0, 0.0], [-2.0, 4.0, 1.0], [1.0, -3.0, 0.0]])
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    out = np.zeros((3, 2))
    d0 = np.linalg.norm(RB[:, None] - RB[None], axis=-1)
    anchors = new_anchors(1)
    for _ in range(2000):
        load_step(q, RB, wrench, M, J, 0.01, 1, anchors)
    contact_points(q, RB, out)
    d = np.linalg.norm(out[:, None] - out[None], axis=-1)
    np.testing.assert_allclose(d, d0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out - q[:2], axis=1), np.linalg.norm(RB, axis=1))


def test_contact_velocity_is_rigid_body_velocity():
    q = np.array([0.3, -0.2, 0.7, 0.4, -0.1, 1.3])
    v = np.zeros((3, 2))
    p = np.zeros((3, 2))
    contact_velocities(q, RB, v)
    contact_points(q, RB, p)
    r = p - q[:2]
    np.testing.assert_allclose(v, q[3:5] + q[5] * np.stack([-r[:, 1], r[:, 0]], 1))
