"""The estimator of one robot: the schedule of Sec. IV-A's four steps (Fig. 2, left box).

``estimator_step`` is called by ``robot.step.robot_step`` every control step with only
this robot's records. The schedule (times ``T1 < T2 < T3 < T4`` and a consensus window
``W``) is agreed before the start, so every step's duration is decided from local
information (the clock) alone::

    STAGE_EDGES     [0, T1)          Step 1    torque excitation, fit z_ij per edge (edges.py)
    STAGE_CENTROID  [T1, T1+W)       Step 2.1  centroid iterations -> z_i^B (inertia.py)
    STAGE_S_AVG     [T1+W, T1+2W)    Step 2.1  average consensus -> S (averaging.py)
    STAGE_J_FIT     [T1+2W, T2-W)    Step 2.3  spin excitation, regression -> J_i
    STAGE_J_AVG     [T2-W, T2)       Step 2.3  average consensus -> J
    STAGE_ZC_FIT    [T2, T3-W)       Step 3    LS warm start + observer (com.py)
    STAGE_ZC_AVG    [T3-W, T3)       Step 3    average consensus -> z_C^B
    STAGE_M_FIT     [T3, T4-W)       Step 4    regression sums of the robot (mass.py)
    STAGE_M_AVG     [T4-W, T4)       Step 4    average consensus of the sums -> m
    STAGE_TRACK     [T4, ...)        tracking: psi, omega, v_C, z_i(t), z_C(t) keep updating

``schedule.py`` maps a time to its stage, ``stages.py`` holds what each stage does at its
first step (``enter_stage``); this module holds what the estimator does at every step.

Step 1 starts with a probe that adapts the excitation to the load (``edges.py``); the gain
the team agrees on scales every later torque and force. A step that ends without enough
signal sets its ``DIAG_*`` flag and records (signal, needed) in ``S_INFO``; only the first
failure is flagged (what follows is its consequence), the flags are OR-flooded through the
messages, and a team with any flag publishes no estimate (NaN) and never sets
``S_EST_OK``, so no controller starts (``diagnosis.py``).

The rotation rate and attitude are tracked from the end of Step 1's fit onwards (Step 2.2).
Outputs go to the ``S_*_HAT`` fields of ``robot/layout.py`` (world frame, NaN until
estimated); ``S_PHASE`` is the paper's step index (0..3, 4 = done).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coopmanip._jit import njit_inline, njit_inline_in_loop
from coopmanip.estimation import layout as E
from coopmanip.estimation.averaging import avg_step
from coopmanip.estimation.com import common_force, ls3_add, step3_pair
from coopmanip.estimation.common import (
    attitude_cos_sin,
    own_get,
    own_push,
    pair_edges,
    propagate_attitude,
)
from coopmanip.estimation.diagnosis import flood_diagnosis
from coopmanip.estimation.edges import step1_update
from coopmanip.estimation.inertia import (
    attitude_sample,
    centroid_step,
    spin_excitation,
    spin_torque,
)
from coopmanip.estimation.mass import hold_rotation, mass_sample, probe4_step
from coopmanip.estimation.probe import probe_step, probe_turn, step1_excitation
from coopmanip.estimation.schedule import PHASE_OF_STAGE, stage_of, stage_phase, stage_start
from coopmanip.estimation.stages import enter_stage, entry_kernels
from coopmanip.model.geometry import rotated
from coopmanip.robot import layout as L

__all__ = ["estimator_step", "stage_of", "PHASE_OF_STAGE", "init_state", "step_kernels"]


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
    state[E.S_STEP1_LEN] = np.nan
    state[E.S_PSI_CS : E.S_PSI_CS + 3] = np.nan
    state[E.S_EXC_CS : E.S_EXC_CS + 6] = np.nan
    state[E.S_PROBE_VF : E.S_PROBE_VF + 2] = 0.0
    state[E.S_PROBE_VLAST : E.S_PROBE_VLAST + 2] = np.nan
    state[E.S_PROBE_TURN] = 0.0


@njit_inline
def _pair_update(
    cfg: np.ndarray,
    state: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    stage: int,
    stamp: int,
    ts: float,
    dt: float,
) -> tuple:
    """The work at a fresh measurement pair (stamp ``stamp``, time ``ts``): Step 1's fit
    until the attitude is defined, then Step 2.3's attitude sample and the attitude
    update (Step 2.2). Returns ``(have_cs, cos, sin)``: whether the cosine and sine of
    the new ``S_PSI`` were computed, and their values."""
    if stamp < 0:
        return False, 1.0, 0.0
    if state[E.S_PSI_OK] <= 0.0:
        if stage == E.STAGE_EDGES:
            step1_update(cfg, state, n_in, ts, dt)
        return False, 1.0, 0.0
    if int(state[E.S_STAGE]) >= E.STAGE_J_FIT and stage_of(ts, cfg) == E.STAGE_J_FIT:
        # before the attitude update: the sample must not share its own noise
        tm = 0.5 * (cfg[E.C_T1] + cfg[E.C_WIN] + cfg[E.C_T2])  # window middle
        attitude_sample(cfg, state, n_in, stamp, ts, tm)
    c0, s0 = propagate_attitude(cfg, state, inbox, n_in, ts)
    return True, c0, s0


@njit_inline
def _attitude_now(state: np.ndarray, t: float, have_cs: bool, c0: float, s0: float) -> tuple:
    """The attitude at ``t`` extrapolated from the last pair's, and its cosine and sine:
    ``(psi, cos, sin)``; from the pair's ``(c0, s0)`` by angle addition when ``have_cs``.
    Before Step 1's fit ends there is no attitude (``S_PSI``, ``S_WPAIR`` are still 0) and
    nothing of the step reads one (Step 1's stage work does not, nor ``_publish`` before
    Step 2.3): ``(0, 1, 0)``, without a call of libm's cosine."""
    p0 = state[E.S_PSI]
    psi = p0 + state[E.S_WPAIR] * (t - state[E.S_TPSI])
    if have_cs:
        c, s = rotated(c0, s0, psi - p0, psi)
    elif state[E.S_PSI_OK] > 0.0:
        c, s = attitude_cos_sin(state, psi)
    else:
        c, s = 1.0, 0.0
    return psi, c, s


