"""Step 2 of Sec. IV-A: ``z_i`` and ``S`` (2.1), the rotation rate (2.2) and ``J`` (2.3).

- **2.1** Distributed centroid estimation (Aragues et al. 2012) in frame B:
  ``x_i <- x_i + sum_j w_ij (x_j - x_i + z_ij^B)`` from ``x_i = 0`` (Metropolis weights).
  Since ``z_ji^B = -z_ij^B`` exactly (Step 1 agreement) the iteration converges to
  ``z_i^B + c`` with a common offset ``c`` (zero when no message is lost). A loss-robust
  average consensus of ``(x_i, |x_i|^2)`` then gives ``c`` and ``S``:
  ``z_i^B = x_i - mean(x)``, ``S = n (mean |x|^2 - |mean x|^2)``.
- **2.2** The rotation rate is each robot's edge estimate (``estimation.common``).
- **2.3** Excitation ``f_i = k_z cos(nu (t - t_0)) z_i_hat^perp`` (the paper's): zero net
  force and torque ``k_z sum z_i.z_i_hat ~ k_z S cos(nu (t - t_0))``, so
  ``J omega(t) = J omega_0 + Phi(t)`` with the regressor ``Phi = k_z S_hat sum cos dt`` (the
  zero-order-hold impulse). Its flaw: an error in ``z_i_hat`` along ``z_i`` biases the
  torque the robots assume (measured: 0.5 % in J for 3 cm errors). By default the robots
  therefore apply local torques ``tau_J cos(...)`` instead (``C_JTAU > 0``), whose team
  torque ``n tau_J cos(...)`` is known exactly. ``J`` is then fitted on the *attitude*,
  ``psi(t) = psi_0 + omega_0 (t - t_0) + Phi2(t) / J`` with the zero-order-hold double
  integral ``Phi2`` of the team torque, the attitude measured sample by sample from the
  direction of the robot's own contact velocity (``attitude_sample``): it has no length
  scale, whereas ``omega_hat`` and its integral inherit the relative error of the edge
  lengths one for one. ``1/J`` is the weighted least-squares coefficient of ``Phi2``;
  the team agrees on the information-weighted average of the local ``1/J_i`` (weights:
  the residual weighted spread of ``Phi2``, the information each robot's fit holds),
  fused with the fit on the integrated ``psi_hat`` (``fuse_inertia``).
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit, njit_inline
from coopmanip.estimation import layout as E
from coopmanip.estimation.averaging import avg_value
from coopmanip.estimation.common import attitude_cos_sin, metropolis, omega_from_edges, own_get
from coopmanip.model.geometry import anchored_cos_sin
from coopmanip.robot import layout as L

__all__ = [
    "attitude_sample",
    "centroid_step",
    "fuse_inertia",
    "reg5_add",
    "reg5_solve",
    "spin_excitation",
    "spin_torque",
    "walk_variance",
    "whole_periods",
]


@njit
def centroid_step(cfg: np.ndarray, state: np.ndarray, inbox: np.ndarray, n_in: int, k: int) -> None:
    """One Jacobi round of the centroid estimator (frame B).

    ``x_i += sum_j w_ij (x_j(q) - x_i(q) + z_ij^B)`` where ``q`` is the round the
    neighbour's value was sent in and ``x_i(q)`` this robot's own value of that round (from
    its history): each edge's two terms then cancel in the team sum, so ``sum x_i = 0``
    holds under any latency and packet loss, and ``x_i -> z_i^B``. With a latency of ``L``
    rounds the step is scaled by ``1/(2L - 1)``: the delayed iteration
    ``x(r+1) = x(r) - g W x(r-L) + b`` is stable for ``g mu_max < 2 sin(pi / (2(2L+1)))``.
    """
    di = cfg[E.C_DEG]
    g = 1.0 / (2.0 * cfg[E.C_LAT] - 1.0)
    ax = 0.0
    ay = 0.0
    for sl in range(n_in):
        if inbox[sl, L.MSG_VALID] <= 0.0:
            continue
        q = int(inbox[sl, E.MSG_STAMP])
        if q < k - (E.NOWN - 1) or q > k or q < state[E.S_CX_K0]:
            continue
        ob = E.S_OWN + (q % E.NOWN) * E.OWN_W + E.OWN_CX
        b = E.S_EDGE + sl * E.EW
        w = metropolis(di, inbox[sl, E.MSG_DEG])
        ax += w * (inbox[sl, E.MSG_CX] - state[ob] + state[b + E.E_ZB])
        ay += w * (inbox[sl, E.MSG_CX + 1] - state[ob + 1] + state[b + E.E_ZB + 1])
    state[E.S_CX] += g * ax
    state[E.S_CX + 1] += g * ay


@njit
def whole_periods(nu: float, duration: float) -> float:
    """The angular frequency nearest ``nu`` with a whole number (>= 1) of periods in
    ``duration``: the excitation then returns the load's twist to where it started."""
    k = max(1.0, np.round(nu * duration / (2.0 * np.pi)))
    return 2.0 * np.pi * k / duration


