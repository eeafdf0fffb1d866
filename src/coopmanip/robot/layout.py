"""Fixed-size records that cross a robot's boundary (Fig. 2, dashed box).

A robot is a sampled block with

- **cfg** ``(NCFG,)`` float64: its configuration and prior knowledge (gains, its index, what
  Sec. III lets it know). Written at set-up, read-only afterwards.
- **state** ``(NSTATE,)`` float64: its memory (filters, estimates, phase), updated in place.
- **meas** ``(NMEAS,)`` float64: its own sensor record for this step.
- **inbox** ``(max_degree, msg_width)``: the latest message from each neighbour.
- outputs **wrench** ``(3,)``: ``[f_x, f_y, tau]`` world frame, N, N m; and **msg**
  ``(msg_width,)``: what it broadcasts to its neighbours this round.

Indices are module-level integer constants, so numba folds them into the compiled code.
They are declared once, by the tables at the end of this module (``*_TABLE``: name,
width, unit, doc per field, :mod:`coopmanip.robot.records`), and checked against them at
import; :func:`records` joins them with the estimator's parts, :func:`record_view` shows
a record field by field, :func:`layout_hash` identifies the layout. Every record is plain
float64 so it can be sent as bytes over any middleware.
"""

from __future__ import annotations

import numpy as np

from coopmanip.robot.records import (
    Codes,
    Field,
    Record,
    Reserved,
    Segment,
    check_constants,
    tables_hash,
)

# ---------------------------------------------------------------------------- meas
M_VX = 0  #: measured contact-point velocity, world x, m/s (noisy, v~_Ci)
M_VY = 1  #: measured contact-point velocity, world y, m/s
M_FRESH = 2  #: 1.0 when the sensor produced a new sample this step, else 0.0 (held)
#: Oracle fields: the load state that Sec. III assumes known. NaN unless the scenario's
#: controller is allowed that knowledge (partial controller); a fully decentralized
#: robot never sees them.
M_OVX = 3  #: true v_C,x, m/s
M_OVY = 4  #: true v_C,y, m/s
M_OW = 5  #: true omega, rad/s
M_OCOS = 6  #: cos(theta): attitude of the load (body frame -> world)
M_OSIN = 7  #: sin(theta)
NMEAS = 8

# ---------------------------------------------------------------------------- task
T_XD = 0  #: x^d(t), 3 floats: v_Cx^d, v_Cy^d (m/s), omega^d (rad/s)
T_XDD = 3  #: dx^d/dt, 3 floats (m/s^2, rad/s^2)
NTASK = 6

# ---------------------------------------------------------------------------- cfg
C_INDEX = 0  #: this robot's id (0-based), also sent in its messages
C_N = 1  #: team size n (known a priori)
C_CONTROLLER = 2  #: controller code, see CTRL_*
C_TWIST_SOURCE = 3  #: TWIST_EXACT or TWIST_SENSORS
C_KV = 4  #: k_v, 1/s
C_KW = 5  #: k_omega, 1/s
C_T_CONTROL = 6  #: time at which the controller starts acting, s
C_ESTIMATOR = 7  #: 1.0: run the decentralized estimator (Sec. IV-A); controllers then use
#: the robot's own estimates (S_*_HAT) instead of cfg knowledge and oracle fields
# prior knowledge (Sec. III): what this robot believes about the load
C_M = 8  #: m, kg
C_J = 9  #: J, kg m^2
C_S = 10  #: S = sum |z_i|^2, m^2
C_ZI = 11  #: z_i in the body frame, 2 floats, m
C_ZC = 13  #: z_C in the body frame, 2 floats, m
C_DT = 15  #: control period, s
# robust law (Prop. IV.1, eqs. 9-14): see control/robust.py
C_RHO = 16  #: rho, constant part of the robust gain, 1/s^2 units of x-dot (m/s^2, rad/s^2)
C_RHO_XD = 17  #: time-varying part: rho(t) = C_RHO + C_RHO_XD * ||dx^d/dt(t)||
C_SMOOTH = 18  #: SMOOTH_NONE (paper's rho e/|e|), SMOOTH_LAYER, SMOOTH_TANH
C_DELTA = 19  #: boundary-layer width delta of the smoothed law (units of e)
C_FMAX = 20  #: per-robot force limit |f_i| <= C_FMAX, N (<= 0: no limit)
C_XHAT_TAU = 21  #: time constant of a first-order low-pass on x_hat before the law, s (0: off)
# estimator (Sec. IV-A): indices C_EST_BASE .. NCFG-1 belong to estimation/
C_EST_BASE = 24
NCFG_CORE = 24  #: cfg width of a robot without the estimator (fields above)
NCFG = 64