@njit_inline
def _velocity_estimate(
    cfg: np.ndarray,
    state: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    stamp: int,
    c0: float,
    s0: float,
) -> None:
    """Step 4 on: this robot's ``v_C`` at the pair time (docs/paper-notes.md,
    "Correction 2"), ``(c0, s0)`` the cosine and sine of ``S_PSI`` (at the pair time);
    averaged with the neighbours' when the attitude consensus is on."""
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


@njit_inline
def _j_fit_work(
    t: float,
    cfg: np.ndarray,
    state: np.ndarray,
    stamp: int,
    ts: float,
    in_stage: bool,
    c: float,
    s: float,
    wrench: np.ndarray,
) -> None:
    """``STAGE_J_FIT``: the spin excitation and its regressors; ``c, s`` the cosine and
    sine of the attitude now."""
    dt = cfg[L.C_DT]
    t0 = cfg[E.C_T1] + 2 * cfg[E.C_WIN]
    t1 = cfg[E.C_T2] - cfg[E.C_WIN]
    if cfg[E.C_JTAU] > 0.0:
        rate = spin_torque(cfg, state, t, t0, t1, wrench, state[E.S_GAINL])
    else:
        rate = spin_excitation(cfg, state, t, t0, t1, c, s, wrench, state[E.S_GAINF])
    # J from the attitude (inertia.attitude_sample, fed with each pair), and from the
    # integrated psi_hat, for the fusion of the two (inertia.fuse_inertia)
    if in_stage:
        ls3_add(state, E.S_REGI, ts - t0, own_get(state, stamp, E.OWN_P), state[E.S_PSI])
    state[E.S_PHI + 1] += state[E.S_PHI] * dt + 0.5 * rate * dt * dt
    state[E.S_PHI] += rate * dt


@njit_inline
def _zc_fit_work(
    t: float,
    cfg: np.ndarray,
    state: np.ndarray,
    stamp: int,
    ts: float,
    in_stage: bool,
    psi: float,
    c: float,
    s: float,
    wrench: np.ndarray,
) -> None:
    """``STAGE_ZC_FIT``: spin and common force, the observer at each pair, the regressors
    of this step's impulse; ``psi`` the attitude now, ``c, s`` its cosine and sine."""
    dt = cfg[L.C_DT]
    n = cfg[L.C_N]
    t_end = cfg[E.C_T3] - cfg[E.C_WIN]
    gf = state[E.S_GAINF]
    rate = spin_excitation(cfg, state, t, cfg[E.C_T2], t_end, c, s, wrench, gf)
    fx, fy = common_force(cfg, state, t, cfg[E.C_T2], t_end, wrench, gf)
    if in_stage:
        step3_pair(cfg, state, stamp, ts)
    # regressors of this step's impulse (midpoint attitude)
    pm = psi + 0.5 * dt * state[E.S_WPAIR]
    cm, sm = rotated(c, s, pm - psi, pm)
    Fx = n * fx
    Fy = n * fy
    state[E.S_PHI] += rate * dt
    state[E.S_PHI + 1] += (cm * Fy - sm * Fx) * dt
    state[E.S_PHI + 2] += (-sm * Fy - cm * Fx) * dt


