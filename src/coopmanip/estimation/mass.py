"""Step 4 of Sec. IV-A: the CoM velocity ``v_C`` and the mass ``m``.

``v_C_hat = v~_i - omega_hat (z_i_hat + z_C_hat)^perp`` (docs/paper-notes.md,
"Correction 2") is each robot's CoM velocity estimate (for the controller). With the
common force ``f_bar(t)`` applied by every robot, ``m v_C(t) = m v_C(t_0) + P(t)`` with the
noise-free regressor ``P = n sum f_bar(t_l) dt`` (zero-order-hold impulse, world frame).
``1/m`` is the least-squares slope on ``P``, common to both components (each with its own
intercept), of the *team mean* of ``u_i = v~_i - omega_hat_i z_C_hat^perp``: since
``mean(z_i) = 0``, ``mean(v_i) = v_C + omega z_C^perp``, so the long lever arms ``z_i``
(and the noise ``omega_hat`` carries along them) drop out. The regression is linear in
``u``: each robot sums its own ``u_i`` over the same samples (``mass_sample``) and the team
averages the four velocity sums by consensus; the sums of ``P`` are the same everywhere.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit
from coopmanip.estimation import layout as E
from coopmanip.estimation.common import attitude_cos_sin, min_flood, own_get
from coopmanip.robot import layout as L

__all__ = [
    "hold_rotation",
    "mass_sample",
    "probe4_step",
    "reg_mass_add",
    "reg_mass_slope",
    "reg_mass_speed",
]

#: rate (1/s) at which Step 4's torque brings the load's rotation rate to ``HOLD_OMEGA``
HOLD_RATE = 0.5
#: the rotation rate Step 4 holds, in units of the common force's rate ``nu_f``: turning
#: against the force keeps the load's attitude observable (the edges' velocity directions)
#: and far from the lock at ``omega = nu_f``, where the torque ``z_C x f_bar`` stops
#: averaging out and the load's rotation follows the force
HOLD_OMEGA = -0.5


@njit
def hold_rotation(
    cfg: np.ndarray,
    state: np.ndarray,
    n: float,
    c: float,
    s: float,
    fx: float,
    fy: float,
    wrench: np.ndarray,
) -> None:
    """Add Step 4's torque (N m) to ``wrench``: it cancels this robot's share of the torque
    the common force ``(fx, fy)`` (world, N) exerts about the CoM, ``z_C x f_bar`` with
    ``z_C = R(psi_hat) z_C^B`` (the team's ``n`` forces act at ``z_i + z_C``, and
    ``sum z_i = 0``), and brings the rotation rate to ``HOLD_OMEGA nu_f`` at ``HOLD_RATE``
    with the estimated inertia, ``-HOLD_RATE (J_hat / n) (omega_hat - HOLD_OMEGA nu_f)``.
    The sum is limited to the torque amplitude of the earlier steps' excitation
    (``S_GAINL`` times the larger of the Step 2.3 and Step 1 amplitudes).

    The mass regression corrects the team-mean velocity by ``omega_hat z_C_hat^perp``. A
    rotation rate that varies with the force (or follows it) turns the error of
    ``z_C_hat`` with the regressor and biases the slope seed by seed; at a steady rate
    away from ``nu_f`` that error averages out over the window. ``c, s`` are the cosine and
    sine of the attitude estimate now; nothing is added while ``J_hat`` is not positive.
    """
    J = state[L.S_J_HAT]
    if not J > 0.0:
        return
    zx = c * state[E.S_ZCB] - s * state[E.S_ZCB + 1]
    zy = s * state[E.S_ZCB] + c * state[E.S_ZCB + 1]
    w_ref = HOLD_OMEGA * cfg[E.C_NUF]
    tau = -(zx * fy - zy * fx) - HOLD_RATE * (J / n) * (state[E.S_WPAIR] - w_ref)
    # the earlier steps' torque amplitude, and always enough to cancel the force's torque
    cap = state[E.S_GAINL] * max(cfg[E.C_JTAU], cfg[E.C_TAU0]) + abs(zx * fy - zy * fx)
    wrench[2] += min(max(tau, -cap), cap)


#: Step 4's probe: at this fraction of its window the team predicts the window's signal ...
PROBE4_AT = 0.2
#: ... agrees on its minimum by flooding until this fraction ...
PROBE4_END = 0.24
#: ... and, if it falls short of this x the needed speed, raises the force to aim at it
PROBE4_AIM = 8.0


@njit
def probe4_step(
    cfg: np.ndarray, state: np.ndarray, inbox: np.ndarray, n_in: int, t: float, stamp: int
) -> None:
    """Step 4's probe (clock-driven, so the team decides at the same step): the force
    gain of Step 4 comes from Step 1's rotation, which says nothing of m, so a load heavy
    for its J would see too little acceleration. Each robot regresses its own
    ``v_C_hat`` (``S_VLOC``) on the impulse over the first ``PROBE4_AT`` of the window; the
    slope ``1/m`` times the radius of the impulse circle, ``n g f_bar / nu_f``, predicts the
    speed the mass fit will see (``reg_mass_speed``); the team floods the minimum; at
    ``PROBE4_END`` a prediction below ``PROBE4_AIM`` times the needed speed raises
    ``S_GAINF`` to aim at it (within ``C_GMAX`` and the force limit). The regression
    ``v = v_0 + P / m`` holds across the change (``P`` is the impulse applied), so the mass
    sums are kept."""
    done = state[E.S_PROBE_DONE]
    if done >= 4.0 or not cfg[E.C_SIG] > 0.0:
        return
    t0 = cfg[E.C_T3]
    t1 = cfg[E.C_T4] - cfg[E.C_WIN]
    dt = cfg[L.C_DT]
    if done < 3.0:
        if stamp >= 0 and stamp * dt >= t0:
            reg_mass_add(state, E.S_P4REG, own_get(state, stamp, E.OWN_P),
                         own_get(state, stamp, E.OWN_P + 1), state[E.S_VLOC],
                         state[E.S_VLOC + 1])  # fmt: skip
        if t >= t0 + PROBE4_AT * (t1 - t0):
            slope = reg_mass_slope(state, E.S_P4REG)
            r = cfg[L.C_N] * state[E.S_GAINF] * cfg[E.C_FBAR] / cfg[E.C_NUF]
            state[E.S_PROBE] = abs(slope) * r if np.isfinite(slope) else 0.0
            state[E.S_PROBE_DONE] = 3.0
        return
    min_flood(state, E.S_PROBE, inbox, n_in, E.MSG_PROBE)  # the team's weakest prediction
    if t < t0 + PROBE4_END * (t1 - t0):
        return
    state[E.S_PROBE_DONE] = 4.0
    aim = PROBE4_AIM * E.STEP4_SPEED_NEEDED * cfg[E.C_SIG]
    sp = state[E.S_PROBE]
    g = state[E.S_GAINF]
    if sp >= aim:
        return
    gmax = cfg[E.C_GMAX]
    fmax = cfg[L.C_FMAX]
    if fmax > 0.0 and cfg[E.C_FBAR] > 0.0:
        gmax = min(gmax, fmax / cfg[E.C_FBAR])
    gn = g * aim / sp if sp > 0.0 else gmax
    state[E.S_GAINF] = max(g, min(gn, gmax))


@njit
def mass_sample(state: np.ndarray, q: int, tq: float) -> None:
    """Add step ``q`` (time ``tq``, s) to this robot's Step 4 sums: its own measured
    velocity and impulse regressor of that step (ring buffer) and
    ``u = v~ - omega_hat (R(psi_hat) z_C^B)^perp`` with the attitude and rate
    extrapolated from the newest pair (world frame, m/s)."""
    w = state[E.S_WPAIR]
    psi = state[E.S_PSI] + w * (tq - state[E.S_TPSI])
    c, s = attitude_cos_sin(state, psi)
    zx = c * state[E.S_ZCB] - s * state[E.S_ZCB + 1]
    zy = s * state[E.S_ZCB] + c * state[E.S_ZCB + 1]
    ux = own_get(state, q, E.OWN_VX) + w * zy
    uy = own_get(state, q, E.OWN_VX + 1) - w * zx
    reg_mass_add(state, E.S_REG, own_get(state, q, E.OWN_P), own_get(state, q, E.OWN_P + 1), ux, uy)


@njit
def reg_mass_add(state: np.ndarray, base: int, px: float, py: float, vx: float, vy: float):
    """Accumulate one sample into the 9 sums at ``state[base:]``."""
    state[base] += 1.0
    state[base + 1] += px
    state[base + 2] += py
    state[base + 3] += vx
    state[base + 4] += vy
    state[base + 5] += px * px
    state[base + 6] += py * py
    state[base + 7] += px * vx
    state[base + 8] += py * vy


@njit
def reg_mass_slope(state: np.ndarray, base: int) -> float:
    """Common least-squares slope ``1/m`` (kg^-1); NaN if the impulse did not vary."""
    n = state[base]
    if n < 3:
        return np.nan
    sxx = state[base + 5] - state[base + 1] ** 2 / n + state[base + 6] - state[base + 2] ** 2 / n
    sxy = (
        state[base + 7]
        - state[base + 1] * state[base + 3] / n
        + state[base + 8]
        - state[base + 2] * state[base + 4] / n
    )
    if not sxx > 0.0:
        return np.nan
    return sxy / sxx


@njit
def reg_mass_speed(state: np.ndarray, base: int, slope: float) -> float:
    """RMS velocity change the impulse explains, ``|slope| sqrt(var(P))`` (m/s); 0 if none."""
    n = state[base]
    if n < 3 or not np.isfinite(slope):
        return 0.0
    sxx = state[base + 5] - state[base + 1] ** 2 / n + state[base + 6] - state[base + 2] ** 2 / n
    return abs(slope) * np.sqrt(max(sxx, 0.0) / n)
