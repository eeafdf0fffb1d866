"""The estimator of one robot: the schedule of Sec. IV-A's four steps (Fig. 2, left box).

``estimator_step`` is called by ``robot.step.robot_step`` every control step with only
this robot's records. The schedule (times ``T1 < T2 < T3 < T4`` and a consensus window
``W``) is agreed before the start, so every step's duration is decided from local
information (the clock) alone::

    stage 0  [0, T1)            Step 1   torque excitation, fit z_ij per edge (edges.py)
    stage 1  [T1, T1+W)         Step 2.1 agree z_ij^B, centroid iterations -> z_i^B
    stage 2  [T1+W, T1+2W)      Step 2.1 average consensus -> S
    stage 3  [T1+2W, T2-W)      Step 2.3 spin excitation, regression -> J_i
    stage 4  [T2-W, T2)         Step 2.3 average consensus -> J
    stage 5  [T2, T3-W)         Step 3   spin + common force, LS warm start + observer
    stage 6  [T3-W, T3)         Step 3   average consensus -> z_C^B
    stage 7  [T3, T4-W)         Step 4   common force, regression sums of the robot
    stage 8  [T4-W, T4)         Step 4   average consensus of the sums -> m (team mean)
    stage 9  [T4, ...)          tracking: psi, omega, v_C, z_i(t), z_C(t) keep updating

Step 1 starts with a probe that adapts the excitation to the load (``edges.py``); the gain
the team agrees on scales every later torque and force. A step that ends without enough
signal sets its ``DIAG_*`` flag and records (signal, needed) in ``S_INFO``; only the first
failure is flagged (what follows is its consequence), the flags are OR-flooded through the
messages, and a team with any flag publishes no estimate (NaN) and never sets
``S_EST_OK``, so no controller starts.

The rotation rate and attitude are tracked from the end of Step 1's fit onwards (Step 2.2).
Outputs go to the ``S_*_HAT`` fields of ``robot/layout.py`` (world frame, NaN until
estimated); ``S_PHASE`` is the paper's step index (0..3, 4 = done).
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit, njit_inline
from coopmanip.estimation import layout as E
from coopmanip.estimation.averaging import avg_start, avg_step, avg_value
from coopmanip.estimation.com import common_force, ls3_add, ls3_solve
from coopmanip.estimation.common import (
    own_get,
    own_push,
    pair_edges,
    propagate_attitude,
    rotated,
)
from coopmanip.estimation.edges import (
    probe_step,
    step1_agree,
    step1_excitation,
    step1_update,
)
from coopmanip.estimation.inertia import (
    attitude_sample,
    centroid_step,
    reg5_solve,
    spin_excitation,
    spin_torque,
    whole_periods,
)
from coopmanip.estimation.mass import (
    hold_rotation,
    mass_sample,
    probe4_step,
    reg_mass_slope,
    reg_mass_speed,
)
from coopmanip.robot import layout as L

__all__ = ["estimator_step", "stage_of", "PHASE_OF_STAGE", "init_state"]

#: the paper's step index (S_PHASE) of each stage
PHASE_OF_STAGE = (0, 1, 1, 1, 1, 2, 2, 3, 3, 4)
LS_FRACTION = 0.4  #: share of Step 3's excitation used for the least-squares warm start


def init_state(state: np.ndarray) -> None:
    """Initial estimator memory of one robot (estimates NaN = not available)."""
    state[E.S_STAGE] = -1
    state[L.S_PHASE] = 0
    for f in (L.S_M_HAT, L.S_J_HAT, L.S_S_HAT, L.S_W_HAT):
        state[f] = np.nan
    for f in (L.S_ZI_HAT, L.S_ZC_HAT, L.S_VC_HAT):
        state[f : f + 2] = np.nan
    for sl in range(E.DMAX):
        state[E.S_EDGE + sl * E.EW + E.E_ID] = -1
        state[E.S_EDGE + sl * E.EW + E.E_STAMP] = -1
        state[E.S_EDGE + sl * E.EW + E.E_TLAST] = -1
    state[E.S_GAIN] = 1.0
    state[E.S_GAINF] = 1.0
    state[E.S_GAINL] = 1.0
    state[E.S_PROBE_ROUND] = 0.0
    state[E.S_BRAKE0] = np.nan
    state[E.S_BRAKE_T] = np.nan
    state[E.S_BRAKE_G] = np.nan
    state[E.S_G1START] = 0.0
    state[E.S_PROBE] = np.nan
    state[E.S_PROBE_DONE] = 0.0
    state[E.S_DIAGT] = 0.0
    state[E.S_INFO : E.S_INFO + E.NINFO] = np.nan


@njit
def _flag(state: np.ndarray, bit: int) -> None:
    """Record a failed step, unless an earlier failure (own or team) is already known:
    the first failure is the cause, what follows it is its consequence."""
    if int(state[E.S_DIAGT]) == 0 and int(state[E.S_DIAG]) == 0:
        state[E.S_DIAG] = bit
        state[E.S_DIAGT] = bit


@njit
def _info(state: np.ndarray, step: int, signal: float, needed: float) -> None:
    """Record how much signal step ``step`` (1..4) saw and how much it needed."""
    state[E.S_INFO + 2 * (step - 1)] = signal
    state[E.S_INFO + 2 * (step - 1) + 1] = needed


@njit
def stage_of(t: float, cfg: np.ndarray) -> int:
    """Stage of the schedule at time ``t`` (see the module docstring)."""
    t1 = cfg[E.C_T1]
    t2 = cfg[E.C_T2]
    t3 = cfg[E.C_T3]
    t4 = cfg[E.C_T4]
    w = cfg[E.C_WIN]
    if t < t1:
        return E.STAGE_EDGES
    if t < t1 + w:
        return E.STAGE_CENTROID
    if t < t1 + 2 * w:
        return E.STAGE_S_AVG
    if t < t2 - w:
        return E.STAGE_J_FIT
    if t < t2:
        return E.STAGE_J_AVG
    if t < t3 - w:
        return E.STAGE_ZC_FIT
    if t < t3:
        return E.STAGE_ZC_AVG
    if t < t4 - w:
        return E.STAGE_M_FIT
    if t < t4:
        return E.STAGE_M_AVG
    return E.STAGE_TRACK


@njit
def _phase(stage: int) -> float:
    """The paper's step index of a stage (``PHASE_OF_STAGE`` as a branch chain)."""
    if stage == E.STAGE_EDGES:
        return 0.0
    if stage <= E.STAGE_J_AVG:
        return 1.0
    if stage <= E.STAGE_ZC_AVG:
        return 2.0
    if stage <= E.STAGE_M_AVG:
        return 3.0
    return 4.0


