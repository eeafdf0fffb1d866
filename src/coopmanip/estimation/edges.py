"""Step 1 of Sec. IV-A: the relative position ``z_ij`` of every graph edge.

Excitation: every robot applies the same local torque ``tau_i = tau_0 sin(2 pi t / T1)``
and no force, so the load spins in place (``F = 0``) with
``omega(t) = (n tau_0 T1 / (2 pi J)) (1 - cos(2 pi t / T1)) >= 0`` starting from rest:
the rotation rate never changes sign and returns to zero at ``T1``.

Fit (docs/paper-notes.md, "Step 1"): with ``w_ij = v~_i - v~_j = omega z_ij^perp`` and
``omega > 0`` the
unit axis of the edge is ``a = -w_hat^perp`` and ``z_ij(t) = d_ij a(t)`` with a constant
``d_ij = |z_ij|``. Integrating, ``I(t) = int w_ij = d_ij a(t) - z_ij(t_a)``. Both sides go
through the *same* first-order low-pass (time constant ``C_FTAU``; none when 0), so they
carry the same lag, and ``d_ij`` is the least-squares slope of ``I_f`` on ``a`` with a
constant intercept over ``[t_a, t_b]`` = ``[0.3, 0.8] T1``, each sample weighted by
``|w_f|^2`` (the axis of a slowly turning edge is noisy). The slow start is left out: it
adds integrated noise and little signal (measured at sigma = 0.2: median |z_i error|
3.4 cm from ``t_a = 0.1 T1``, 2.2 cm from ``0.3 T1``). The axis filter runs from ``t = 0``
so it has settled at ``t_a``. The integral is a trapezoid sum of the same-time samples,
so the noise-free fit is exact to O(dt^2).

Frame B is the load's attitude at ``t_a``: the fit's intercept is ``-z_ij(t_a)`` (a
constant, so it passes the filter without lag), scaled to the fitted length ``d_ij``; its
error is the window-averaged random walk of the integrated noise, far smaller than the
noise on one axis sample. ``psi_hat(t_b)`` is the circular mean over the robot's edges of
the angle from ``z_ij^B`` to the filtered axis, plus the filter's lag ``atan(omega tau)``.

The two ends of an edge see the same samples (negated), so they compute the same
``d_ij``; to be exact under packet loss the lower-indexed robot's ``z_ij^B`` is adopted
by both (Step 2 starts with that agreement).
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit
from coopmanip.estimation import layout as E

__all__ = ["step1_excitation", "step1_update", "step1_agree"]

FIT_START = 0.3  #: t_a / T1
FIT_END = 0.8  #: t_b / T1


@njit
def step1_excitation(t: float, cfg: np.ndarray, wrench: np.ndarray) -> None:
    """Step 1 wrench: no force, local torque ``tau_0 sin(2 pi t / T1)`` (N m)."""
    wrench[2] = cfg[E.C_TAU0] * np.sin(2.0 * np.pi * t / cfg[E.C_T1])


@njit
def step1_update(cfg: np.ndarray, state: np.ndarray, n_in: int, ts: float, dt: float) -> None:
    """Feed the fresh pairs (time ``ts``) into each edge's filters and LS sums; at
    ``t_b`` finish the fit and define frame B and ``psi_hat``."""
    t1 = cfg[E.C_T1]
    ta = FIT_START * t1
    tb = FIT_END * t1
    if state[E.S_PSI_OK] > 0.0:
        return
    tau = cfg[E.C_FTAU]
    alpha = dt / (tau + dt)
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        if state[b + E.E_FRESH] <= 0.0:
            continue
        wx = state[b + E.E_W]
        wy = state[b + E.E_W + 1]
        # the axis filter runs from the start of Step 1 so it has settled by t_a
        state[b + E.E_WF] += alpha * (wx - state[b + E.E_WF])
        state[b + E.E_WF + 1] += alpha * (wy - state[b + E.E_WF + 1])
        if ts < ta:
            continue
        if state[b + E.E_HAVE] <= 0.0:
            state[b + E.E_IR] = 0.0
            state[b + E.E_IR + 1] = 0.0
            state[b + E.E_IF] = 0.0
            state[b + E.E_IF + 1] = 0.0
            state[b + E.E_HAVE] = 1.0
        else:
            h = (state[b + E.E_STAMP] - state[b + E.E_TLAST]) * dt
            state[b + E.E_IR] += 0.5 * h * (wx + state[b + E.E_WLAST])
            state[b + E.E_IR + 1] += 0.5 * h * (wy + state[b + E.E_WLAST + 1])
            state[b + E.E_IF] += alpha * (state[b + E.E_IR] - state[b + E.E_IF])
            state[b + E.E_IF + 1] += alpha * (state[b + E.E_IR + 1] - state[b + E.E_IF + 1])
        fx = state[b + E.E_WF]
        fy = state[b + E.E_WF + 1]
        w2 = fx * fx + fy * fy
        if w2 <= 0.0:
            continue
        nf = np.sqrt(w2)
        ax = fy / nf  # a = -w_hat^perp
        ay = -fx / nf
        # weighted LS with intercept: I_f = d a + c, weights |w_f|^2 (noisy axes count less)
        state[b + E.E_SW] += w2
        state[b + E.E_N] += 1.0
        state[b + E.E_SA] += w2 * ax
        state[b + E.E_SA + 1] += w2 * ay
        state[b + E.E_SI] += w2 * state[b + E.E_IF]
        state[b + E.E_SI + 1] += w2 * state[b + E.E_IF + 1]
        state[b + E.E_SXX] += w2 * (ax * ax + ay * ay)
        state[b + E.E_SXY] += w2 * (state[b + E.E_IF] * ax + state[b + E.E_IF + 1] * ay)
    if ts >= tb:
        for sl in range(n_in):
            b = E.S_EDGE + sl * E.EW
            fx = state[b + E.E_WF]
            fy = state[b + E.E_WF + 1]
            nf = np.sqrt(fx * fx + fy * fy)
            sw = state[b + E.E_SW]
            if state[b + E.E_HAVE] <= 0.0 or nf <= 0.0 or sw <= 0.0:
                continue
            # rotation seen? mean |w_f|^2 must stand well above the filtered noise power
            noise = 4.0 * cfg[E.C_SIG] ** 2 * alpha / (2.0 - alpha)
            if not sw / state[b + E.E_N] > 25.0 * noise + 1e-12:
                continue
            sxx = state[b + E.E_SXX] - (state[b + E.E_SA] ** 2 + state[b + E.E_SA + 1] ** 2) / sw
            sxy = (
                state[b + E.E_SXY]
                - (
                    state[b + E.E_SI] * state[b + E.E_SA]
                    + state[b + E.E_SI + 1] * state[b + E.E_SA + 1]
                )
                / sw
            )
            if not sxx > 1e-12 * sw:
                continue
            d = sxy / sxx
            state[b + E.E_D] = d
            # frame B = the load at t_a: z_ij(t_a) = -c, the LS intercept (it is a constant,
            # so it passes the filter unlagged); scaled to the fitted length d
            cx = (state[b + E.E_SI] - d * state[b + E.E_SA]) / sw
            cy = (state[b + E.E_SI + 1] - d * state[b + E.E_SA + 1]) / sw
            nc = np.sqrt(cx * cx + cy * cy)
            if nc > 0.0:
                state[b + E.E_ZB] = -cx * d / nc
                state[b + E.E_ZB + 1] = -cy * d / nc
        # attitude at t_b relative to frame B: each edge's filtered axis has turned from
        # z_ij^B by psi(t_b) - atan(omega tau) (the filter's lag); circular mean over edges
        sx = 0.0
        sy = 0.0
        acc = 0.0
        cnt = 0.0
        for sl in range(n_in):
            b = E.S_EDGE + sl * E.EW
            d = state[b + E.E_D]
            if d > 0.0:
                fx = state[b + E.E_WF]
                fy = state[b + E.E_WF + 1]
                nf = np.sqrt(fx * fx + fy * fy)
                w = nf / d
                w = w * np.sqrt(1.0 + (w * tau) ** 2)
                acc += w
                cnt += 1.0
                ax = fy / nf
                ay = -fx / nf
                zx = state[b + E.E_ZB]
                zy = state[b + E.E_ZB + 1]
                # rotation from z^B to a: cos = z.a/|z|, sin = z x a / |z|
                sx += (zx * ax + zy * ay) / d
                sy += (zx * ay - zy * ax) / d
        w = acc / cnt if cnt > 0 else 0.0
        psi = np.arctan2(sy, sx) if cnt > 0 else 0.0
        state[E.S_PSI] = psi + np.arctan(w * tau)
        state[E.S_TPSI] = ts
        state[E.S_WPAIR] = w
        state[E.S_PSI_OK] = 1.0


@njit
def step1_agree(cfg: np.ndarray, state: np.ndarray, inbox: np.ndarray, n_in: int) -> None:
    """Adopt the lower-indexed end's ``z_ij^B`` on every edge (exact antisymmetry)."""
    me = cfg[0]  # C_INDEX
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        j = state[b + E.E_ID]
        if j < 0 or j > me:
            continue
        for q in range(E.DMAX):
            mb = E.MSG_EDGES + 3 * q
            if inbox[sl, mb] == me and not np.isnan(inbox[sl, mb + 1]):
                state[b + E.E_ZB] = -inbox[sl, mb + 1]
                state[b + E.E_ZB + 1] = -inbox[sl, mb + 2]
                break