SMOOTH_NONE = 0
SMOOTH_LAYER = 1  #: rho e / max(|e|, delta)
SMOOTH_TANH = 2  #: rho tanh(|e|/delta) e/|e|

CTRL_NONE = 0  #: apply zero wrench
CTRL_PARTIAL = 1  #: Prop. III.1, eqs. (3)-(6)
CTRL_ROBUST = 2  #: Prop. IV.1, eqs. (9)-(10), (12)
TWIST_EXACT = 0  #: twist from the oracle fields of meas
TWIST_SENSORS = 1  #: twist from own + neighbours' measured contact velocities

# ---------------------------------------------------------------------------- state
S_PREV_VX = 0  #: own measurement of the previous round (pairs with neighbours' messages)
S_PREV_VY = 1
S_HAVE_PREV = 2  #: 1.0 once S_PREV_* is valid
S_XHAT = 3  #: the twist the controller used last step, 3 floats (logged)
S_U = 6  #: the tracking input u = [u_Cx, u_Cy, u_w] of the last step, 3 floats
S_SAT = 9  #: 1.0 if the force limit was active this step
S_XF = 10  #: low-pass filtered x_hat used by the robust law, 3 floats
S_XF_INIT = 13  #: 1.0 once S_XF is initialised
NSTATE_CORE = 16  #: state width of a robot without the estimator (fields above)
# Estimator outputs (written by estimation/, read by the controllers), world frame:
S_PHASE = 16  #: estimation step the robot is in: 0..3 = Steps 1..4, 4 = done (tracking)
S_M_HAT = 17  #: m_hat, kg
S_J_HAT = 18  #: J_hat, kg m^2
S_S_HAT = 19  #: S_hat = sum |z_i|^2, m^2
S_ZI_HAT = 20  #: z_i_hat(t), 2 floats, m
S_ZC_HAT = 22  #: z_C_hat(t), 2 floats, m
S_VC_HAT = 24  #: v_C_hat(t), 2 floats, m/s
S_W_HAT = 26  #: omega_hat(t), rad/s
S_EST_OK = 27  #: 1.0 once every estimate is usable by a controller
S_EST_BASE = 32  #: estimator private memory: S_EST_BASE .. NSTATE-1
NSTATE = 528

# ---------------------------------------------------------------------------- msg
MSG_VALID = 0  #: 1.0 if the message carries content (0 until the first delivery)
MSG_ID = 1  #: sender's index
MSG_VX = 2  #: sender's measured contact velocity of that round, m/s
MSG_VY = 3
MSG_ZBX = 4  #: sender's body-frame z_j (only when it knows it), m
MSG_ZBY = 5
#: live length: the message's floats ``0 .. MSG_LEN-1`` are in use this round (the rest
#: hold nothing the receivers read now), so delivery copies only those
MSG_LEN = 6
MSG_WIDTH_CORE = 7


