"""Pieces every estimation step shares: own-measurement history, edge pairing, attitude.

A neighbour's message carries its measured contact velocity of the step it was sent
(stamp ``k``); it arrives ``latency`` rounds later. The robot pairs it with its *own*
measurement of the same step (kept in a ring buffer), so every relative velocity
``w_ij = v~_i - v~_j`` is a same-time difference, whatever the latency.

Attitude: after Step 1 every robot keeps ``psi_hat = theta - theta_B`` (frame B, see
``estimation/layout.py``), integrated from its rotation-rate estimate by the trapezoid
rule and kept in agreement with its neighbours by a consensus correction.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit_inline
from coopmanip.estimation import layout as E
from coopmanip.model.geometry import rotated
from coopmanip.robot import layout as L

__all__ = [
    "edge_body_sums",
    "edge_sums",
    "metropolis",
    "min_flood",
    "omega_from_edges",
    "own_get",
    "own_push",
    "pair_edges",
    "attitude_cos_sin",
    "propagate_attitude",
    "world_sums",
]


@njit_inline
def own_push(state: np.ndarray, k: int, vx: float, vy: float) -> None:
    """Record this step's own measurement and regressors in the ring buffer slot of ``k``."""
    b = E.S_OWN + (k % E.NOWN) * E.OWN_W
    state[b + E.OWN_VX] = vx
    state[b + E.OWN_VX + 1] = vy
    state[b + E.OWN_PHI] = state[E.S_PHI]
    state[b + E.OWN_P] = state[E.S_PHI + 1]
    state[b + E.OWN_P + 1] = state[E.S_PHI + 2]


@njit_inline
def own_get(state: np.ndarray, k: int, field: int) -> float:
    """One field of the ring-buffer slot of step ``k``."""
    return state[E.S_OWN + (k % E.NOWN) * E.OWN_W + field]


@njit_inline
def metropolis(d_i: float, d_j: float) -> float:
    """Metropolis weight ``1 / (1 + max(d_i, d_j))`` from the two ends' degrees."""
    return 1.0 / (1.0 + max(d_i, d_j))


@njit_inline
def min_flood(state: np.ndarray, slot: int, inbox: np.ndarray, n_in: int, field: int) -> None:
    """One round of min-flooding: ``state[slot]`` becomes the smallest of itself and the
    neighbours' ``field`` in the valid inbox rows (a NaN received is ignored; the team
    agrees on its minimum within a graph diameter of rounds)."""
    for sl in range(n_in):
        pj = inbox[sl, field]
        if inbox[sl, L.MSG_VALID] > 0.0 and pj < state[slot]:
            state[slot] = pj


@njit_inline
def pair_edges(k: int, state: np.ndarray, inbox: np.ndarray, n_in: int) -> int:
    """Pair each neighbour's newest sample with own history; return the pair stamp or -1.

    For slot ``s`` with a new message (stamp greater than the last used, still in the
    ring buffer) sets ``E_W = v~_i - v~_j`` at that stamp, shifts the previous value to
    ``E_WLAST``/``E_TLAST`` and marks ``E_FRESH``. Returns the newest stamp paired.
    """
    # int64 from the start: typed first as the literal -1, the stamp passed on would have
    # numba compile each kernel it reaches once for that literal and again for int64
    newest = int(np.int64(-1))
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        state[b + E.E_FRESH] = 0.0
        if inbox[sl, L.MSG_VALID] <= 0.0:
            continue
        stamp = int(inbox[sl, E.MSG_STAMP])
        state[b + E.E_ID] = inbox[sl, L.MSG_ID]
        if stamp <= state[b + E.E_STAMP] or stamp < k - (E.NOWN - 1) or stamp > k:
            continue
        vx = own_get(state, stamp, E.OWN_VX)
        vy = own_get(state, stamp, E.OWN_VX + 1)
        state[b + E.E_WLAST] = state[b + E.E_W]
        state[b + E.E_WLAST + 1] = state[b + E.E_W + 1]
        state[b + E.E_TLAST] = state[b + E.E_STAMP]
        state[b + E.E_W] = vx - inbox[sl, L.MSG_VX]
        state[b + E.E_W + 1] = vy - inbox[sl, L.MSG_VY]
        state[b + E.E_STAMP] = stamp
        state[b + E.E_FRESH] = 1.0
        if stamp > newest:
            newest = stamp
    return newest


