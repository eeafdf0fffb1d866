"""THE per-robot step: estimator -> controller, from local inputs only (Fig. 2).

``robot_step`` is the only code that runs "on a robot". The in-process engine, the MuJoCo
backend and the one-process-per-robot runtime all call it; they differ only in where
``meas`` and ``inbox`` come from and where ``wrench`` and ``msg`` go. Its arguments are the
whole of what a robot knows (see ``robot/layout.py``): there is no global array, no team
sum and no access to another robot's state.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coopmanip._jit import njit_inline, njit_inline_in_loop
from coopmanip.control.partial import partial_force, tracking_input
from coopmanip.control.robust import robust_input, saturate_force
from coopmanip.estimation.robot import estimator_step
from coopmanip.robot import layout as L

__all__ = [
    "robot_step", "robot_step_paths", "paths_needed", "left_out", "team_step",
    "twist_from_sensors",
]  # fmt: skip


@njit_inline
def twist_from_sensors(
    cfg: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    c: float,
    s: float,
    out: np.ndarray,
    o: int = 0,
) -> None:
    """Twist from this robot's and its neighbours' measured contact velocities.

    With known body-frame ``z_i``, ``z_j`` and attitude ``(c, s) = (cos, sin)``:
    ``omega = sum_j z_ij^perp.(v_i - v_j) / sum_j |z_ij|^2`` (docs/paper-notes.md,
    "Correction 1", pooled
    over neighbours, weighted by ``|z_ij|^2``) and ``v_C = v_i - omega (z_i + z_C)^perp``
    (correction 2). Neighbours' velocities arrive one round late, so they are paired with
    this robot's own measurement of the previous round (``S_PREV_*``).

    Writes ``out[o:o+3] = (v_Cx, v_Cy, omega)``, world frame, m/s and rad/s.
    """
    zbx = cfg[L.C_ZI]
    zby = cfg[L.C_ZI + 1]
    num = 0.0
    den = 0.0
    if state[L.S_HAVE_PREV] > 0.0:
        vix = state[L.S_PREV_VX]
        viy = state[L.S_PREV_VY]
        for k in range(n_in):
            if inbox[k, L.MSG_VALID] > 0.0:
                dbx = zbx - inbox[k, L.MSG_ZBX]
                dby = zby - inbox[k, L.MSG_ZBY]
                zx = c * dbx - s * dby
                zy = s * dbx + c * dby
                dvx = vix - inbox[k, L.MSG_VX]
                dvy = viy - inbox[k, L.MSG_VY]
                num += -zy * dvx + zx * dvy
                den += zx * zx + zy * zy
    w = num / den if den > 0.0 else 0.0
    rbx = zbx + cfg[L.C_ZC]
    rby = zby + cfg[L.C_ZC + 1]
    rx = c * rbx - s * rby
    ry = s * rbx + c * rby
    out[o] = meas[L.M_VX] + w * ry
    out[o + 1] = meas[L.M_VY] - w * rx
    out[o + 2] = w


@njit_inline
def _estimated_load(
    t: float,
    cfg: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    wrench: np.ndarray,
    msg: np.ndarray,
) -> tuple:
    """Fully decentralized: everything about the load comes from the robot's estimator
    (run for this step). Sets the twist estimate ``S_XHAT`` and returns
    ``(ready, m, J, S, z_ix, z_iy, z_Cx, z_Cy)`` (world frame, SI units)."""
    estimator_step(t, cfg, state, meas, inbox, n_in, wrench, msg)
    out = (
        state[L.S_EST_OK] > 0.0, state[L.S_M_HAT], state[L.S_J_HAT], state[L.S_S_HAT],
        state[L.S_ZI_HAT], state[L.S_ZI_HAT + 1], state[L.S_ZC_HAT], state[L.S_ZC_HAT + 1],
    )  # fmt: skip
    xh = L.S_XHAT
    state[xh] = state[L.S_VC_HAT]
    state[xh + 1] = state[L.S_VC_HAT + 1]
    state[xh + 2] = state[L.S_W_HAT]
    return out


@njit_inline
def _given_load(
    sensed_twist: bool,
    cfg: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
) -> tuple:
    """Sec. III: load parameters from cfg, attitude (and twist) from the oracle fields.
    Sets the twist ``S_XHAT`` (measured or, with ``sensed_twist``, from the sensors when
    cfg asks for that) and returns ``(ready, m, J, S, z_ix, z_iy, z_Cx, z_Cy)`` (world
    frame, SI units)."""
    xh = L.S_XHAT
    c = meas[L.M_OCOS]
    s = meas[L.M_OSIN]
    if sensed_twist and cfg[L.C_TWIST_SOURCE] == L.TWIST_SENSORS:
        twist_from_sensors(cfg, state, meas, inbox, n_in, c, s, state, xh)
    else:
        state[xh] = meas[L.M_OVX]
        state[xh + 1] = meas[L.M_OVY]
        state[xh + 2] = meas[L.M_OW]
    zix = c * cfg[L.C_ZI] - s * cfg[L.C_ZI + 1]
    ziy = s * cfg[L.C_ZI] + c * cfg[L.C_ZI + 1]
    zcx = c * cfg[L.C_ZC] - s * cfg[L.C_ZC + 1]
    zcy = s * cfg[L.C_ZC] + c * cfg[L.C_ZC + 1]
    return True, cfg[L.C_M], cfg[L.C_J], cfg[L.C_S], zix, ziy, zcx, zcy


@njit_inline
def _controller_input(robust: bool, task: np.ndarray, cfg: np.ndarray, state: np.ndarray) -> None:
    """The controller's input ``u`` into ``S_U`` from the twist estimate ``S_XHAT``:
    Prop. IV.1 on its low-passed copy ``S_XF`` (the robust law, with ``robust`` when cfg
    asks for it), else the tracking law."""
    xh = L.S_XHAT
    if robust and cfg[L.C_CONTROLLER] == L.CTRL_ROBUST:
        xf = L.S_XF
        tau = cfg[L.C_XHAT_TAU]
        if tau > 0.0 and state[L.S_XF_INIT] > 0.0:
            a = cfg[L.C_DT] / (tau + cfg[L.C_DT])
            for k in range(3):
                state[xf + k] += a * (state[xh + k] - state[xf + k])
        else:
            for k in range(3):
                state[xf + k] = state[xh + k]
            state[L.S_XF_INIT] = 1.0
        robust_input(
            task, state[xf], state[xf + 1], state[xf + 2], cfg[L.C_RHO], cfg[L.C_RHO_XD],
            cfg[L.C_SMOOTH], cfg[L.C_DELTA], state, L.S_U,
        )  # fmt: skip
    else:
        tracking_input(
            task, state[xh], state[xh + 1], state[xh + 2], cfg[L.C_KV], cfg[L.C_KW], state,
            L.S_U,
        )  # fmt: skip


@njit_inline
def robot_step(
    t: float,
    task: np.ndarray,
    cfg: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    wrench: np.ndarray,
    msg: np.ndarray,
) -> None:
    """Advance one robot by one control step.

    Parameters
    ----------
    t : float
        Time, s.
    task : (NTASK,)
        ``x^d(t)`` and ``dx^d/dt``, the task every robot is given (m/s, rad/s, and /s).
    cfg, state, meas : records of ``robot/layout.py`` (state is updated in place).
    inbox : (max_degree, msg_width)
        Latest message from each neighbour; rows ``>= n_in`` are unused.
    n_in : int
        Number of neighbours (valid inbox rows).
    wrench : (3,) out
        ``[f_x, f_y, tau]`` to apply at the contact point until the next step, world frame,
        N and N m.
    msg : (msg_width,) out
        This robot's broadcast for this round.
    """
    robot_step_paths(True, True, True, t, task, cfg, state, meas, inbox, n_in, wrench, msg)


def paths_needed(cfg: np.ndarray) -> tuple[bool, bool, bool]:
    """The flags ``(estimator, sensed_twist, robust)`` of :func:`robot_step_paths` that
    the robots of ``cfg`` (n, C) need: whether any of them runs the estimator
    (``C_ESTIMATOR``; then all three, the estimator's team being compiled once), takes
    its twist from the sensors (``C_TWIST_SOURCE``), or runs the robust law
    (``C_CONTROLLER``)."""
    if (cfg[:, L.C_ESTIMATOR] > 0.0).any():
        return True, True, True
    sensed = bool((cfg[:, L.C_TWIST_SOURCE] == L.TWIST_SENSORS).any())
    return False, sensed, bool((cfg[:, L.C_CONTROLLER] == L.CTRL_ROBUST).any())


def left_out(paths: tuple[bool, bool, bool]) -> tuple[Any, ...]:
    """The kernels of :func:`robot_step_paths` that are inlined into the engine's loop
    (``_jit.njit_inline_in_loop``) and that a loop compiled with the flags ``paths``
    never calls: the estimator's step without ``estimator``
    (``_jit.compiling_the_loop``'s ``outside``)."""
    return () if paths[0] else (estimator_step,)


@njit_inline_in_loop
def robot_step_paths(
    estimator: bool,
    sensed_twist: bool,
    robust: bool,
    t: float,
    task: np.ndarray,
    cfg: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    inbox: np.ndarray,
    n_in: int,
    wrench: np.ndarray,
    msg: np.ndarray,
) -> None:
    """:func:`robot_step` with only some of its paths: with ``estimator`` False the robot
    never runs the estimator (it takes the given load of Sec. III), with ``sensed_twist``
    False never the twist from the sensors, with ``robust`` False never the robust law,
    whatever cfg asks; the other arguments are :func:`robot_step`'s. Where the flags are
    constants of the compiled caller (the engine's loops, ``sim.loops``), numba leaves
    the code of the paths they exclude out of it: a loop without the estimator and the
    robust law is a fraction of the machine code (and of the compilation) of the one
    with them, and about 10 % faster for the partial law (benchmarks/HISTORY.md). Callers
    exclude only paths that no robot of the team needs (:func:`paths_needed`)."""
    wrench[0] = 0.0
    wrench[1] = 0.0
    wrench[2] = 0.0  # eq. (4): no robot applies a torque (estimation may excite with one)
    # state fields are indexed in place, never sliced: slices of the record handed to the
    # control kernels cost more than the control law (measured: 77 -> 54 ns per robot-step)
    if estimator and cfg[L.C_ESTIMATOR] > 0.0:
        ready, m, J, S, zix, ziy, zcx, zcy = _estimated_load(
            t, cfg, state, meas, inbox, n_in, wrench, msg
        )
    else:
        ready, m, J, S, zix, ziy, zcx, zcy = _given_load(
            sensed_twist, cfg, state, meas, inbox, n_in
        )
        msg[L.MSG_LEN] = L.MSG_WIDTH_CORE  # (the estimator sets its own live length)
    ctrl = cfg[L.C_CONTROLLER]
    state[L.S_SAT] = 0.0
    if ctrl != L.CTRL_NONE and ready and t >= cfg[L.C_T_CONTROL]:
        _controller_input(robust, task, cfg, state)
        # eq. (3) / (9)
        partial_force(cfg[L.C_N], m, J, S, zix, ziy, zcx, zcy, state, wrench, L.S_U)
        state[L.S_SAT] = saturate_force(wrench, cfg[L.C_FMAX])

    msg[L.MSG_VALID] = 1.0
    msg[L.MSG_ID] = cfg[L.C_INDEX]
    msg[L.MSG_VX] = meas[L.M_VX]
    msg[L.MSG_VY] = meas[L.M_VY]
    msg[L.MSG_ZBX] = cfg[L.C_ZI]
    msg[L.MSG_ZBY] = cfg[L.C_ZI + 1]
    state[L.S_PREV_VX] = meas[L.M_VX]
    state[L.S_PREV_VY] = meas[L.M_VY]
    state[L.S_HAVE_PREV] = 1.0


@njit_inline
def team_step(
    t: float,
    task: np.ndarray,
    cfg: np.ndarray,
    state: np.ndarray,
    meas: np.ndarray,
    inbox: np.ndarray,
    n_in: np.ndarray,
    wrench: np.ndarray,
    outbox: np.ndarray,
) -> None:
    """Run ``robot_step`` for every robot of an in-process team (arrays stacked by robot).

    This is a loop of independent calls, robot ``i`` seeing only row ``i`` of each array;
    backends that own the physics (built-in, MuJoCo) call it once per control step.
    """
    for i in range(cfg.shape[0]):
        robot_step(t, task, cfg[i], state[i], meas[i], inbox[i], n_in[i], wrench[i], outbox[i])
