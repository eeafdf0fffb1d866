"""What the estimator does at the first step of each stage of its schedule.

``enter_stage`` is called once per stage (``estimation/schedule.py``), in order, by
``estimator_step``: it closes what the previous stage gathered (a fit, a consensus) and
clears the sums the new stage fills. One helper per stage, named after it
(``STAGE_*`` of ``estimation/layout.py``); ``STAGE_EDGES`` needs none (``init_state``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coopmanip._jit import njit
from coopmanip.estimation import layout as E
from coopmanip.estimation.averaging import avg_start, avg_value
from coopmanip.estimation.com import ls3_solve
from coopmanip.estimation.diagnosis import flag_failure, record_info, void_estimates
from coopmanip.estimation.edges import step1_agree
from coopmanip.estimation.inertia import fuse_inertia, reg5_solve, walk_variance
from coopmanip.estimation.mass import reg_mass_slope, reg_mass_speed
from coopmanip.robot import layout as L

__all__ = ["enter_stage", "entry_kernels"]


@njit
def _enter_centroid(t: float, cfg: np.ndarray, state: np.ndarray, inbox, n_in: int) -> None:
    """Step 2.1 starts: check Step 1's fit, agree the edges, start the centroid rounds."""
    all_fit = n_in > 0
    for sl in range(n_in):
        if not state[E.S_EDGE + sl * E.EW + E.E_D] > 0.0:
            all_fit = False
    precise = state[E.S_INFO] <= E.STEP1_REL_NEEDED
    if not all_fit or state[E.S_PSI_OK] <= 0.0 or not precise:
        flag_failure(state, E.DIAG_NO_ROTATION)
    step1_agree(cfg, state, inbox, n_in)
    # Steps 2-4 scale their excitation as Step 1's final profile scaled its peak rate
    state[E.S_GAINL] = state[E.S_GAIN] * (cfg[E.C_T1] - state[E.S_G1START]) / cfg[E.C_T1]
    state[E.S_CX] = 0.0
    state[E.S_CX + 1] = 0.0
    state[E.S_CX_K0] = np.round(t / cfg[L.C_DT])  # first round of the iteration


@njit
def _enter_s_avg(state: np.ndarray) -> None:
    """Step 2.1's consensus: average ``x_i`` and ``|x_i|^2``.

    The Jacobi fixed point is ``z_i^B + c`` for any common ``c`` (loss can shift the team
    sum), so ``z_i^B = x_i - mean(x)``, ``S = n (mean|x|^2 - |mean x|^2)``."""
    x = state[E.S_CX]
    y = state[E.S_CX + 1]
    avg_start(state, 1, x, y, x * x + y * y, 0.0)


@njit
def _enter_j_fit(cfg: np.ndarray, state: np.ndarray) -> None:
    """Step 2.3 starts: ``z_i^B`` and ``S`` from the consensus, the force gain of Steps
    3-4, the regression sums cleared."""
    n = cfg[L.C_N]
    mx = avg_value(state, 0)
    my = avg_value(state, 1)
    state[E.S_ZIB] = state[E.S_CX] - mx
    state[E.S_ZIB + 1] = state[E.S_CX + 1] - my
    state[L.S_S_HAT] = n * (avg_value(state, 2) - mx * mx - my * my)
    if not state[L.S_S_HAT] > 1e-12:
        flag_failure(state, E.DIAG_S_ZERO)
    # force excitation of Steps 3-4: the agreed gain, capped by the force limit
    # (|f_i| <= g (f_bar + k_z sqrt(S)), since |z_i| <= sqrt(S)), never below 1
    gf = state[E.S_GAINL]
    fmax = cfg[L.C_FMAX]
    if fmax > 0.0:
        fnom = cfg[E.C_FBAR] + cfg[E.C_KZ] * np.sqrt(max(state[L.S_S_HAT], 0.0))
        if fnom > 0.0:
            gf = min(gf, max(min(gf, 1.0), fmax / fnom))
    state[E.S_GAINF] = gf
    for q in range(E.NREG):
        state[E.S_REG + q] = 0.0
    state[E.S_PHI] = 0.0
    state[E.S_PHI + 1] = 0.0
    state[E.S_WJF] = np.nan  # the rate filter of Step 2.3 starts at its first pair
    for q in range(9):
        state[E.S_REGI + q] = 0.0
    for q in range(20):
        state[E.S_REG5 + q] = 0.0


@njit
def _enter_j_avg(cfg: np.ndarray, state: np.ndarray) -> None:
    """Step 2.3's consensus: solve the two local fits of ``1/J``, check the attitude swing
    the torque explains, open the information-weighted average."""
    n = cfg[L.C_N]
    ok = reg5_solve(state, E.S_REG5, E.S_REG) and state[E.S_REG + 2] > 0.0
    b = state[E.S_REG5 + 17] if ok else np.nan  # coefficient of Phi2: 1/J
    ok = ok and b > 0.0
    # information of the local 1/J (up to 1/sigma^2): the residual weighted spread of
    # Phi2 left by the other regressors (0: this robot's directions do not count)
    info = 1.0 / state[E.S_REG + 2] if ok else 0.0
    # the second estimate: J on the integrated psi_hat, which carries the length scale
    # of Step 1 (its error: the predicted relative error of the edge lengths)
    r = E.S_REGI
    soli = state[E.S_REG + 12 : E.S_REG + 14]
    oki = ls3_solve(state, r, soli)
    bi = soli[1] if oki and soli[1] > 0.0 else np.nan
    # attitude swing the torque explains: (1/J) x the spread of Phi2 left after
    # removing the (psi_0, omega_0) terms, rad (a property of the excitation)
    nn = max(state[r], 1.0)
    axx = state[r + 3] - state[r + 1] ** 2 / nn
    axy = state[r + 4] - state[r + 1] * state[r + 2] / nn
    ayy = state[r + 5] - state[r + 2] ** 2 / nn
    var = (ayy - axy * axy / axx) / nn if axx > 0.0 else 0.0
    bs = bi if bi > 0.0 else (b if ok else 0.0)
    swing = bs * np.sqrt(max(var, 0.0))
    needed = E.STEP2_SWING_PER_SIGMA * cfg[E.C_SIG] + 1e-9
    record_info(state, 2, swing, needed)
    if not (swing > needed):
        flag_failure(state, E.DIAG_J_DEGENERATE)
    eps = state[E.S_STEP1_LEN]
    var_i = eps * eps / max(n - 1.0, 1.0) + walk_variance(cfg, state, bi)
    avg_start(state, 2, info * b if ok else 0.0, info, bi, var_i)