@njit_inline
def _spin_cos(cfg: np.ndarray, state: np.ndarray, t: float, t0: float, t1: float) -> float:
    """``cos(nu (t - t0))`` of the Steps 2-3 spin profile (``nu`` rounded to whole periods
    of ``[t0, t1)``), from the anchor ``S_EXC_CS`` of ``state``."""
    c, _s = anchored_cos_sin(state, E.S_EXC_CS, whole_periods(cfg[E.C_NU], t1 - t0) * (t - t0))
    return c


@njit
def spin_excitation(
    cfg: np.ndarray,
    state: np.ndarray,
    t: float,
    t0: float,
    t1: float,
    c: float,
    s: float,
    wrench: np.ndarray,
    gain: float,
) -> float:
    """Add ``gain k_z cos(nu (t - t0)) z_i_hat^perp`` (world, N) to ``wrench`` for a window
    ``[t0, t1)`` (``nu`` rounded to whole periods); return the team's angular impulse
    rate ``gain k_z S_hat cos(...)`` (N m) this robot assumes. The cosine comes from the
    anchor ``S_EXC_CS`` of ``state``."""
    cp = _spin_cos(cfg, state, t, t0, t1)
    g = gain * cfg[E.C_KZ] * cp
    return _spin_forces(state, g, c, s, wrench)


@njit
def spin_torque(
    cfg: np.ndarray,
    state: np.ndarray,
    t: float,
    t0: float,
    t1: float,
    wrench: np.ndarray,
    gain: float,
) -> float:
    """Step 2.3 with local torques: ``tau_i = gain tau_J cos(nu (t - t0))``; return the
    team's torque ``n gain tau_J cos(...)`` (N m). Known exactly, whatever the geometry
    estimates (``gain`` is the team's agreed excitation gain). The cosine comes from the
    anchor ``S_EXC_CS`` of ``state``."""
    cp = _spin_cos(cfg, state, t, t0, t1)
    g = gain * cfg[E.C_JTAU] * cp
    wrench[2] += g
    return cfg[L.C_N] * g


@njit
def _spin_forces(state: np.ndarray, g: float, c: float, s: float, wrench: np.ndarray) -> float:
    """Add ``g z_i_hat^perp`` (world, N) to ``wrench``; return ``g S_hat`` (N m)."""
    zx = c * state[E.S_ZIB] - s * state[E.S_ZIB + 1]
    zy = s * state[E.S_ZIB] + c * state[E.S_ZIB + 1]
    wrench[0] += -g * zy
    wrench[1] += g * zx
    return g * state[L.S_S_HAT]


NR5 = 5  #: regressors of the Step 2.3 attitude fit: 1, t, Phi2, and v_C (2)


@njit
def _r5_index(a: int, b: int) -> int:
    """Index of entry ``(a, b)``, ``a <= b``, of the packed upper triangle (5 x 5)."""
    return a * NR5 - a * (a - 1) // 2 + (b - a)


@njit
def reg5_add(
    state: np.ndarray, base: int, w: float,
    x0: float, x1: float, x2: float, x3: float, x4: float, y: float,
) -> None:  # fmt: skip
    """Add ``w x x^T`` (packed upper triangle, 15 floats) and ``w x y`` (5 floats) at
    ``state[base:]``, ``x = (x0, ..., x4)``."""
    for a in range(NR5):
        xa = x0 if a == 0 else x1 if a == 1 else x2 if a == 2 else x3 if a == 3 else x4
        for b in range(a, NR5):
            xb = x0 if b == 0 else x1 if b == 1 else x2 if b == 2 else x3 if b == 3 else x4
            state[base + _r5_index(a, b)] += w * xa * xb
        state[base + 15 + a] += w * xa * y