@njit_inline
def _m_fit_work(
    t: float,
    k: int,
    cfg: np.ndarray,
    state: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    stamp: int,
    c: float,
    s: float,
    wrench: np.ndarray,
) -> None:
    """``STAGE_M_FIT``: the common force and the rotation hold, Step 4's probe, the mass
    regression's sample; ``c, s`` the cosine and sine of the attitude now."""
    dt = cfg[L.C_DT]
    n = cfg[L.C_N]
    t_end = cfg[E.C_T4] - cfg[E.C_WIN]
    fx, fy = common_force(cfg, state, t, cfg[E.C_T3], t_end, wrench, state[E.S_GAINF])
    hold_rotation(cfg, state, n, c, s, fx, fy, wrench)
    probe4_step(cfg, state, inbox, n_in, t, stamp)
    # every robot samples the same steps (own data, C_LAT rounds old, so the newest
    # pair's attitude and rate apply), so only the velocity sums need a consensus
    q = k - int(cfg[E.C_LAT])
    if q * dt >= cfg[E.C_T3] - 1e-9 * dt:
        mass_sample(state, q, q * dt)
    state[E.S_PHI + 1] += n * fx * dt
    state[E.S_PHI + 2] += n * fy * dt


@njit_inline
def _publish(state: np.ndarray, stage: int, c: float, s: float) -> None:
    """The estimates now (``S_*_HAT``, world frame), ``c, s`` the cosine and sine of the
    attitude now; ``S_PHASE`` the paper's step index."""
    state[L.S_PHASE] = stage_phase(stage)
    if state[E.S_PSI_OK] > 0.0:
        state[L.S_W_HAT] = state[E.S_WPAIR]
    if stage >= E.STAGE_J_FIT:
        state[L.S_ZI_HAT] = c * state[E.S_ZIB] - s * state[E.S_ZIB + 1]
        state[L.S_ZI_HAT + 1] = s * state[E.S_ZIB] + c * state[E.S_ZIB + 1]
    if stage >= E.STAGE_M_FIT:
        state[L.S_ZC_HAT] = c * state[E.S_ZCB] - s * state[E.S_ZCB + 1]
        state[L.S_ZC_HAT + 1] = s * state[E.S_ZCB] + c * state[E.S_ZCB + 1]


@njit_inline
def _write_message(
    cfg: np.ndarray, state: np.ndarray, n_in: int, k: int, stage: int, msg: np.ndarray
) -> None:
    """The estimator's fields of this robot's message of step ``k`` (and its live length);
    this step's centroid value is kept in the ring buffer, to pair with the replies."""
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
    # the edge vectors z_ij^B, agreed at the start of Step 2 (edges.step1_agree): sent from
    # the end of Step 1's fit (before it, those slots hold no z_ij) until then, one entry
    # per own edge; the live length says how many, and the message ends before them
    # afterwards
    nq = min(n_in, E.DMAX) if stage <= E.STAGE_CENTROID and state[E.S_PSI_OK] > 0.0 else 0
    msg[L.MSG_LEN] = E.MSG_EDGES + 3 * nq
    for q in range(nq):
        mb = E.MSG_EDGES + 3 * q
        b = E.S_EDGE + q * E.EW
        msg[mb] = state[b + E.E_ID]
        msg[mb + 1] = state[b + E.E_ZB]
        msg[mb + 2] = state[b + E.E_ZB + 1]