@njit_inline
def edge_body_sums(state: np.ndarray, n_in: int) -> tuple:
    """Sums over this robot's fresh edges in frame B (``z_ij^B``, no attitude needed):
    ``(sum z_ij^B x w_ij, sum z_ij^B . w_ij, sum |z_ij^B|^2, number of fresh edges)``.
    The world-frame sums at an attitude follow by :func:`world_sums`."""
    cross = 0.0
    dot = 0.0
    zz = 0.0
    cnt = 0.0
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        if state[b + E.E_FRESH] <= 0.0:
            continue
        zx = state[b + E.E_ZB]
        zy = state[b + E.E_ZB + 1]
        wx = state[b + E.E_W]
        wy = state[b + E.E_W + 1]
        cross += zx * wy - zy * wx
        dot += zx * wx + zy * wy
        zz += zx * zx + zy * zy
        cnt += 1.0
    return cross, dot, zz, cnt


@njit_inline
def world_sums(cross_b: float, dot_b: float, c: float, s: float) -> tuple:
    """``(sum z_ij x w_ij, sum z_ij . w_ij)`` with ``z_ij = R(psi) z_ij^B`` from the frame-B
    sums of :func:`edge_body_sums` and ``c, s = cos(psi), sin(psi)``: the rotation of
    every ``z_ij^B`` by ``psi`` is a rotation of ``w`` by ``-psi``, the same for all edges."""
    return c * cross_b - s * dot_b, c * dot_b + s * cross_b


@njit_inline
def edge_sums(state: np.ndarray, n_in: int, c: float, s: float) -> tuple:
    """Sums over this robot's fresh edges, with ``z_ij = R(psi) z_ij^B`` (world) and
    ``c, s = cos(psi), sin(psi)``:
    ``(sum z_ij x w_ij, sum z_ij . w_ij, sum |z_ij|^2, number of fresh edges)``."""
    cross_b, dot_b, zz, cnt = edge_body_sums(state, n_in)
    cross, dot = world_sums(cross_b, dot_b, c, s)
    return cross, dot, zz, cnt


@njit_inline
def omega_from_edges(state: np.ndarray, n_in: int, psi: float) -> float:
    """Rotation rate from this robot's fresh edges (docs/paper-notes.md, "Correction 1"), rad/s.

    ``omega = sum_j z_ij^perp . w_ij / sum_j |z_ij|^2`` with ``z_ij = R(psi) z_ij^B``;
    NaN if no edge is fresh. First-order insensitive to an error in ``psi``.
    """
    cross, _dot, zz, _cnt = edge_sums(state, n_in, np.cos(psi), np.sin(psi))
    if zz > 0.0:
        return cross / zz
    return np.nan


@njit_inline
def attitude_cos_sin(state: np.ndarray, angle: float) -> tuple:
    """``(cos(angle), sin(angle))``; by angle addition from the cosine and sine kept in
    ``S_PSI_CS`` when ``S_PSI`` still holds the angle they belong to (an attitude
    extrapolated from ``S_PSI`` is a small increment away), else directly."""
    p = state[E.S_PSI_CS]
    if p == state[E.S_PSI]:  # (NaN until the first propagation: never equal)
        return rotated(state[E.S_PSI_CS + 1], state[E.S_PSI_CS + 2], angle - p, angle)
    return np.cos(angle), np.sin(angle)


@njit_inline
def _neighbour_rate(inbox: np.ndarray, n_in: int, wl: float) -> float:
    """The one-hop average of this robot's edge rate ``wl`` and its neighbours' (those
    whose attitude is defined), rad/s. (The neighbours' sum and the reciprocal of the
    count are ready before ``wl`` is: only an addition and a product wait for it.)"""
    others = 0.0
    count = 1.0
    for sl in range(n_in):
        if inbox[sl, L.MSG_VALID] > 0.0 and inbox[sl, E.MSG_PSI_OK] > 0.0:
            others += inbox[sl, E.MSG_WLOC]
            count += 1.0
    return (wl + others) * (1.0 / count)


