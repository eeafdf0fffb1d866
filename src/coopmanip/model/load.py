"""The load: a planar rigid body driven by the robots' wrenches, eq. (1).

State vector ``q = [p_Cx, p_Cy, theta, v_Cx, v_Cy, omega]`` (world frame; m, rad, m/s,
rad/s). The body frame has its origin at the centre of mass C and coincides with the world
frame at ``theta = 0``; contact points and the outline are fixed in it (``*_body``).

Dynamics (docs/paper-notes.md, "Dynamics, eq. (1)")::

    m dv_C/dt = sum_i f_i
    J domega/dt = sum_i [ (p_Ci - p_C)^perp^T f_i + tau_i ]

with ``p_Ci - p_C = R(theta) r_i`` and ``r_i`` the body-frame contact points.

Sampled control applies each robot's world-frame force ``f_i`` and torque ``tau_i`` as a
zero-order hold over a step. Over such a step the translation is integrated exactly (it is
a constant acceleration) and the rotation, which obeys
``J theta'' = a cos(theta) - b sin(theta) + T`` with
``a = sum_i r_i x f_i``, ``b = sum_i r_i . f_i``, ``T = sum_i tau_i``, by classical 4th-order
Runge–Kutta (``substeps`` per step). Body vectors are never integrated: contact positions are
``p_C + R(theta) r_i``, so their body-frame distances are exact by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopmanip._jit import njit
from coopmanip.model.geometry import anchored_cos_sin, rotated

__all__ = [
    "LoadModel",
    "integrate_zoh",
    "load_step",
    "wrench_moments",
    "contact_points",
    "contact_velocities",
]

#: Indices into the load state vector.
PX, PY, TH, VX, VY, OM = 0, 1, 2, 3, 4, 5
NQ = 6


@dataclass(frozen=True)
class LoadModel:
    """Mass properties and body-frame geometry of the load.

    Attributes
    ----------
    mass : float
        m, kg (> 0).
    inertia : float
        J, moment of inertia about the CoM, kg m^2 (> 0).
    contacts_body : ndarray, shape (n, 2)
        Contact points C_i, body frame (origin at the CoM), m.
    outline_body : ndarray, shape (V, 2)
        Load outline (counter-clockwise polygon), body frame, m. For plots only.
    """

    mass: float
    inertia: float
    contacts_body: np.ndarray
    outline_body: np.ndarray

    @property
    def n(self) -> int:
        """Number of contact points (robots)."""
        return int(self.contacts_body.shape[0])

    @property
    def z_body(self) -> np.ndarray:
        """``z_i`` in the body frame: contact points minus their centroid G, (n, 2) m."""
        return self.contacts_body - self.contacts_body.mean(axis=0)

    @property
    def z_C_body(self) -> np.ndarray:
        """``z_C = p_G - p_C`` in the body frame, (2,) m."""
        return self.contacts_body.mean(axis=0).copy()

    @property
    def S(self) -> float:
        """``S = sum_i |z_i|^2`` (m^2), constant for a rigid grasp (Remark III.1)."""
        return float(np.sum(self.z_body**2))


@njit
def wrench_moments(contacts_body: np.ndarray, wrench: np.ndarray) -> tuple:
    """Reduce the team's wrench to the 5 numbers the rigid-body step needs.

    Parameters
    ----------
    contacts_body : (n, 2) body-frame contact points r_i, m.
    wrench : (n, 3) per-robot ``[f_x, f_y, tau]``, world frame, N and N m.

    Returns
    -------
    (Fx, Fy, a, b, T) with ``F = sum f_i`` (N), ``a = sum r_i x f_i``, ``b = sum r_i . f_i``
    (N m, body vectors against world forces) and ``T = sum tau_i`` (N m). The torque about
    the CoM at attitude theta is ``a cos(theta) - b sin(theta) + T``.
    """
    fx = 0.0
    fy = 0.0
    a = 0.0
    b = 0.0
    tt = 0.0
    for i in range(contacts_body.shape[0]):
        rx = contacts_body[i, 0]
        ry = contacts_body[i, 1]
        wx = wrench[i, 0]
        wy = wrench[i, 1]
        fx += wx
        fy += wy
        a += rx * wy - ry * wx
        b += rx * wx + ry * wy
        tt += wrench[i, 2]
    return fx, fy, a, b, tt


@njit
def integrate_zoh(
    q: np.ndarray,
    fx: float,
    fy: float,
    a: float,
    b: float,
    tt: float,
    mass: float,
    inertia: float,
    dt: float,
    substeps: int,
    anchors: np.ndarray,
) -> None:
    """Advance the load state ``q`` (6,) in place by ``dt`` seconds under a held wrench.

    Translation is exact (constant acceleration ``F/m``); rotation uses ``substeps`` steps
    of RK4 on ``J theta'' = a cos(theta) - b sin(theta) + T`` (global error O(h^4)).
    ``anchors`` (``(3,)``, :func:`~coopmanip.model.geometry.new_anchors`) keeps the
    cosine and sine of a recent attitude from call to call, so the attitude's own cosine
    and sine need no libm call while it moves less than ``ROT_TAYLOR_MAX`` rad from it.
    """
    ax = fx / mass
    ay = fy / mass
    q[PX] += q[VX] * dt + 0.5 * ax * dt * dt
    q[PY] += q[VY] * dt + 0.5 * ay * dt * dt
    q[VX] += ax * dt
    q[VY] += ay * dt
    h = dt / substeps
    th = q[TH]
    om = q[OM]
    inv_j = 1.0 / inertia
    # the stage attitudes are small increments from the substep's start, whose cos/sin
    # follow from the previous substep's (angle addition), the first from the anchor
    c1, s1 = anchored_cos_sin(anchors, 0, th)
    for i in range(substeps):
        k1t = om
        k1w = (a * c1 - b * s1 + tt) * inv_j
        th2 = th + 0.5 * h * k1t
        c, s = rotated(c1, s1, th2 - th, th2)
        k2t = om + 0.5 * h * k1w
        k2w = (a * c - b * s + tt) * inv_j
        th3 = th + 0.5 * h * k2t
        c, s = rotated(c1, s1, th3 - th, th3)
        k3t = om + 0.5 * h * k2w
        k3w = (a * c - b * s + tt) * inv_j
        th4 = th + h * k3t
        c, s = rotated(c1, s1, th4 - th, th4)
        k4t = om + h * k3w
        k4w = (a * c - b * s + tt) * inv_j
        th_new = th + h * (k1t + 2.0 * k2t + 2.0 * k3t + k4t) / 6.0
        om += h * (k1w + 2.0 * k2w + 2.0 * k3w + k4w) / 6.0
        if i + 1 < substeps:
            c1, s1 = rotated(c1, s1, th_new - th, th_new)
        th = th_new
    q[TH] = th
    q[OM] = om


@njit
def load_step(
    q: np.ndarray,
    contacts_body: np.ndarray,
    wrench: np.ndarray,
    mass: float,
    inertia: float,
    dt: float,
    substeps: int,
    anchors: np.ndarray,
) -> None:
    """One zero-order-hold step of eq. (1): ``q`` (6,) in place, ``wrench`` (n, 3) world;
    ``anchors`` the attitude's cosine cache of :func:`integrate_zoh` (kept by the caller
    from step to step)."""
    fx, fy, a, b, tt = wrench_moments(contacts_body, wrench)
    integrate_zoh(q, fx, fy, a, b, tt, mass, inertia, dt, substeps, anchors)


@njit
def contact_points(q: np.ndarray, contacts_body: np.ndarray, out: np.ndarray) -> None:
    """World positions of the contact points ``p_C + R(theta) r_i`` into ``out`` (n, 2)."""
    c = np.cos(q[TH])
    s = np.sin(q[TH])
    for i in range(contacts_body.shape[0]):
        rx = contacts_body[i, 0]
        ry = contacts_body[i, 1]
        out[i, 0] = q[PX] + c * rx - s * ry
        out[i, 1] = q[PY] + s * rx + c * ry


@njit
def contact_velocities(q: np.ndarray, contacts_body: np.ndarray, out: np.ndarray) -> None:
    """Velocities of the contact points ``v_C + omega (R r_i)^perp`` into ``out`` (n, 2)."""
    c = np.cos(q[TH])
    s = np.sin(q[TH])
    w = q[OM]
    for i in range(contacts_body.shape[0]):
        rx = c * contacts_body[i, 0] - s * contacts_body[i, 1]
        ry = s * contacts_body[i, 0] + c * contacts_body[i, 1]
        out[i, 0] = q[VX] - w * ry
        out[i, 1] = q[VY] + w * rx