@njit
def reg5_solve(state: np.ndarray, base: int, scratch: int) -> bool:
    """Solve the weighted normal equations at ``state[base:]`` in place (symmetric
    Gaussian elimination; the matrix is positive definite): afterwards
    ``state[base + 15 + a]`` holds coefficient ``a`` and ``state[scratch + 2]`` the entry
    of ``(X^T W X)^-1`` of regressor 2 (``Phi2``), with ``state[scratch:scratch + 5]`` as
    work space. False if the matrix is singular (the sums are then garbage)."""
    for a in range(NR5):
        state[scratch + a] = 1.0 if a == 2 else 0.0
    scale = 0.0
    for a in range(NR5):
        scale = max(scale, abs(state[base + _r5_index(a, a)]))
    if not scale > 0.0:
        return False
    for c in range(NR5):
        piv = state[base + _r5_index(c, c)]
        if not piv > 1e-14 * scale:
            return False
        for r in range(c + 1, NR5):
            f = state[base + _r5_index(c, r)] / piv
            for k in range(r, NR5):
                state[base + _r5_index(r, k)] -= f * state[base + _r5_index(c, k)]
            state[base + 15 + r] -= f * state[base + 15 + c]
            state[scratch + r] -= f * state[scratch + c]
    for c in range(NR5 - 1, -1, -1):
        piv = state[base + _r5_index(c, c)]
        for k in range(c + 1, NR5):
            u = state[base + _r5_index(c, k)]
            state[base + 15 + c] -= u * state[base + 15 + k]
            state[scratch + c] -= u * state[scratch + k]
        state[base + 15 + c] /= piv
        state[scratch + c] /= piv
    return True


@njit
def attitude_sample(
    cfg: np.ndarray, state: np.ndarray, n_in: int, stamp: int, ts: float, tm: float
) -> None:
    """Add one Step 2.3 sample (pair time ``ts``) to the attitude regression of ``J``.

    The regressand is the attitude *measured by the direction of the robot's own contact
    velocity*, not the integral of ``omega_hat`` (which inherits the relative error of
    the Step 1 edge lengths one for one). During Step 2.3 ``v~_i = v_C + omega
    (R(psi) r_i)^perp + noise`` with ``r_i = z_i + z_C`` and ``v_C`` constant (no net
    force). With ``psi_p`` the attitude predicted from the previous pair, ``omega_p`` its
    rate and ``z = R(psi_p) z_i^B``,
    ``y = psi_p - z . v~_i / (omega_p |z|^2) = psi + c_i + v_C . x_v + noise`` to first order
    in ``psi - psi_p``, whatever the length scale of ``z_i``: ``c_i`` is a constant (the
    angle from ``z_i`` to ``r_i``), ``x_v = -z / (omega_p |z|^2)`` and the noise has the
    variance ``sigma^2 / (omega^2 |z|^2)``; the sample is weighted by the inverse (up to
    ``sigma^2``), ``omega_p^2 |z|^2``. The lever arm is the contact's distance from the
    centroid (metres), and every robot's own noise is independent of the others'.
    Model: ``y = c + omega_0 (ts - tm) + Phi2(ts) / J + v_C . x_v`` (``reg5_*``).

    ``psi_p`` and ``omega_p`` come from earlier samples only, so weight and regressand
    are independent of this sample's noise (a weight that shares it biases the fit).
    ``omega_p`` is the pair rate low-passed (time constant ``C_FTAU``) with its lag
    compensated (``2 LPF - LPF^2``, exact to O(tau^2)): a noisy ``omega_p`` would give
    weight to samples near the rate's zero crossings, where ``y`` only repeats ``psi_p``
    (the integral of ``omega_hat``, with its drift and length scale). Without noise the
    rate is this pair's own edge rate, exact.
    """
    wp = state[E.S_WPAIR]
    psi = state[E.S_PSI] + wp * (ts - state[E.S_TPSI])
    if cfg[E.C_SIG] > 0.0:
        dt = cfg[L.C_DT]
        alpha = dt / (cfg[E.C_FTAU] + dt)
        f = E.S_WJF
        if np.isnan(state[f]):
            state[f] = wp
            state[f + 1] = wp
        state[f] += alpha * (wp - state[f])
        state[f + 1] += alpha * (state[f] - state[f + 1])
        w = 2.0 * state[f] - state[f + 1]
        # spread of the pair rate about its low-passed value (walk_variance)
        state[E.S_REG + 6] += (wp - w) ** 2
        state[E.S_REG + 7] += 1.0
    else:
        w = omega_from_edges(state, n_in, psi)
        if np.isnan(w):
            return
    c, s = attitude_cos_sin(state, psi)
    zx = c * state[E.S_ZIB] - s * state[E.S_ZIB + 1]
    zy = s * state[E.S_ZIB] + c * state[E.S_ZIB + 1]
    zz = zx * zx + zy * zy
    wt = w * w * zz
    if not wt > 0.0:
        return
    dot = zx * own_get(state, stamp, E.OWN_VX) + zy * own_get(state, stamp, E.OWN_VX + 1)
    y = psi - dot / (w * zz)
    p2 = own_get(state, stamp, E.OWN_P)
    reg5_add(state, E.S_REG5, wt, 1.0, ts - tm, p2, -zx / (w * zz), -zy / (w * zz), y)