@njit
def stage_start(stage: int, cfg: np.ndarray) -> float:
    """Start time of a stage, s."""
    t1 = cfg[E.C_T1]
    t2 = cfg[E.C_T2]
    t3 = cfg[E.C_T3]
    t4 = cfg[E.C_T4]
    w = cfg[E.C_WIN]
    if stage == E.STAGE_EDGES:
        return 0.0
    if stage <= E.STAGE_J_FIT:
        return t1 + (stage - 1) * w
    if stage == E.STAGE_J_AVG:
        return t2 - w
    if stage == E.STAGE_ZC_FIT:
        return t2
    if stage == E.STAGE_ZC_AVG:
        return t3 - w
    if stage == E.STAGE_M_FIT:
        return t3
    if stage == E.STAGE_M_AVG:
        return t4 - w
    return t4


@njit
def _enter(stage: int, t: float, cfg: np.ndarray, state: np.ndarray, inbox, n_in: int):
    """Actions at the first step of a stage."""
    n = cfg[L.C_N]
    if stage == E.STAGE_CENTROID:
        all_fit = n_in > 0
        for sl in range(n_in):
            if not state[E.S_EDGE + sl * E.EW + E.E_D] > 0.0:
                all_fit = False
        precise = state[E.S_INFO] <= E.STEP1_REL_NEEDED
        if not all_fit or state[E.S_PSI_OK] <= 0.0 or not precise:
            _flag(state, E.DIAG_NO_ROTATION)
        step1_agree(cfg, state, inbox, n_in)
        # Steps 2-4 scale their excitation as Step 1's final profile scaled its peak rate
        state[E.S_GAINL] = state[E.S_GAIN] * (cfg[E.C_T1] - state[E.S_G1START]) / cfg[E.C_T1]
        state[E.S_CX] = 0.0
        state[E.S_CX + 1] = 0.0
        state[E.S_CX_K0] = np.round(t / cfg[L.C_DT])  # first round of the iteration
    elif stage == E.STAGE_S_AVG:
        # the Jacobi fixed point is z_i^B + c for any common c (loss can shift the team sum),
        # so average x_i and |x_i|^2 too: z_i^B = x_i - mean(x), S = n (mean|x|^2 - |mean x|^2)
        x = state[E.S_CX]
        y = state[E.S_CX + 1]
        avg_start(state, 1, x, y, x * x + y * y, 0.0)
    elif stage == E.STAGE_J_FIT:
        mx = avg_value(state, 0)
        my = avg_value(state, 1)
        state[E.S_ZIB] = state[E.S_CX] - mx
        state[E.S_ZIB + 1] = state[E.S_CX + 1] - my
        state[L.S_S_HAT] = n * (avg_value(state, 2) - mx * mx - my * my)
        if not state[L.S_S_HAT] > 1e-12:
            _flag(state, E.DIAG_S_ZERO)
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
    elif stage == E.STAGE_J_AVG:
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
        _info(state, 2, swing, needed)
        if not (swing > needed):
            _flag(state, E.DIAG_J_DEGENERATE)
        eps = state[E.S_INFO]
        var_i = eps * eps / max(n - 1.0, 1.0) + _walk_variance(cfg, state, bi)
        avg_start(state, 2, info * b if ok else 0.0, info, bi, var_i)
    elif stage == E.STAGE_ZC_FIT:
        state[L.S_J_HAT] = _fuse_inertia(cfg, state)
        for q in range(E.NREG):
            state[E.S_REG + q] = 0.0
        state[E.S_PHI] = 0.0
        state[E.S_PHI + 1] = 0.0
        state[E.S_PHI + 2] = 0.0
        state[E.S_ZCB] = 0.0
        state[E.S_ZCB + 1] = 0.0
        state[E.S_WOBS] = np.nan
    elif stage == E.STAGE_ZC_AVG:
        avg_start(state, 3, state[E.S_ZCB], state[E.S_ZCB + 1], 0.0, 0.0)
    elif stage == E.STAGE_M_FIT:
        state[E.S_ZCB] = avg_value(state, 0)
        state[E.S_ZCB + 1] = avg_value(state, 1)
        for q in range(E.NREG):
            state[E.S_REG + q] = 0.0
        for q in range(9):  # Step 4's probe sums overlay Step 2.3's, consumed by now
            state[E.S_P4REG + q] = 0.0
        state[E.S_PHI + 1] = 0.0
        state[E.S_PHI + 2] = 0.0
    elif stage == E.STAGE_M_AVG:
        # the team-mean regression: average the sums of the contact velocities (the
        # impulse sums are the same on every robot: same samples, same schedule)
        r = E.S_REG
        avg_start(state, 4, state[r + 3], state[r + 4], state[r + 7], state[r + 8])
    elif stage == E.STAGE_TRACK:
        r = E.S_REG
        state[r + 3] = avg_value(state, 0)
        state[r + 4] = avg_value(state, 1)
        state[r + 7] = avg_value(state, 2)
        state[r + 8] = avg_value(state, 3)
        slope = reg_mass_slope(state, r)
        ml = 1.0 / slope if slope > 0.0 else np.nan
        speed = reg_mass_speed(state, r, slope)
        needed = E.STEP4_SPEED_NEEDED * cfg[E.C_SIG] + 1e-9
        _info(state, 4, speed, needed)
        if not (ml > 0.0 and speed > needed):
            _flag(state, E.DIAG_M_DEGENERATE)
        state[L.S_M_HAT] = ml
        failed = int(state[E.S_DIAGT]) != 0 or int(state[E.S_DIAG]) != 0
        state[L.S_EST_OK] = 0.0 if failed else 1.0
        if failed:
            _void(state)
        state[E.S_AVGWIN] = 0