@njit_inline_in_loop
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
    once estimation is done, and from the step at which the robot learns that a step of
    the team's failed), the estimates into ``state`` and its fields of ``msg``.
    """
    dt = cfg[L.C_DT]
    k = int(np.round(t / dt))
    stage = stage_of(t, cfg)
    stamp = pair_edges(k, state, inbox, n_in)
    ts = stamp * dt
    # (cos, sin) of state[S_PSI] when propagate_attitude just computed them
    have_cs, c0, s0 = _pair_update(cfg, state, inbox, n_in, stage, stamp, ts, dt)
    if stage != int(state[E.S_STAGE]):
        for s_ in range(int(state[E.S_STAGE]) + 1, stage + 1):
            enter_stage(s_, t, cfg, state, inbox, n_in)
        state[E.S_STAGE] = stage
    own_push(state, k, meas[L.M_VX], meas[L.M_VY])
    flood_diagnosis(state, inbox, n_in, stage)
    # a pair belongs to the current stage only if it was measured inside it
    in_stage = stamp >= 0 and ts >= stage_start(stage, cfg) - 1e-9 * dt

    p0 = state[E.S_PSI]
    psi, c, s = _attitude_now(state, t, have_cs, c0, s0)
    if stamp >= 0 and stage >= E.STAGE_M_FIT:
        if not have_cs:
            c0, s0 = attitude_cos_sin(state, p0)
        _velocity_estimate(cfg, state, inbox, n_in, stamp, c0, s0)

    # ---- stage work: excitation, regressors (for this step), pair-time updates
    if stage == E.STAGE_EDGES:
        if state[E.S_PROBE_DONE] < 2.0:
            probe_turn(cfg, state, meas[L.M_VX], meas[L.M_VY], t)
        probe_step(cfg, state, inbox, n_in, t)
        step1_excitation(t, cfg, state, wrench)
    elif stage == E.STAGE_CENTROID:
        centroid_step(cfg, state, inbox, n_in, k)
    # (the counts as int64, not literals: numba compiles a kernel once per literal value)
    elif stage == E.STAGE_S_AVG:
        avg_step(cfg, state, inbox, n_in, np.int64(3))
    elif stage == E.STAGE_J_AVG:
        avg_step(cfg, state, inbox, n_in, np.int64(4))
    elif stage == E.STAGE_M_AVG:
        avg_step(cfg, state, inbox, n_in, np.int64(4))
    elif stage == E.STAGE_ZC_AVG:
        avg_step(cfg, state, inbox, n_in, np.int64(2))
    elif stage == E.STAGE_J_FIT:
        _j_fit_work(t, cfg, state, stamp, ts, in_stage, c, s, wrench)
    elif stage == E.STAGE_ZC_FIT:
        _zc_fit_work(t, cfg, state, stamp, ts, in_stage, psi, c, s, wrench)
    elif stage == E.STAGE_M_FIT:
        _m_fit_work(t, k, cfg, state, inbox, n_in, stamp, c, s, wrench)
    if state[E.S_DIAGT] != 0.0:
        # a step failed (this robot's flag or one flooded from the team): the schedule's
        # excitation stops and the robot holds zero wrench; no estimate is published, so
        # no controller starts either
        wrench[0] = 0.0
        wrench[1] = 0.0
        wrench[2] = 0.0
    _publish(state, stage, c, s)
    _write_message(cfg, state, n_in, k, stage, msg)


def step_kernels() -> list[tuple[Any, tuple]]:
    """The kernels :func:`estimator_step` calls as kernels of their own (not inlined),
    each with the argument types it passes them (a robot's records ``cfg``, ``state``,
    ``wrench``: 1-d C arrays of float64; its inbox: 2-d), in the order numba's type
    inference of the step reaches them, the stage entries right after ``enter_stage``
    (which calls them). ``sim.warm`` compiles them in two processes at once on a cold
    cache; ``make test`` checks the list (``sim.warm.stale_estimator_kernels``)."""
    from numba import typeof

    f8, i8, v, m = typeof(0.0), typeof(0), typeof(np.zeros(1)), typeof(np.zeros((1, 1)))
    return [
        (stage_of, (f8, v)),
        (step1_update, (v, v, i8, f8, f8)),
        (attitude_sample, (v, v, i8, i8, f8, f8)),
        (enter_stage, (i8, f8, v, v, m, i8)),
        *entry_kernels(f8, i8, v, m),
        (stage_start, (i8, v)),
        (probe_turn, (v, v, f8, f8, f8)),
        (probe_step, (v, v, m, i8, f8)),
        (step1_excitation, (f8, v, v, v)),
        (centroid_step, (v, v, m, i8, i8)),
        (avg_step, (v, v, m, i8, i8)),
        (spin_torque, (v, v, f8, f8, f8, v, f8)),
        (spin_excitation, (v, v, f8, f8, f8, f8, f8, v, f8)),
        (ls3_add, (v, i8, f8, f8, f8)),
        (common_force, (v, v, f8, f8, f8, v, f8)),
        (step3_pair, (v, v, i8, f8)),
        (hold_rotation, (v, v, f8, f8, f8, f8, f8, v)),
        (probe4_step, (v, v, m, i8, f8, i8)),
        (mass_sample, (v, i8, f8)),
        (stage_phase, (i8,)),
    ]
