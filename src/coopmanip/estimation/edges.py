"""Step 1 of Sec. IV-A: the relative position ``z_ij`` of every graph edge.

Excitation (``estimation/probe.py``, which also adapts it): every robot applies the same
local torque ``tau_i = tau_0 sin(2 pi t / T1)`` and no force, so the load spins in place
(``F = 0``) with
``omega(t) = (n tau_0 T1 / (2 pi J)) (1 - cos(2 pi t / T1)) >= 0`` starting from rest:
the rotation rate never changes sign and returns to zero at ``T1``.

Fit (docs/paper-notes.md, "Step 1"): with ``w_ij = v~_i - v~_j = omega z_ij^perp`` and
``omega > 0`` the
unit axis of the edge is ``a = -w_hat^perp`` and ``z_ij(t) = d_ij a(t)`` with a constant
``d_ij = |z_ij|``. Integrating, ``I(t) = int w_ij = d_ij a(t) - z_ij(t_a)``. Both sides go
through the *same* first-order low-pass (time constant ``C_FTAU``; none when 0), so they
carry the same lag; the filter's shrink of the circle and the axis noise are corrected
afterwards (``fit_length``). ``d_ij`` is the least-squares slope of ``I_f`` on ``a`` with a
constant intercept over ``[t_a, t_b]`` = ``[0.3, 0.8] T1``, each sample weighted by
``|w_f|^2`` (the axis of a slowly turning edge is noisy). The slow start is left out: it
adds integrated noise and little signal (measured at sigma = 0.2: median |z_i error|
3.4 cm from ``t_a = 0.1 T1``, 2.2 cm from ``0.3 T1``). The axis filter runs from ``t = 0``
so it has settled at ``t_a``. The integral is a trapezoid sum of the same-time samples,
so the noise-free fit is exact to O(dt^2).

Frame B is the load's attitude at ``t_m = t_0 + FIT_MID (T1 - t_0)``, the weighted median
of the fit's weights. The fit's integral starts at ``t_s = t_a - SETTLE tau`` (``t_a``
without filter), so the filter's start-up transient has died out by ``t_a``; its intercept
is ``-z_ij(t_s)`` (a constant, so it passes the filter without lag) plus the window mean of
the integrated noise, a random walk from ``t_s``. The raw integral at ``t_m`` less the
intercept is ``z_ij(t_m)`` with that random walk referred to ``t_m``: about 0.4x the std
(on paper-n10's line graph the worst robot's z_i error, median over seeds, fell from 4.5
to about 2.4 cm). It is scaled to the fitted length ``d_ij``. ``psi_hat(t_b)`` is the
circular mean over the robot's edges of
the angle from ``z_ij^B`` to the filtered axis, plus the filter's lag ``atan(omega tau)``.

At ``t_b`` the step reports the predicted relative error of its weakest edge vector,
against ``STEP1_REL_NEEDED``: that of the length, ``sqrt(2 sigma^2 / (N P var(a)))`` (``N``
samples of power ``P``, ``var(a)`` the spread of the edge's axis over the window), and that
of the direction, ``sigma window / (|z_ij| sqrt(6 N))`` (``_fit_edge``), in quadrature.

The two ends of an edge see the same samples (negated), so they compute the same
``d_ij``; to be exact under packet loss the lower-indexed robot's ``z_ij^B`` is adopted
by both (Step 2 starts with that agreement).
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit, njit_inline
from coopmanip.estimation import layout as E
from coopmanip.robot import layout as L

__all__ = ["FIT_POWER", "fit_length", "step1_agree", "step1_update", "wf_noise"]

FIT_START = 0.3  #: t_a as a fraction of the excitation profile [t_0, T1]
FIT_END = 0.8  #: t_b alike
#: frame B's instant t_m alike: the weighted median of the fit's weights (1 - cos)^2 over
#: [FIT_START, FIT_END], where the edge's position is best known from the window
FIT_MID = 0.51
#: mean over [FIT_START, FIT_END] of the squared normalised rate ((1 - cos)/2)^2
FIT_POWER = 0.6777
SETTLE = 6.0  #: the fit's filtered integral starts this many time constants before t_a


@njit_inline
def wf_noise(cfg: np.ndarray) -> float:
    """The noise power of an edge's low-passed relative velocity ``w_f`` (m^2/s^2, both
    components): two sensors' ``sigma^2`` per component through Step 1's first-order
    filter (time constant ``C_FTAU``, one sample per control step)."""
    dt = cfg[L.C_DT]
    alpha = dt / (cfg[E.C_FTAU] + dt)
    return 4.0 * cfg[E.C_SIG] ** 2 * alpha / (2.0 - alpha)


@njit
def fit_length(state: np.ndarray, b: int, d_f: float, tau: float, noise: float) -> float:
    """The edge length ``d`` (m) from the slope ``d_f`` of the filtered fit of the edge
    block at ``state[b:]``, unbiased to second order in the filter's lag and axis noise.

    ``tau`` is the filter's time constant (s), ``noise`` the filtered noise power of
    ``w_f`` (m^2/s^2, both components). The LS slope with intercept is the mean of the
    radius ``r(t)`` of the fitted curve with the weights ``u = |w_f|^2 (1 - a_bar . a)``
    (``a_bar`` the weighted mean axis). At a rate ``omega`` the first-order low-pass turns
    the edge's circle ``z = d e^(i theta)`` into one of radius
    ``d / sqrt(1 + (omega tau)^2)`` (the axis ``a`` lags by the same angle as the filtered
    integral, so the fit sees the smaller radius), so ``d = d_f sqrt(1 + tau^2 <omega^2>_u)``
    with ``omega = |w_f| / d_f`` (exact for the filtered pair). The noisy axis projects the
    integral with ``cos(delta)``, ``delta`` its angle error, of variance
    ``(noise / 2) / |w_f|^2``: ``<1 - delta^2 / 2>_u`` is divided out. Exact (``d_f``)
    without filter and noise.
    """
    sw = state[b + E.E_SW]
    nn = state[b + E.E_N]
    if not (d_f > 0.0 and sw > 0.0):
        return d_f
    abx = state[b + E.E_SA] / sw
    aby = state[b + E.E_SA + 1] / sw
    su = sw * (1.0 - abx * abx - aby * aby)  # sum of the weights u
    if not su > 0.0:
        return d_f
    su2 = state[b + E.E_SW2] - abx * state[b + E.E_SW2A] - aby * state[b + E.E_SW2A + 1]
    om2 = su2 / su / (d_f * d_f)
    # sum of u delta^2 ~ (noise / 2) sum (1 - a_bar . a)
    sd2 = 0.5 * noise * (nn - abx * state[b + E.E_SA0] - aby * state[b + E.E_SA0 + 1])
    return d_f * np.sqrt(1.0 + tau * tau * om2) / (1.0 - 0.5 * sd2 / su)


@njit_inline
def _feed_edge(
    state: np.ndarray, b: int, ts: float, ts0: float, tm: float, alpha: float, dt: float
) -> bool:
    """One fresh pair (time ``ts``) of the edge block at ``state[b:]``: the axis filter,
    the raw integral (restarted at the fit's start ``ts0``), its low-passed copy and frame
    B's sample at ``tm``. Returns whether the pair belongs to the fit's integral."""
    wx = state[b + E.E_W]
    wy = state[b + E.E_W + 1]
    # the axis filter runs from the start of Step 1 so it has settled by t_a
    state[b + E.E_WF] += alpha * (wx - state[b + E.E_WF])
    state[b + E.E_WF + 1] += alpha * (wy - state[b + E.E_WF + 1])
    if ts < ts0:
        # raw integral since the start (the probe's signal); restarted at t_s
        if state[b + E.E_TLAST] >= 0.0:
            h = (state[b + E.E_STAMP] - state[b + E.E_TLAST]) * dt
            state[b + E.E_IR] += 0.5 * h * (wx + state[b + E.E_WLAST])
            state[b + E.E_IR + 1] += 0.5 * h * (wy + state[b + E.E_WLAST + 1])
        return False
    if state[b + E.E_HAVE] <= 0.0:
        state[b + E.E_IR] = 0.0
        state[b + E.E_IR + 1] = 0.0
        state[b + E.E_IF] = 0.0
        state[b + E.E_IF + 1] = 0.0
        for q in range(2):  # slots shared with the consensus: clear before use
            state[b + E.E_SW2A + q] = 0.0
            state[b + E.E_SA0 + q] = 0.0
        state[b + E.E_TM] = -1.0
        state[b + E.E_HAVE] = 1.0
    else:
        h = (state[b + E.E_STAMP] - state[b + E.E_TLAST]) * dt
        state[b + E.E_IR] += 0.5 * h * (wx + state[b + E.E_WLAST])
        state[b + E.E_IR + 1] += 0.5 * h * (wy + state[b + E.E_WLAST + 1])
        state[b + E.E_IF] += alpha * (state[b + E.E_IR] - state[b + E.E_IF])
        state[b + E.E_IF + 1] += alpha * (state[b + E.E_IR + 1] - state[b + E.E_IF + 1])
    if state[b + E.E_TM] < 0.0 and ts >= tm:
        # frame B's instant: keep the raw (unlagged) integral, z_ij(t_m) - z_ij(t_s)
        state[b + E.E_IM] = state[b + E.E_IR]
        state[b + E.E_IM + 1] = state[b + E.E_IR + 1]
        state[b + E.E_TM] = ts
    return True


@njit_inline
def _add_fit_sample(state: np.ndarray, b: int) -> None:
    """Add the edge's filtered pair to its fit: weighted LS with intercept,
    ``I_f = d a + c``, weights ``|w_f|^2`` (noisy axes count less)."""
    fx = state[b + E.E_WF]
    fy = state[b + E.E_WF + 1]
    w2 = fx * fx + fy * fy
    if w2 <= 0.0:
        return
    nf = np.sqrt(w2)
    ax = fy / nf  # a = -w_hat^perp
    ay = -fx / nf
    state[b + E.E_SW] += w2
    state[b + E.E_SW2] += w2 * w2
    state[b + E.E_SW2A] += w2 * w2 * ax
    state[b + E.E_SW2A + 1] += w2 * w2 * ay
    state[b + E.E_SA0] += ax
    state[b + E.E_SA0 + 1] += ay
    state[b + E.E_N] += 1.0
    state[b + E.E_SA] += w2 * ax
    state[b + E.E_SA + 1] += w2 * ay
    state[b + E.E_SI] += w2 * state[b + E.E_IF]
    state[b + E.E_SI + 1] += w2 * state[b + E.E_IF + 1]
    state[b + E.E_SXX] += w2 * (ax * ax + ay * ay)
    state[b + E.E_SXY] += w2 * (state[b + E.E_IF] * ax + state[b + E.E_IF + 1] * ay)


@njit_inline
def _fit_edge(
    cfg: np.ndarray,
    state: np.ndarray,
    b: int,
    tau: float,
    noise: float,
    needed: float,
    window: float,
) -> tuple:
    """At ``t_b``: the edge's length ``E_D`` and ``z_ij^B`` (``E_ZB``) from its fit, if its
    rotation was seen (mean ``|w_f|^2`` above ``needed``). Returns the predicted relative
    errors ``(vector, length)`` of the edge (inf when the fit gave no positive length): the
    vector's is that of its length and that of its direction in quadrature.

    The direction comes from the fit's intercept, whose error is the integrated noise
    referred to ``t_m``: a random walk of ``2 sigma^2 h`` per sample of spacing
    ``h = window / N`` per component, whose deviation from its weighted window mean has a
    variance of about ``window / 12`` of that rate (a Brownian motion against its mean over
    the window, taken at the middle). Across the edge this is ``sigma window / sqrt(6 N)``
    metres whatever the edge's length (measured on rings of 10, 100 and 300 robots of
    paper-n10: 0.011 m, against 0.0115 m predicted), so a short edge's direction is poor
    however well its length is known, and a longer window does not sharpen it."""
    fx = state[b + E.E_WF]
    fy = state[b + E.E_WF + 1]
    nf = np.sqrt(fx * fx + fy * fy)
    sw = state[b + E.E_SW]
    nn = state[b + E.E_N]
    power = sw / nn if nn > 0.0 else 0.0
    # predicted relative error of the length: noise 2 sigma^2 per sample component
    # against the summed signal power N P (amplitude estimation), divided by the
    # spread of the axis over the window (a short arc leaves d and the intercept
    # confounded: var(a) ~ arc^2 / 12)
    sxx_ = state[b + E.E_SXX] - (state[b + E.E_SA] ** 2 + state[b + E.E_SA + 1] ** 2) / sw
    var_a = sxx_ / sw if sw > 0.0 else 0.0
    eps = np.inf
    if power > needed and var_a > 0.0:
        eps = np.sqrt(2.0 * cfg[E.C_SIG] ** 2 / (nn * power) / min(var_a, 1.0))
    # rotation seen? mean |w_f|^2 must stand well above the filtered noise power
    if state[b + E.E_HAVE] <= 0.0 or nf <= 0.0 or sw <= 0.0 or not power > needed:
        return np.inf, np.inf
    sxx = state[b + E.E_SXX] - (state[b + E.E_SA] ** 2 + state[b + E.E_SA + 1] ** 2) / sw
    sxy = (
        state[b + E.E_SXY]
        - (state[b + E.E_SI] * state[b + E.E_SA] + state[b + E.E_SI + 1] * state[b + E.E_SA + 1])
        / sw
    )
    if not sxx > 1e-12 * sw:
        return np.inf, np.inf
    d = fit_length(state, b, sxy / sxx, tau, noise)
    state[b + E.E_D] = d
    if not d > 0.0:
        return np.inf, np.inf  # no length: Step 2.1 flags the edge as not fitted
    eps_dir = cfg[E.C_SIG] * window / (d * np.sqrt(6.0 * nn))
    # the LS intercept is c = -z_ij(t_s) (a constant, so it passes the filter unlagged)
    # plus the window mean of the integrated noise. Frame B = the load at t_m:
    # z_ij(t_m) = I(t_m) - c, the raw integral at t_m less the intercept, whose noise is
    # the integrated noise between t_m and the window's samples (about 0.4x the
    # intercept's own, referred to t_s); scaled to the fitted length d
    cx = (state[b + E.E_SI] - d * state[b + E.E_SA]) / sw
    cy = (state[b + E.E_SI + 1] - d * state[b + E.E_SA + 1]) / sw
    if state[b + E.E_TM] >= 0.0:
        cx -= state[b + E.E_IM]
        cy -= state[b + E.E_IM + 1]
    nc = np.sqrt(cx * cx + cy * cy)
    if nc > 0.0:
        state[b + E.E_ZB] = -cx * d / nc
        state[b + E.E_ZB + 1] = -cy * d / nc
    return np.sqrt(eps * eps + eps_dir * eps_dir), eps


@njit_inline
def _attitude_at_tb(state: np.ndarray, n_in: int, tau: float) -> tuple:
    """``(psi_hat(t_b), omega)``: each fitted edge's filtered axis has turned from
    ``z_ij^B`` by ``psi(t_b) - atan(omega tau)`` (the filter's lag); the circular mean over
    the edges, and the mean of their rates (rad, rad/s)."""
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
    return psi + np.arctan(w * tau), w


@njit
def step1_update(cfg: np.ndarray, state: np.ndarray, n_in: int, ts: float, dt: float) -> None:
    """Feed the fresh pairs (time ``ts``) into each edge's filters and LS sums; at
    ``t_b`` finish the fit and define frame B and ``psi_hat``."""
    t1 = cfg[E.C_T1]
    t0 = state[E.S_G1START]
    ta = t0 + FIT_START * (t1 - t0)
    tb = t0 + FIT_END * (t1 - t0)
    tm = t0 + FIT_MID * (t1 - t0)
    if state[E.S_PSI_OK] > 0.0:
        return
    tau = cfg[E.C_FTAU]
    alpha = dt / (tau + dt)
    # the fit's integral and its filter start SETTLE filter time constants before t_a,
    # once the profile is final, so the filter's start-up transient has died out by t_a
    ts0 = max(ta - SETTLE * tau, t0) if state[E.S_PROBE_DONE] == 2.0 else ta
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        if state[b + E.E_FRESH] <= 0.0:
            continue
        if _feed_edge(state, b, ts, ts0, tm, alpha, dt) and ts >= ta:
            _add_fit_sample(state, b)
    if ts >= tb:
        noise = wf_noise(cfg)
        needed = E.STEP1_SNR_NEEDED * noise + 1e-12
        worst = 0.0  # largest predicted relative error of an edge vector
        worst_len = 0.0  # ... and of an edge length
        for sl in range(n_in):
            b = E.S_EDGE + sl * E.EW
            e_vec, e_len = _fit_edge(cfg, state, b, tau, noise, needed, tb - ta)
            worst = max(worst, e_vec)
            worst_len = max(worst_len, e_len)
        psi, w = _attitude_at_tb(state, n_in, tau)
        state[E.S_PSI] = psi
        state[E.S_INFO] = worst if n_in > 0 else np.inf
        state[E.S_STEP1_LEN] = worst_len if n_in > 0 else np.inf
        state[E.S_INFO + 1] = E.STEP1_REL_NEEDED
        state[E.S_TPSI] = ts
        state[E.S_WPAIR] = w
        state[E.S_PSI_OK] = 1.0


@njit
def step1_agree(cfg: np.ndarray, state: np.ndarray, inbox: np.ndarray, n_in: int) -> None:
    """Adopt the lower-indexed end's ``z_ij^B`` on every edge (exact antisymmetry).

    A neighbour's message holds one (id, z^B) entry per edge of the sender, as many as its
    live length covers (none before the sender's fit has ended)."""
    me = cfg[0]  # C_INDEX
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        j = state[b + E.E_ID]
        if j < 0 or j > me:
            continue
        nq = min(max((int(inbox[sl, L.MSG_LEN]) - E.MSG_EDGES) // 3, 0), E.DMAX)
        for q in range(nq):
            mb = E.MSG_EDGES + 3 * q
            if inbox[sl, mb] == me and not np.isnan(inbox[sl, mb + 1]):
                state[b + E.E_ZB] = -inbox[sl, mb + 1]
                state[b + E.E_ZB + 1] = -inbox[sl, mb + 2]
                break
