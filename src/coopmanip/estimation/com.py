"""Step 3 of Sec. IV-A: the centre of mass, ``z_C``, by a Lyapunov observer.

Excitation ``f_i = k_z cos(nu (t - T2)) z_i_hat^perp + f_bar(t)`` with a common force
``f_bar`` rotating at ``nu_f`` (so ``v_C`` stays bounded). Then ``F = n f_bar``,
``T = sum z_i^perp.f_i = k_z S cos(...)`` and (docs/paper-notes.md, "Step 3")::

    J domega/dt = T + (R(psi) z_C^B)^perp . F = T + z_C^B . p_dot,   p_dot = -R(psi)^T F^perp

Every robot knows ``T`` and ``F`` from the schedule, so it needs no consensus for them.

Observer (frame B), with ``e = omega - omega_o``::

    J domega_o/dt = T + z_hat . p_dot + J k_1 e,     dz_hat/dt = c e p_dot

Lyapunov: ``e_z = z_C^B - z_hat``, ``V = J e^2 / 2 + |e_z|^2 / (2 c)`` gives
``J de/dt = e_z . p_dot - J k_1 e`` and ``dV/dt = e e_z.p_dot - k_1 J e^2 - e_z.(c e p_dot)/c
= -k_1 J e^2 <= 0``; the load's rotation makes ``p_dot`` persistently exciting, so
``e_z -> 0`` (LaSalle / PE). It is discretised on the same zero-order-hold impulses as the
data (``Delta Phi``, ``Delta p`` per pair interval, midpoint attitude), so the true
``z_C`` is its fixed point to O(dt^2). A least-squares fit of ``J omega - Phi = c_0 +
z . p`` over the first part of the window warm-starts it.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit
from coopmanip.estimation import layout as E
from coopmanip.estimation.common import own_get
from coopmanip.estimation.diagnosis import flag_failure, record_info
from coopmanip.estimation.inertia import whole_periods
from coopmanip.model.geometry import anchored_cos_sin
from coopmanip.robot import layout as L

__all__ = ["LS_FRACTION", "common_force", "ls3_add", "ls3_solve", "step3_pair"]

LS_FRACTION = 0.4  #: share of Step 3's excitation used for the least-squares warm start


@njit
def common_force(
    cfg: np.ndarray,
    state: np.ndarray,
    t: float,
    t0: float,
    t1: float,
    wrench: np.ndarray,
    gain: float,
) -> tuple:
    """Add the common force ``gain f_bar(t)`` (world, N) to ``wrench``; return it.

    It turns at ``nu_f`` rounded to whole turns in the window ``[t0, t1)``, so its impulse
    over the window is zero and the load ends the window with the velocity it began with.
    Its phase's cosine and sine come from the anchor ``S_EXC_CS + 3`` of ``state``.
    """
    a = whole_periods(cfg[E.C_NUF], t1 - t0) * (t - t0)
    c, s = anchored_cos_sin(state, E.S_EXC_CS + 3, a)
    fx = gain * cfg[E.C_FBAR] * c
    fy = gain * cfg[E.C_FBAR] * s
    wrench[0] += fx
    wrench[1] += fy
    return fx, fy


@njit
def ls3_add(state: np.ndarray, base: int, px: float, py: float, y: float) -> None:
    """Accumulate the normal equations of ``y = c0 + z . p`` (9 sums at ``base``)."""
    state[base] += 1.0
    state[base + 1] += px
    state[base + 2] += py
    state[base + 3] += px * px
    state[base + 4] += px * py
    state[base + 5] += py * py
    state[base + 6] += y
    state[base + 7] += y * px
    state[base + 8] += y * py


@njit
def ls3_solve(state: np.ndarray, base: int, out: np.ndarray) -> bool:
    """Solve for ``z`` (centred normal equations) into ``out[0:2]``; False if singular."""
    n = state[base]
    if n < 3:
        return False
    mx = state[base + 1] / n
    my = state[base + 2] / n
    my_ = state[base + 6] / n
    axx = state[base + 3] - n * mx * mx
    axy = state[base + 4] - n * mx * my
    ayy = state[base + 5] - n * my * my
    bx = state[base + 7] - n * mx * my_
    by = state[base + 8] - n * my * my_
    det = axx * ayy - axy * axy
    if not det > 1e-12 * (axx * ayy + 1e-300):
        return False
    out[0] = (ayy * bx - axy * by) / det
    out[1] = (axx * by - axy * bx) / det
    return True


@njit
def step3_pair(cfg: np.ndarray, state: np.ndarray, stamp: int, ts: float) -> None:
    """Step 3 at a fresh pair: least-squares warm start, then the observer."""
    J = state[L.S_J_HAT]
    phi = own_get(state, stamp, E.OWN_PHI)
    px = own_get(state, stamp, E.OWN_P)
    py = own_get(state, stamp, E.OWN_P + 1)
    w = state[E.S_WPAIR]
    t_split = cfg[E.C_T2] + LS_FRACTION * (cfg[E.C_T3] - cfg[E.C_WIN] - cfg[E.C_T2])
    r = E.S_REG
    if np.isnan(state[E.S_WOBS]):
        if ts < t_split:
            ls3_add(state, r, px, py, J * w - phi)
            return
        z = state[E.S_ZCB : E.S_ZCB + 2]
        solved = ls3_solve(state, r, z)
        nn = max(state[r], 1.0)
        axx = state[r + 3] - state[r + 1] ** 2 / nn
        axy = state[r + 4] - state[r + 1] * state[r + 2] / nn
        ayy = state[r + 5] - state[r + 2] ** 2 / nn
        den = axx * ayy
        record_info(state, 3, (axx * ayy - axy * axy) / den if den > 0.0 else 0.0, 1e-12)
        if not solved:
            flag_failure(state, E.DIAG_ZC_DEGENERATE)
        state[E.S_WOBS] = w
    else:
        dphi = phi - state[r + 9]
        dpx = px - state[r + 10]
        dpy = py - state[r + 11]
        h = ts - state[r + 12]
        wo = state[E.S_WOBS] + (dphi + state[E.S_ZCB] * dpx + state[E.S_ZCB + 1] * dpy) / J
        e = w - wo
        state[E.S_WOBS] = wo + cfg[E.C_K1] * h * e
        state[E.S_ZCB] += cfg[E.C_COBS] * e * dpx
        state[E.S_ZCB + 1] += cfg[E.C_COBS] * e * dpy
    state[r + 9] = phi
    state[r + 10] = px
    state[r + 11] = py
    state[r + 12] = ts