# ------------------------------------------------------------------ the tables
# The source of the indices above: one row per field in slot order (name, width, unit,
# doc); check_constants (end of this module) raises if a constant disagrees with its row.
MEAS_TABLE = Segment(
    "meas",
    0,
    (
        Field("M_VX", 1, "m/s", "measured contact-point velocity, world x (noisy, v~_Ci)"),
        Field("M_VY", 1, "m/s", "measured contact-point velocity, world y"),
        Field("M_FRESH", 1, "", "1.0 when the sensor produced a new sample this step (else held)"),
        Field("M_OVX", 1, "m/s", "oracle (Sec. III; NaN unless allowed): true v_C,x"),
        Field("M_OVY", 1, "m/s", "oracle: true v_C,y"),
        Field("M_OW", 1, "rad/s", "oracle: true omega"),
        Field("M_OCOS", 1, "", "oracle: cos(theta), attitude of the load (body -> world)"),
        Field("M_OSIN", 1, "", "oracle: sin(theta)"),
    ),
)
TASK_TABLE = Segment(
    "task",
    0,
    (
        Field("T_XD", 3, "m/s, m/s, rad/s", "x^d(t): v_Cx^d, v_Cy^d, omega^d"),
        Field("T_XDD", 3, "m/s^2, m/s^2, rad/s^2", "dx^d/dt"),
    ),
)
CFG_TABLE = Segment(
    "cfg",
    0,
    (
        Field("C_INDEX", 1, "", "this robot's id (0-based), also sent in its messages"),
        Field("C_N", 1, "", "team size n (known a priori)"),
        Field("C_CONTROLLER", 1, "code", "controller, CTRL_*"),
        Field("C_TWIST_SOURCE", 1, "code", "TWIST_EXACT or TWIST_SENSORS"),
        Field("C_KV", 1, "1/s", "k_v"),
        Field("C_KW", 1, "1/s", "k_omega"),
        Field("C_T_CONTROL", 1, "s", "time at which the controller starts acting"),
        Field("C_ESTIMATOR", 1, "", "1.0: run the decentralized estimator (Sec. IV-A)"),
        Field("C_M", 1, "kg", "prior knowledge (Sec. III): m"),
        Field("C_J", 1, "kg m^2", "prior knowledge: J"),
        Field("C_S", 1, "m^2", "prior knowledge: S = sum |z_i|^2"),
        Field("C_ZI", 2, "m", "prior knowledge: z_i in the body frame"),
        Field("C_ZC", 2, "m", "prior knowledge: z_C in the body frame"),
        Field("C_DT", 1, "s", "control period"),
        Field("C_RHO", 1, "m/s^2, rad/s^2", "robust law: constant part of rho"),
        Field("C_RHO_XD", 1, "", "rho(t) = C_RHO + C_RHO_XD * ||dx^d/dt(t)||"),
        Field("C_SMOOTH", 1, "code", "SMOOTH_NONE, SMOOTH_LAYER or SMOOTH_TANH"),
        Field("C_DELTA", 1, "units of e", "boundary-layer width delta of the smoothed law"),
        Field("C_FMAX", 1, "N", "per-robot force limit (<= 0: no limit)"),
        Field("C_XHAT_TAU", 1, "s", "time constant of the low-pass on x_hat (0: off)"),
        Reserved(2),
    ),
)
STATE_TABLE = Segment(
    "state",
    0,
    (
        Field("S_PREV_VX", 1, "m/s", "own measurement of the previous round, x"),
        Field("S_PREV_VY", 1, "m/s", "own measurement of the previous round, y"),
        Field("S_HAVE_PREV", 1, "", "1.0 once S_PREV_* is valid"),
        Field("S_XHAT", 3, "m/s, m/s, rad/s", "the twist the controller used last step"),
        Field("S_U", 3, "m/s^2, m/s^2, rad/s^2", "tracking input u of the last step"),
        Field("S_SAT", 1, "", "1.0 if the force limit was active this step"),
        Field("S_XF", 3, "m/s, m/s, rad/s", "low-pass filtered x_hat (robust law)"),
        Field("S_XF_INIT", 1, "", "1.0 once S_XF is initialised"),
        Reserved(2),
        Field("S_PHASE", 1, "", "estimation step: 0..3 = Steps 1..4, 4 = done (tracking)"),
        Field("S_M_HAT", 1, "kg", "m_hat"),
        Field("S_J_HAT", 1, "kg m^2", "J_hat"),
        Field("S_S_HAT", 1, "m^2", "S_hat = sum |z_i|^2"),
        Field("S_ZI_HAT", 2, "m", "z_i_hat(t), world frame"),
        Field("S_ZC_HAT", 2, "m", "z_C_hat(t), world frame"),
        Field("S_VC_HAT", 2, "m/s", "v_C_hat(t), world frame"),
        Field("S_W_HAT", 1, "rad/s", "omega_hat(t)"),
        Field("S_EST_OK", 1, "", "1.0 once every estimate is usable by a controller"),
        Reserved(4),
    ),
)
MSG_TABLE = Segment(
    "msg",
    0,
    (
        Field("MSG_VALID", 1, "", "1.0 if the message carries content"),
        Field("MSG_ID", 1, "", "sender's index"),
        Field("MSG_VX", 1, "m/s", "sender's measured contact velocity of that round, x"),
        Field("MSG_VY", 1, "m/s", "sender's measured contact velocity of that round, y"),
        Field("MSG_ZBX", 1, "m", "sender's body-frame z_j, x (only when it knows it)"),
        Field("MSG_ZBY", 1, "m", "sender's body-frame z_j, y"),
        Field("MSG_LEN", 1, "", "live length: floats 0 .. MSG_LEN-1 are in use this round"),
    ),
)
MEAS = Record("meas", NMEAS, (MEAS_TABLE,), "NMEAS")
TASK = Record("task", NTASK, (TASK_TABLE,), "NTASK")
#: the named integer values stored in the records' code slots
CODES = (
    Codes("smooth", {"SMOOTH_NONE": 0, "SMOOTH_LAYER": 1, "SMOOTH_TANH": 2}, "C_SMOOTH"),
    Codes("controller", {"CTRL_NONE": 0, "CTRL_PARTIAL": 1, "CTRL_ROBUST": 2}, "C_CONTROLLER"),
    Codes("twist", {"TWIST_EXACT": 0, "TWIST_SENSORS": 1}, "C_TWIST_SOURCE"),
)


