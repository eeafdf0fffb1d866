"""Sensors: each robot measures the velocity of its own contact point, and nothing else.

``v~_Ci = v_Ci + eta_i`` with ``eta_i ~ N(0, sigma^2 I_2)`` (world frame, m/s; sigma is the
standard deviation per component, docs/paper-notes.md, "Correction 4"); the standard-normal draws
``noise`` come from a seeded numpy ``Generator`` (the engine draws them in blocks).
With ``period > 1`` control steps the sensor samples at a lower rate and
holds its last sample (``M_FRESH`` tells the robot which steps are new).

The *oracle* fields of the record carry the load state that Sec. III assumes known; they
are filled only for controllers that are allowed that knowledge, NaN otherwise.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit_inline
from coopmanip.model.geometry import anchored_cos_sin
from coopmanip.model.load import OM, TH, VX, VY
from coopmanip.robot import layout as L

__all__ = ["sense", "sense_robots"]


@njit_inline
def sense_robots(
    q: np.ndarray,
    c: float,
    s: float,
    contacts_body: np.ndarray,
    meas: np.ndarray,
    fresh: bool,
    sigma: float,
    noise: np.ndarray,
    oracle: bool,
    a: int,
    b: int,
) -> None:
    """Fill the measurement records ``meas[a:b]`` of robots ``a .. b-1`` from the load state
    ``q`` (6,), ``(c, s)`` the cosine and sine of its attitude ``q[2]``.

    ``contacts_body`` (n, 2) the body-frame contact points, ``noise`` (n, 2) standard-normal
    draws for this step (scaled by ``sigma``); robot ``i`` reads only row ``i`` of each.
    """
    w = q[OM]
    for i in range(a, b):
        if fresh:
            rx = c * contacts_body[i, 0] - s * contacts_body[i, 1]
            ry = s * contacts_body[i, 0] + c * contacts_body[i, 1]
            vx = q[VX] - w * ry
            vy = q[VY] + w * rx
            if sigma > 0.0:
                vx += sigma * noise[i, 0]
                vy += sigma * noise[i, 1]
            meas[i, L.M_VX] = vx
            meas[i, L.M_VY] = vy
            meas[i, L.M_FRESH] = 1.0
        else:
            meas[i, L.M_FRESH] = 0.0
        if oracle:
            meas[i, L.M_OVX] = q[VX]
            meas[i, L.M_OVY] = q[VY]
            meas[i, L.M_OW] = w
            meas[i, L.M_OCOS] = c
            meas[i, L.M_OSIN] = s
        else:
            meas[i, L.M_OVX] = np.nan
            meas[i, L.M_OVY] = np.nan
            meas[i, L.M_OW] = np.nan
            meas[i, L.M_OCOS] = np.nan
            meas[i, L.M_OSIN] = np.nan


@njit_inline
def sense(
    q: np.ndarray,
    contacts_body: np.ndarray,
    meas: np.ndarray,
    fresh: bool,
    sigma: float,
    noise: np.ndarray,
    oracle: bool,
    anchors: np.ndarray,
) -> None:
    """Fill every robot's measurement record ``meas`` (n, NMEAS) from the load state ``q``
    (:func:`sense_robots` for all of them).

    ``anchors`` (``(3,)``, :func:`~coopmanip.model.geometry.new_anchors`, kept by the
    caller from step to step) holds the cosine and sine of a recent attitude, from which
    this step's follow without a libm call (:func:`~coopmanip.model.geometry.anchored_cos_sin`).
    """
    c, s = anchored_cos_sin(anchors, 0, q[TH])
    n = contacts_body.shape[0]
    sense_robots(q, c, s, contacts_body, meas, fresh, sigma, noise, oracle, 0, n)