@njit_inline
def _consensus_pull(
    cfg: np.ndarray, inbox: np.ndarray, n_in: int, ts: float, psi: float, w: float
) -> float:
    """The consensus correction of ``psi`` (rad, at ``ts``): the Metropolis-weighted sum of
    the neighbours' attitudes minus this one, each extrapolated to ``ts`` at rate ``w``
    and taken on the circle, times ``C_PSI_GAIN / (2 C_LAT - 1)`` (stable under latency,
    inertia.py)."""
    di = cfg[E.C_DEG]
    gain = cfg[E.C_PSI_GAIN] / (2.0 * cfg[E.C_LAT] - 1.0)
    corr = 0.0
    for sl in range(n_in):
        # only neighbours whose attitude is defined, and not too stale to extrapolate
        if (
            inbox[sl, L.MSG_VALID] > 0.0
            and inbox[sl, E.MSG_PSI_OK] > 0.0
            and ts - inbox[sl, E.MSG_TPSI] < E.NOWN * cfg[L.C_DT]
        ):
            pj = inbox[sl, E.MSG_PSI] + w * (ts - inbox[sl, E.MSG_TPSI])
            # angles: the difference taken on the circle (a neighbour may hold psi + 2 pi)
            # (the float modulo is a libm call; inside [0, 2 pi) it is the identity)
            d = pj - psi + np.pi
            if not (0.0 <= d < 2.0 * np.pi):
                d = d % (2.0 * np.pi)
            corr += metropolis(di, inbox[sl, E.MSG_DEG]) * (d - np.pi)
    return gain * corr


@njit_inline
def propagate_attitude(
    cfg: np.ndarray, state: np.ndarray, inbox: np.ndarray, n_in: int, ts: float
) -> tuple:
    """Advance ``psi_hat`` to the pair time ``ts`` and update the smoothed ``omega_hat``;
    return ``(cos, sin)`` of the new ``psi_hat``.

    Predict ``psi`` at ``ts`` with the previous rate, compute this robot's edge rate there,
    smooth it with the neighbours' (if ``C_PSI_GAIN > 0``: one-hop average), then
    integrate ``psi`` by the trapezoid rule and pull it towards the neighbours' attitudes
    (consensus with gain ``C_PSI_GAIN`` and Metropolis weights).
    """
    t_prev = state[E.S_TPSI]
    w_prev = state[E.S_WPAIR]
    psi_pred = state[E.S_PSI] + w_prev * (ts - t_prev)
    # the later attitudes are psi_pred + small increments, psi_pred is S_PSI + one
    cp, sp = attitude_cos_sin(state, psi_pred)
    # the frame-B sums need no attitude: only their rotation waits for it
    cross_b, dot_b, zz, cnt = edge_body_sums(state, n_in)
    # (the sum of |z_ij|^2 is known before the attitude is: its reciprocal is taken off the
    # chain of dependent operations this update is, and the chain only multiplies)
    izz = 1.0 / zz if zz > 0.0 else np.nan
    cross, _dot = world_sums(cross_b, dot_b, cp, sp)
    wl = cross * izz  # this robot's edge rate (omega_from_edges)
    if np.isnan(wl):
        wl = w_prev
    state[E.S_WLOC] = wl
    g = cfg[E.C_PSI_GAIN]
    w = _neighbour_rate(inbox, n_in, wl) if g > 0.0 else wl
    psi = state[E.S_PSI] + 0.5 * (ts - t_prev) * (w_prev + w)
    if g > 0.0:
        psi += _consensus_pull(cfg, inbox, n_in, ts, psi, w)
    c, s = rotated(cp, sp, psi - psi_pred, psi)
    # direction correction: every fresh edge measures the attitude directly (its relative
    # velocity must point along omega R(psi) z_ij^B perp); sin of the mismatch, weighted by
    # |omega z_ij|^2 and faded out when that is below the noise level C_PSI_VREF.
    tc = cfg[E.C_PSI_TAU]
    if state[E.S_STAGE] == E.STAGE_J_FIT:
        # while J is fitted on psi, lock to the directions 4x more slowly: the lag this
        # causes is orthogonal to the regressor over whole periods, the noise is not
        tc *= 4.0
    if tc > 0.0:
        # predicted w_ij = omega z_ij^perp; (omega z^perp) x w = -omega (z . w)
        _cross, dot = world_sums(cross_b, dot_b, c, s)
        num = -w * dot
        den = w * w * zz + cnt * cfg[E.C_PSI_VREF] ** 2
        if den > 0.0:
            psi_new = psi + min((ts - t_prev) / tc, 1.0) * num / den
            c, s = rotated(c, s, psi_new - psi, psi_new)
            psi = psi_new
    state[E.S_PSI] = psi
    state[E.S_PSI_CS] = psi
    state[E.S_PSI_CS + 1] = c
    state[E.S_PSI_CS + 2] = s
    state[E.S_TPSI] = ts
    state[E.S_WPAIR] = w
    return c, s