@njit
def _fuse_inertia(cfg: np.ndarray, state: np.ndarray) -> float:
    """The team's ``J`` (kg m^2) from the averages of Step 2.3's window (stage 4).

    Two independent estimates of ``1/J``: from the direction-measured attitude (no length
    scale; information ``n avg(I_i) / sigma^2``, each robot's own measurements) and
    from the integrated ``psi_hat``, whose error is the team's edge-length scale error of
    Step 1 (variance ``avg(eps_i^2) / (n - 1)``, ``eps_i`` the predicted relative error
    of robot i's weakest edge, over at least ``n - 1`` edges) plus the random walk of the
    integrated rate noise (``_walk_variance``). Fused by inverse variance:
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
def _walk_variance(cfg: np.ndarray, state: np.ndarray, b: float) -> float:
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


@njit
def _void(state: np.ndarray) -> None:
    """A failed estimation publishes no estimate: NaN, so no controller can use one."""
    state[L.S_EST_OK] = 0.0
    for f in (L.S_M_HAT, L.S_J_HAT, L.S_S_HAT):
        state[f] = np.nan
    for f in (E.S_ZIB, E.S_ZCB, L.S_ZI_HAT, L.S_ZC_HAT, L.S_VC_HAT):
        state[f : f + 2] = np.nan


@njit
def _step3_pair(cfg: np.ndarray, state: np.ndarray, stamp: int, ts: float) -> None:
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
        _info(state, 3, (axx * ayy - axy * axy) / den if den > 0.0 else 0.0, 1e-12)
        if not solved:
            _flag(state, E.DIAG_ZC_DEGENERATE)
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


@njit_inline
def estimator_step(
    t: float,
    cfg: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    wrench: np.ndarray,
    msg: np.ndarray,
) -> None:
    """One control step of this robot's estimator (same arguments as ``robot_step``).

    Writes the excitation of the current step into ``wrench`` (world frame, N, N m; zero
    once estimation is done), the estimates into ``state`` and its fields of ``msg``.
    """
    dt = cfg[L.C_DT]
    k = int(np.round(t / dt))
    n = cfg[L.C_N]
    stage = stage_of(t, cfg)
    stamp = pair_edges(k, state, inbox, n_in)
    ts = stamp * dt
    # (cos, sin) of state[S_PSI] when propagate_attitude just computed them
    have_cs = False
    c0 = 1.0
    s0 = 0.0
    if stamp >= 0:
        if state[E.S_PSI_OK] <= 0.0:
            if stage == E.STAGE_EDGES:
                step1_update(cfg, state, n_in, ts, dt)
        else:
            if int(state[E.S_STAGE]) >= E.STAGE_J_FIT and stage_of(ts, cfg) == E.STAGE_J_FIT:
                # before the attitude update: the sample must not share its own noise
                tm = 0.5 * (cfg[E.C_T1] + cfg[E.C_WIN] + cfg[E.C_T2])  # window middle
                attitude_sample(cfg, state, n_in, stamp, ts, tm)
            c0, s0 = propagate_attitude(cfg, state, inbox, n_in, ts)
            have_cs = True
    if stage != int(state[E.S_STAGE]):
        for s_ in range(int(state[E.S_STAGE]) + 1, stage + 1):
            _enter(s_, t, cfg, state, inbox, n_in)
        state[E.S_STAGE] = stage
    own_push(state, k, meas[L.M_VX], meas[L.M_VY])
    # team diagnosis: OR-flood, so every robot learns of a failure within a few rounds
    dt_ = int(state[E.S_DIAGT]) | int(state[E.S_DIAG])
    for sl in range(n_in):
        if inbox[sl, L.MSG_VALID] > 0.0:
            dt_ |= int(inbox[sl, E.MSG_DIAG])
    state[E.S_DIAGT] = dt_
    if dt_ != 0 and stage == E.STAGE_TRACK and state[L.S_EST_OK] > 0.0:
        _void(state)  # a failure learnt late still stops the controller
    # a pair belongs to the current stage only if it was measured inside it
    in_stage = stamp >= 0 and ts >= stage_start(stage, cfg) - 1e-9 * dt

    # attitude now (extrapolated from the last pair)
    # (from the pair-time attitude by angle addition when its cos/sin are known)
    p0 = state[E.S_PSI]
    psi = p0 + state[E.S_WPAIR] * (t - state[E.S_TPSI])
    if have_cs:
        c, s = rotated(c0, s0, psi - p0, psi)
    else:
        c = np.cos(psi)
        s = np.sin(psi)

    if stamp >= 0 and stage >= E.STAGE_M_FIT:
        # own v_C estimate at the pair time (docs/paper-notes.md, "Correction 2")
        if not have_cs:
            c0 = np.cos(p0)
            s0 = np.sin(p0)
        rbx = state[E.S_ZIB] + state[E.S_ZCB]
        rby = state[E.S_ZIB + 1] + state[E.S_ZCB + 1]
        rx = c0 * rbx - s0 * rby
        ry = s0 * rbx + c0 * rby
        w = state[E.S_WPAIR]
        vx = own_get(state, stamp, E.OWN_VX) + w * ry
        vy = own_get(state, stamp, E.OWN_VX + 1) - w * rx
        state[E.S_VLOC] = vx
        state[E.S_VLOC + 1] = vy
        if cfg[E.C_PSI_GAIN] > 0.0:
            cnt = 1.0
            for sl in range(n_in):
                if inbox[sl, L.MSG_VALID] > 0.0 and not np.isnan(inbox[sl, E.MSG_VF]):
                    vx += inbox[sl, E.MSG_VF]
                    vy += inbox[sl, E.MSG_VF + 1]
                    cnt += 1.0
            vx /= cnt
            vy /= cnt
        state[L.S_VC_HAT] = vx
        state[L.S_VC_HAT + 1] = vy

    # ---- stage work: excitation, regressors (for this step), pair-time updates
    if stage == E.STAGE_EDGES:
        probe_step(cfg, state, inbox, n_in, t)
        step1_excitation(t, cfg, state, wrench)
    elif stage == E.STAGE_CENTROID:
        centroid_step(cfg, state, inbox, n_in, k)
    elif stage == E.STAGE_S_AVG:
        avg_step(cfg, state, inbox, n_in, 3)
    elif stage == E.STAGE_J_AVG:
        avg_step(cfg, state, inbox, n_in, 4)
    elif stage == E.STAGE_M_AVG:
        avg_step(cfg, state, inbox, n_in, 4)
    elif stage == E.STAGE_ZC_AVG:
        avg_step(cfg, state, inbox, n_in, 2)
    elif stage == E.STAGE_J_FIT:
        t0 = cfg[E.C_T1] + 2 * cfg[E.C_WIN]
        t1 = cfg[E.C_T2] - cfg[E.C_WIN]
        if cfg[E.C_JTAU] > 0.0:
            rate = spin_torque(cfg, t, t0, t1, wrench, state[E.S_GAINL])
        else:
            rate = spin_excitation(cfg, state, t, t0, t1, c, s, wrench, state[E.S_GAINF])
        # J from the attitude (inertia.attitude_sample, fed with each pair above), and
        # from the integrated psi_hat, for the fusion of the two (_fuse_inertia)
        if in_stage:
            ls3_add(state, E.S_REGI, ts - t0, own_get(state, stamp, E.OWN_P), state[E.S_PSI])
        state[E.S_PHI + 1] += state[E.S_PHI] * dt + 0.5 * rate * dt * dt
        state[E.S_PHI] += rate * dt
    elif stage == E.STAGE_ZC_FIT:
        t_end = cfg[E.C_T3] - cfg[E.C_WIN]
        gf = state[E.S_GAINF]
        rate = spin_excitation(cfg, state, t, cfg[E.C_T2], t_end, c, s, wrench, gf)
        fx, fy = common_force(cfg, t, cfg[E.C_T2], t_end, wrench, gf)
        if in_stage:
            _step3_pair(cfg, state, stamp, ts)
        # regressors of this step's impulse (midpoint attitude)
        pm = psi + 0.5 * dt * state[E.S_WPAIR]
        cm, sm = rotated(c, s, pm - psi, pm)
        Fx = n * fx
        Fy = n * fy
        state[E.S_PHI] += rate * dt
        state[E.S_PHI + 1] += (cm * Fy - sm * Fx) * dt
        state[E.S_PHI + 2] += (-sm * Fy - cm * Fx) * dt
    elif stage == E.STAGE_M_FIT:
        fx, fy = common_force(
            cfg, t, cfg[E.C_T3], cfg[E.C_T4] - cfg[E.C_WIN], wrench, state[E.S_GAINF]
        )
        hold_rotation(cfg, state, n, c, s, fx, fy, wrench)
        probe4_step(cfg, state, inbox, n_in, t, stamp)
        # every robot samples the same steps (own data, C_LAT rounds old, so the newest
        # pair's attitude and rate apply), so only the velocity sums need a consensus
        q = k - int(cfg[E.C_LAT])
        if q * dt >= cfg[E.C_T3] - 1e-9 * dt:
            mass_sample(state, q, q * dt)
        state[E.S_PHI + 1] += n * fx * dt
        state[E.S_PHI + 2] += n * fy * dt

    # ---- outputs (world frame, now)
    state[L.S_PHASE] = _phase(stage)
    if state[E.S_PSI_OK] > 0.0:
        state[L.S_W_HAT] = state[E.S_WPAIR]
    if stage >= E.STAGE_J_FIT:
        state[L.S_ZI_HAT] = c * state[E.S_ZIB] - s * state[E.S_ZIB + 1]
        state[L.S_ZI_HAT + 1] = s * state[E.S_ZIB] + c * state[E.S_ZIB + 1]
    if stage >= E.STAGE_M_FIT:
        state[L.S_ZC_HAT] = c * state[E.S_ZCB] - s * state[E.S_ZCB + 1]
        state[L.S_ZC_HAT + 1] = s * state[E.S_ZCB] + c * state[E.S_ZCB + 1]
    # ---- message
    msg[E.MSG_STAMP] = k
    msg[E.MSG_DEG] = cfg[E.C_DEG]
    msg[E.MSG_WLOC] = state[E.S_WLOC]
    msg[E.MSG_PSI] = state[E.S_PSI]
    msg[E.MSG_PSI_OK] = state[E.S_PSI_OK]
    msg[E.MSG_TPSI] = state[E.S_TPSI]
    msg[E.MSG_CX] = state[E.S_CX]
    msg[E.MSG_CX + 1] = state[E.S_CX + 1]
    ob = E.S_OWN + (k % E.NOWN) * E.OWN_W + E.OWN_CX
    state[ob] = state[E.S_CX]
    state[ob + 1] = state[E.S_CX + 1]
    for q in range(4):
        msg[E.MSG_AVG + q] = state[E.S_SIGY + q]
    msg[E.MSG_AVGZ] = state[E.S_SIGZ]
    msg[E.MSG_AVGWIN] = state[E.S_AVGWIN]
    msg[E.MSG_DIAG] = state[E.S_DIAGT]
    msg[E.MSG_PROBE] = (
        state[E.S_PROBE] if state[E.S_PROBE_DONE] == 1.0 or state[E.S_PROBE_DONE] == 3.0 else np.nan
    )
    if stage >= E.STAGE_M_FIT:
        msg[E.MSG_VF] = state[E.S_VLOC]
        msg[E.MSG_VF + 1] = state[E.S_VLOC + 1]
    else:
        msg[E.MSG_VF] = np.nan
        msg[E.MSG_VF + 1] = np.nan
    # edges are agreed at the start of Step 2: afterwards the message ends before them
    msg[L.MSG_LEN] = E.MSG_WIDTH_EST if stage <= E.STAGE_CENTROID else E.MSG_EDGES
    for q in range(E.DMAX if stage <= E.STAGE_CENTROID else 0):
        mb = E.MSG_EDGES + 3 * q
        if q < n_in:
            b = E.S_EDGE + q * E.EW
            msg[mb] = state[b + E.E_ID]
            msg[mb + 1] = state[b + E.E_ZB]
            msg[mb + 2] = state[b + E.E_ZB + 1]
        else:
            msg[mb] = -1.0
            msg[mb + 1] = np.nan
            msg[mb + 2] = np.nan