@njit
def _enter_zc_fit(cfg: np.ndarray, state: np.ndarray) -> None:
    """Step 3 starts: the team's ``J``, the observer's sums cleared."""
    state[L.S_J_HAT] = fuse_inertia(cfg, state)
    for q in range(E.NREG):
        state[E.S_REG + q] = 0.0
    state[E.S_PHI] = 0.0
    state[E.S_PHI + 1] = 0.0
    state[E.S_PHI + 2] = 0.0
    state[E.S_ZCB] = 0.0
    state[E.S_ZCB + 1] = 0.0
    state[E.S_WOBS] = np.nan


@njit
def _enter_m_fit(state: np.ndarray) -> None:
    """Step 4 starts: the team's ``z_C^B``, the mass regression's sums cleared."""
    state[E.S_ZCB] = avg_value(state, 0)
    state[E.S_ZCB + 1] = avg_value(state, 1)
    for q in range(E.NREG):
        state[E.S_REG + q] = 0.0
    for q in range(9):  # Step 4's probe sums overlay Step 2.3's, consumed by now
        state[E.S_P4REG + q] = 0.0
    state[E.S_PHI + 1] = 0.0
    state[E.S_PHI + 2] = 0.0


@njit
def _enter_m_avg(state: np.ndarray) -> None:
    """Step 4's consensus: the team-mean regression averages the sums of the contact
    velocities (the impulse sums are the same on every robot: same samples, same
    schedule)."""
    r = E.S_REG
    avg_start(state, 4, state[r + 3], state[r + 4], state[r + 7], state[r + 8])


@njit
def _enter_track(cfg: np.ndarray, state: np.ndarray) -> None:
    """Estimation ends: ``m`` from the averaged sums; the estimates are published
    (``S_EST_OK``) unless a step failed, in which case they are voided."""
    r = E.S_REG
    state[r + 3] = avg_value(state, 0)
    state[r + 4] = avg_value(state, 1)
    state[r + 7] = avg_value(state, 2)
    state[r + 8] = avg_value(state, 3)
    slope = reg_mass_slope(state, r)
    ml = 1.0 / slope if slope > 0.0 else np.nan
    speed = reg_mass_speed(state, r, slope)
    needed = E.STEP4_SPEED_NEEDED * cfg[E.C_SIG] + 1e-9
    record_info(state, 4, speed, needed)
    if not (ml > 0.0 and speed > needed):
        flag_failure(state, E.DIAG_M_DEGENERATE)
    state[L.S_M_HAT] = ml
    failed = int(state[E.S_DIAGT]) != 0 or int(state[E.S_DIAG]) != 0
    state[L.S_EST_OK] = 0.0 if failed else 1.0
    if failed:
        void_estimates(state)
    state[E.S_AVGWIN] = 0


@njit
def enter_stage(stage: int, t: float, cfg: np.ndarray, state: np.ndarray, inbox, n_in: int):
    """Actions at the first step (time ``t``, s) of ``stage``."""
    if stage == E.STAGE_CENTROID:
        _enter_centroid(t, cfg, state, inbox, n_in)
    elif stage == E.STAGE_S_AVG:
        _enter_s_avg(state)
    elif stage == E.STAGE_J_FIT:
        _enter_j_fit(cfg, state)
    elif stage == E.STAGE_J_AVG:
        _enter_j_avg(cfg, state)
    elif stage == E.STAGE_ZC_FIT:
        _enter_zc_fit(cfg, state)
    elif stage == E.STAGE_ZC_AVG:
        avg_start(state, 3, state[E.S_ZCB], state[E.S_ZCB + 1], 0.0, 0.0)
    elif stage == E.STAGE_M_FIT:
        _enter_m_fit(state)
    elif stage == E.STAGE_M_AVG:
        _enter_m_avg(state)
    elif stage == E.STAGE_TRACK:
        _enter_track(cfg, state)


def entry_kernels(f8: Any, i8: Any, v: Any, m: Any) -> list[tuple[Any, tuple]]:
    """The stage entries :func:`enter_stage` calls, each with the argument types it passes,
    given the numba types of a float, an int, a record and an inbox (see
    ``estimation.robot.step_kernels``, which lists them for ``sim.warm``)."""
    return [
        (_enter_centroid, (f8, v, v, m, i8)),
        (_enter_s_avg, (v,)),
        (_enter_j_fit, (v, v)),
        (_enter_j_avg, (v, v)),
        (_enter_zc_fit, (v, v)),
        (_enter_m_fit, (v,)),
        (_enter_m_avg, (v,)),
        (_enter_track, (v, v)),
    ]