def records() -> tuple[Record, ...]:
    """Every record of a robot: meas, task, cfg, state, msg (core and estimator parts
    together) and the estimator's sub-records (edge block, ring-buffer slot)."""
    from coopmanip.estimation import layout as E

    return (MEAS, TASK, *E.RECORDS)


def record_view(record: str, arr: np.ndarray) -> np.void:
    """A float64 record ``arr`` seen field by field (numpy structured scalar), for
    debugging: ``record_view("state", state)["S_M_HAT"]``."""
    rec = {r.name: r for r in records()}[record]
    if arr.shape != (rec.size,) or arr.dtype != np.float64:
        raise ValueError(f"{record}: need a float64 array of shape ({rec.size},), got {arr.shape}")
    return np.ascontiguousarray(arr).view(rec.dtype())[0]


def layout_hash() -> str:
    """Identity of the record layouts: 16 hex digits of SHA-256 over the record tables
    (every record's size and each field's name, index and width, core and estimator
    parts) and the named codes (:func:`coopmanip.robot.records.tables_hash`).

    Two programs exchange records only if their layout hashes agree (the networked
    runtime refuses a node whose hash differs from the world's).
    """
    from coopmanip.estimation import layout as E

    return tables_hash(records(), CODES + E.CODES)


check_constants(
    __name__,
    globals(),
    (MEAS_TABLE, TASK_TABLE, CFG_TABLE, STATE_TABLE, MSG_TABLE),
    (MEAS, TASK),
    CODES,
    sizes={
        "NCFG": NCFG,
        "NSTATE": NSTATE,
        "C_EST_BASE": CFG_TABLE.end,
        "NCFG_CORE": CFG_TABLE.end,
        "NSTATE_CORE": STATE_TABLE.index()["S_PHASE"],
        "S_EST_BASE": STATE_TABLE.end,
        "MSG_WIDTH_CORE": MSG_TABLE.end,
    },
)