@njit
def fuse_inertia(cfg: np.ndarray, state: np.ndarray) -> float:
    """The team's ``J`` (kg m^2) from the averages of Step 2.3's window (``STAGE_J_AVG``).

    Two independent estimates of ``1/J``: from the direction-measured attitude (no length
    scale; information ``n avg(I_i) / sigma^2``, each robot's own measurements) and
    from the integrated ``psi_hat``, whose error is the team's edge-length scale error of
    Step 1 (variance ``avg(eps_i^2) / (n - 1)``, ``eps_i`` the predicted relative error
    of robot i's weakest edge, over at least ``n - 1`` edges) plus the random walk of the
    integrated rate noise (``walk_variance``). Fused by inverse variance:
    with many edges the directions dominate, with few (paper-n4) the carried-over scale.
    Noise-free (``sigma = 0``): the directions alone.
    """
    n = cfg[L.C_N]
    a = avg_value(state, 1)
    bd = avg_value(state, 0) / a if a > 0.0 else np.nan
    sig = cfg[E.C_SIG]
    bi = avg_value(state, 2)
    e2 = avg_value(state, 3)
    have_d = bd > 0.0
    have_i = bi > 0.0 and e2 > 0.0 and sig > 0.0
    if have_d and have_i:
        i_d = n * a / (sig * sig)
        i_i = 1.0 / (bi * bi * e2)
        b = (i_d * bd + i_i * bi) / (i_d + i_i)
    elif have_d:
        b = bd
    elif bi > 0.0:
        b = bi
    else:
        return np.nan
    return 1.0 / b if b > 0.0 else np.nan


@njit
def walk_variance(cfg: np.ndarray, state: np.ndarray, b: float) -> float:
    """Relative variance of the fit of ``1/J`` (``b``) on the integrated ``psi_hat`` due
    to the random walk of the integrated rate noise.

    With white rate noise of variance ``s^2`` per sample (measured in the window: the
    spread of the pair rate about its low-passed value) and the regressor ``Phi2``
    residualised to ``x`` (``-A cos(nu t)`` over whole periods), the coefficient's
    variance is ``s^2 / (nu^2 sum x^2)``, times ``nu^2 / (nu^2 + 1 / t_c^2)``: the pull
    towards the edge directions (time constant ``t_c``) removes the slower part of the
    walk. 0 without noise or data.
    """
    cnt = state[E.S_REG + 7]
    r = E.S_REGI
    nn = state[r]
    if not (cnt > 0.0 and nn > 3.0 and b > 0.0):
        return 0.0
    s2 = state[E.S_REG + 6] / cnt
    axx = state[r + 3] - state[r + 1] ** 2 / nn
    axy = state[r + 4] - state[r + 1] * state[r + 2] / nn
    ayy = state[r + 5] - state[r + 2] ** 2 / nn
    sxx = ayy - axy * axy / axx if axx > 0.0 else 0.0
    t0 = cfg[E.C_T1] + 2 * cfg[E.C_WIN]
    nu = whole_periods(cfg[E.C_NU], cfg[E.C_T2] - cfg[E.C_WIN] - t0)
    if not (sxx > 0.0 and nu > 0.0):
        return 0.0
    tc = 4.0 * cfg[E.C_PSI_TAU]  # the lock of Step 2.3 (common.propagate_attitude)
    lock = nu * nu / (nu * nu + 1.0 / (tc * tc)) if tc > 0.0 else 1.0
    return lock * s2 / (nu * nu * sxx) / (b * b)
