"""Record layout of the decentralized estimator (Sec. IV-A), inside the robot records.

cfg ``C_EST_BASE ..``: the schedule agreed before the start and the gains; state
``S_EST_BASE ..``: the estimator's memory; msg ``MSG_WIDTH_CORE ..``: what it broadcasts.
Outputs (``S_PHASE``, ``S_M_HAT``, ...) are in ``robot/layout.py`` because the
controllers read them. The tables at the end of this module declare every index
(:mod:`coopmanip.robot.records`): the estimator's parts of cfg, state and msg, the
per-edge block (``EDGE_BLOCK``, ``DMAX`` of them at ``S_EDGE``) and the ring-buffer slot
(``OWN_SLOT``, ``NOWN`` of them at ``S_OWN``); ``RECORDS`` are the full robot records,
``STAGES`` the schedule's named stages.

Frame B: the estimator's body frame is the load's attitude at ``t_m`` (``edges.FIT_MID``
inside Step 1's fit window), the same instant for every robot. Body-frame estimates
are constants in B; ``psi_hat = theta - theta(t_m)`` is each robot's attitude estimate (rad).
"""

from __future__ import annotations

from coopmanip.robot import layout as L
from coopmanip.robot.records import (
    Codes,
    Field,
    Overlay,
    Record,
    Reserved,
    Segment,
    check_constants,
)

DMAX = 10  #: largest number of neighbours a robot can have with the estimator on

# ---------------------------------------------------------------------------- cfg
_c = L.C_EST_BASE
C_T1 = _c + 0  #: end of Step 1 (edge geometry), s
C_T2 = _c + 1  #: end of Step 2 (z_i, S, omega, J), s
C_T3 = _c + 2  #: end of Step 3 (z_C), s
C_T4 = _c + 3  #: end of Step 4 (v_C, m): estimation done, s
C_TAU0 = _c + 4  #: Step 1 excitation torque amplitude per robot, N m
C_KZ = _c + 5  #: Steps 2-3 excitation gain k_z (f_i = k_z z_i^perp ...), N/m
C_NU = _c + 6  #: Steps 2-3 excitation angular frequency nu, rad/s
C_FBAR = _c + 7  #: Steps 3-4 common force amplitude |f_bar| per robot, N
C_NUF = _c + 8  #: angular frequency of the rotating common force f_bar(t), rad/s
C_FTAU = _c + 9  #: low-pass time constant of the edge signals in Step 1, s (0: none)
C_K1 = _c + 10  #: Step 3 observer gain k_1, 1/s
C_COBS = _c + 11  #: Step 3 observer gain c
C_EPS = _c + 12  #: consensus step used for psi_hat agreement (0..1)
C_WIN = _c + 13  #: duration of each consensus window inside a step, s
C_DEG = _c + 14  #: this robot's degree (number of neighbours)
C_PSI_GAIN = _c + 15  #: neighbour averaging of omega/v_C and consensus gain on psi_hat
#: (0: off, each robot uses its own edges only, exact on noise-free data)
C_PSI_TAU = _c + 16  #: time constant of the attitude correction from edge directions, s
C_PSI_VREF = _c + 17  #: relative speed below which that correction fades out, m/s
C_LAT = _c + 18  #: network latency in rounds (a property of the radio, known to robots)
C_SIG = _c + 19  #: the robot's own sensor noise std per component, m/s (its data sheet)
C_JTAU = _c + 20  #: Step 2.3 local-torque excitation amplitude per robot, N m (0: forces)
C_GMAX = _c + 21  #: largest factor the team may scale its excitation by (1: no adaptation)

# ---------------------------------------------------------------------------- state
_s = L.S_EST_BASE
S_OWN = _s + 1  #: ring buffer of NOWN slots x OWN_W floats, indexed by step % NOWN
NOWN = 8  #: supports network latency up to NOWN - 1 rounds
OWN_VX = 0  #: own measured contact velocity at that step (2)
OWN_PHI = 2  #: angular impulse regressor at that step (Step 2): k_z S sum cos dt
OWN_P = 3  #: 2-vector regressor at that step (Step 3: -sum R^T F^perp dt; Step 4: sum F dt)
OWN_CX = 6  #: the centroid iterate this robot sent at that step (2)
OWN_W = 8
S_PSI = _s + 65  #: psi_hat at time S_TPSI, rad
S_TPSI = _s + 66  #: time of S_PSI (time of the latest measurement pair), s
S_WPAIR = _s + 67  #: team-smoothed omega_hat at S_TPSI, rad/s
S_WLOC = _s + 68  #: this robot's local omega from its own edges (at S_TPSI), rad/s
S_CX = _s + 69  #: centroid iterate (frame B), 2 floats
S_AVG = _s + 71  #: static-consensus mass y_i (4 floats); the estimate is y_i / S_AVGZ
S_ZCB = _s + 75  #: z_C estimate in frame B, 2 floats
S_WOBS = _s + 77  #: Step 3 observer's omega, rad/s
S_ZIB = _s + 78  #: z_i estimate in frame B (frozen after Step 2.1), 2 floats
S_PHI = _s + 80  #: running angular-impulse regressor (Step 2) / 2-vector P (Steps 3, 4): 3
S_REG = _s + 83  #: regression sums and observer memory (14 floats), meaning per step
NREG = 14
S_VLOC = _s + 97  #: this robot's own v_C estimate at S_TPSI, 2 floats
S_PSI_OK = _s + 99  #: 1 once psi_hat is defined (after Step 1's fit)
S_STAGE = _s + 100  #: current stage of the schedule (see estimation/schedule.py), -1 before
S_DIAG = _s + 101  #: diagnosis bit flags (DIAG_*), 0 when all is well
S_AVGWIN = _s + 102  #: id of the static-consensus window in progress (0: none)
S_CX_K0 = _s + 103  #: first round of the centroid iteration (older values are not its)
S_AVGZ = _s + 104  #: static-consensus weight z_i
S_SIGY = _s + 105  #: running sum of the mass this robot has sent, 4 floats
S_SIGZ = _s + 109  #: running sum of the weight it has sent
S_EDGE = _s + 110  #: per-neighbour-slot blocks, DMAX x EW floats
# per-edge block fields
E_STAMP = 0  #: stamp of the last neighbour sample used
E_WF = 1  #: filtered w_ij (2)
E_IR = 3  #: raw (trapezoid) integral of w_ij since fit start (2)
E_IF = 5  #: filtered integral (2)
E_SW = 7  #: LS sum of weights w = |w_f|^2
E_HAVE = 8  #: 1 once the fit has started (t >= t_a)
E_SXX = 9  #: LS sum w |a|^2
E_SXY = 10  #: LS sum w (I_f . a)
E_ZB = 11  #: z_ij in frame B (2), agreed between the edge's two ends
E_WLAST = 13  #: previous raw w_ij (2), for the trapezoid integral
E_TLAST = 15  #: stamp of E_WLAST
E_W = 16  #: latest raw w_ij (2)
E_ID = 18  #: neighbour id of this slot (-1 unknown)
E_D = 19  #: fitted |z_ij| (own fit)
E_FRESH = 20  #: 1 if E_W was updated this step
E_SA = 21  #: LS sum w a (2)
E_SI = 23  #: LS sum w I_f (2)
E_N = 31  #: number of samples in the fit
E_SW2 = 30  #: LS sum w^2 = |w_f|^4 (the filter's lag correction, edges.py)
# Step 1 only (stage 0), in the slots of E_RHOY: avg_start clears them before their use
E_SW2A = 25  #: LS sum w^2 a (2)
E_SA0 = 27  #: unweighted sum of the axis a (2)
E_RHOY = 25  #: last running sum of mass received from this neighbour (4)
E_RHOZ = 29  #: last running sum of weight received
#: Step 1 only, before the fit ends: the raw integral at the frame-B instant (2, in the
#: slots of E_ZB, which the fit fills at t_b) and the stamp time it was taken at (in the
#: slot of E_RHOZ, which the consensus uses only from Step 2 on; < 0: not taken yet)
E_IM = E_ZB
E_TM = E_RHOZ
EW = 32
# adaptive excitation, team diagnosis and information record (after the edge blocks)
_x = S_EDGE + DMAX * EW
S_GAIN = _x + 0  #: gain g of Step 1's current torque profile (1 unless the probe adapted it)
S_G1START = _x + 1  #: start of Step 1's (possibly restarted) excitation profile, s
S_PROBE = _x + 2  #: Step 1 probe: min over the team of the predicted peak edge speed^2, m^2/s^2
S_PROBE_DONE = _x + 3  #: 0: probe measuring, 1: own value in and flooding, 2: final profile
S_DIAGT = _x + 4  #: team diagnosis: OR of every robot's S_DIAG (flooded through messages)
S_GAINF = _x + 5  #: gain of the force excitation of Steps 3-4 (g capped by the force limit)
S_INFO = _x + 6  #: per step k = 1..4: (signal, needed) at S_INFO + 2 (k - 1), see INFO_TEXT
NINFO = 8
S_PROBE_ROUND = S_INFO + NINFO  #: number of probe decisions taken so far
S_BRAKE0 = S_PROBE_ROUND + 1  #: start of the profile being mirrored to brake (s); NaN: none
S_BRAKE_T = S_PROBE_ROUND + 2  #: time the brake started, s
S_BRAKE_G = S_PROBE_ROUND + 3  #: gain of the profile being mirrored
S_GAINL = S_PROBE_ROUND + 4  #: excitation gain of Steps 2-4 (nominal-profile equivalent)
S_WJF = S_GAINL + 1  #: Step 2.3: omega_hat low-passed once and twice (2), rad/s
S_REGI = S_WJF + 2  #: Step 2.3: sums of the fit of J on the integrated psi_hat (9)
S_P4REG = S_REGI  #: Step 4 probe: own v_C_hat regressed on the impulse (9 LS sums)
S_REG5 = S_REGI + 9  #: Step 2.3: weighted normal equations of the attitude fit (20)
#: an angle (rad) and its cosine and sine (3): those of S_PSI when it was last propagated,
#: so that attitudes a small increment away need no libm call (common.attitude_cos_sin)
S_PSI_CS = S_REG5 + 20
#: two anchors (angle, cosine, sine) of the excitations' phases: the torque or spin
#: profile (Steps 1-3) and the common force (Steps 3-4), so that the cosines of a phase
#: that advances a little every step need no libm call (geometry.anchored_cos_sin)
S_EXC_CS = S_PSI_CS + 3
#: Step 1 probe: this robot's low-passed own contact velocity (2, m/s), its last sample
#: well above the noise (2, m/s; NaN: none yet) and the angle that velocity has turned
#: since the current profile's start (rad), counted over such samples
S_PROBE_VF = S_EXC_CS + 6
S_PROBE_VLAST = S_PROBE_VF + 2
S_PROBE_TURN = S_PROBE_VF + 4
#: Step 1: the predicted relative error of the weakest edge length alone (S_INFO holds
#: that of the edge vector, length and direction); it weighs the J fit that carries the
#: edges' length scale (Step 2.3)
S_STEP1_LEN = S_PROBE_VF + 5
NSTATE_EST = S_EXC_CS + 6 + 7  # (1 reserved)

# ---------------------------------------------------------------------------- msg
_m = L.MSG_WIDTH_CORE
MSG_STAMP = _m + 0  #: step index of the MSG_VX/VY sample
MSG_DEG = _m + 1  #: sender's degree
MSG_WLOC = _m + 2  #: sender's local omega (from its edges)
MSG_PSI = _m + 3  #: sender's psi_hat (at MSG_TPSI)
MSG_TPSI = _m + 4
MSG_CX = _m + 5  #: sender's centroid iterate, 2 floats
MSG_AVG = _m + 7  #: sender's running sums of consensus mass sent, 4 floats
MSG_VF = _m + 11  #: sender's v_C estimate, 2 floats
MSG_AVGWIN = _m + 13  #: id of the sender's static-consensus window
MSG_AVGZ = MSG_AVGWIN + 1  #: sender's running sum of consensus weight sent
MSG_PSI_OK = MSG_AVGZ + 1  #: 1 once the sender's MSG_PSI / MSG_WLOC are defined
MSG_DIAG = MSG_PSI_OK + 1  #: sender's team diagnosis (S_DIAGT), flooded
MSG_PROBE = MSG_DIAG + 1  #: sender's Step 1 probe minimum (NaN until it has one)
#: per sender edge: neighbour id, z_ij^B (x, y) as the sender has it; sent only from the
#: end of Step 1's fit until the edges are agreed (stages 0-1), one entry per own edge, so
#: it comes last and the live length (``L.MSG_LEN``) covers just those entries
MSG_EDGES = MSG_PROBE + 1
MSG_WIDTH_EST = MSG_EDGES + 3 * DMAX

# ---------------------------------------------------------------------------- stages
# The estimator's schedule (estimation/schedule.py: stage_of), stored in S_STAGE
STAGE_EDGES = 0  #: [0, T1) Step 1: torque excitation, fit z_ij per edge
STAGE_CENTROID = 1  #: [T1, T1+W) Step 2.1: agree z_ij^B, centroid iterations -> z_i^B
STAGE_S_AVG = 2  #: [T1+W, T1+2W) Step 2.1: average consensus -> S
STAGE_J_FIT = 3  #: [T1+2W, T2-W) Step 2.3: spin excitation, regression -> J_i
STAGE_J_AVG = 4  #: [T2-W, T2) Step 2.3: average consensus -> J
STAGE_ZC_FIT = 5  #: [T2, T3-W) Step 3: spin + common force, LS warm start + observer
STAGE_ZC_AVG = 6  #: [T3-W, T3) Step 3: average consensus -> z_C^B
STAGE_M_FIT = 7  #: [T3, T4-W) Step 4: common force, regression sums of the robot
STAGE_M_AVG = 8  #: [T4-W, T4) Step 4: average consensus of the sums -> m
STAGE_TRACK = 9  #: [T4, ...) tracking: psi, omega, v_C, z_i(t), z_C(t) keep updating

# diagnosis flags: a step that fails sets its flag and the team stops there (the first
# failure is the cause; later steps are not flagged). The numbers behind each flag are in
# S_INFO (signal seen, signal needed) and INFO_TEXT says what they are.
DIAG_NO_ROTATION = 1  #: Step 1 saw too little rotation: z_ij cannot be estimated
DIAG_S_ZERO = 2  #: S_hat ~ 0 although Step 1 fitted every edge (contacts coincide)
DIAG_J_DEGENERATE = 4  #: Step 2 saw too little angular response to the torque
DIAG_ZC_DEGENERATE = 8  #: Step 3 regression singular (no net force or no rotation)
DIAG_M_DEGENERATE = 16  #: Step 4 saw too little linear response to the force
DIAG_TEXT = {
    DIAG_NO_ROTATION: "Step 1 (edge vectors z_ij) ended without enough signal: the relative "
    "contact velocities do not fix every edge vector: too little rotation, or edges too short "
    "for the sensor noise",
    DIAG_S_ZERO: "Step 2.1: S_hat = 0 although every edge was fitted: the contact points "
    "coincide, the control law (3) is undefined",
    DIAG_J_DEGENERATE: "Step 2.3 (inertia J) ended without enough signal: too little "
    "rotation in response to the applied torque",
    DIAG_ZC_DEGENERATE: "Step 3 (centre of mass z_C) ended without enough signal: the "
    "regression is singular (no net force or no rotation)",
    DIAG_M_DEGENERATE: "Step 4 (mass m) ended without enough signal: too little linear "
    "acceleration in response to the applied force",
}
#: step (1..4) whose S_INFO pair belongs to each flag
DIAG_STEP = {
    DIAG_NO_ROTATION: 1,
    DIAG_S_ZERO: 1,
    DIAG_J_DEGENERATE: 2,
    DIAG_ZC_DEGENERATE: 3,
    DIAG_M_DEGENERATE: 4,
}
#: what the (signal, needed) pair of step k measures: (quantity, unit, team value, test)
#: where the team value is the worst robot's ("max" or "min") and test says which way
INFO_TEXT = {
    1: ("predicted relative error of the weakest edge vector", "", "max", "<="),
    2: ("attitude swing explained by the applied torque", "rad", "min", ">"),
    3: ("conditioning of the net-force regressor", "", "min", ">"),
    4: ("RMS velocity change explained by the applied force", "m/s", "min", ">"),
}
#: Step 1 detects rotation when the filtered relative-velocity power is this many times
#: the filtered noise power
STEP1_SNR_NEEDED = 25.0
#: Step 1 needs every edge vector to a predicted relative error of at most this: that of
#: its length, ``sqrt(2 sigma^2 / (sum |w_ij|^2 var(a)))`` over the fit window (``a`` the
#: edge's axis), and that of its direction, ``sigma window / (|z_ij| sqrt(6 N))`` (``N``
#: samples; edges.py::_fit_edge), in quadrature (the presets predict about 1.5 %)
STEP1_REL_NEEDED = 0.10
#: above this predicted error the run succeeds with a warning (schedule short for the noise)
STEP1_REL_WARN = 0.02
#: Step 2 needs an attitude swing from the torque of this many rad per m/s of sensor
#: sigma (the attitude estimate's noise grows with it): 0.05 rad at sigma = 0.2 m/s
STEP2_SWING_PER_SIGMA = 0.25
#: Step 4 needs this RMS velocity change from the force, in units of the sensor sigma
STEP4_SPEED_NEEDED = 0.05


# ------------------------------------------------------------------ the tables
# The source of the indices above (see coopmanip.robot.records): one row per field in
# slot order; check_constants (below) raises if a constant disagrees with its row.
OWN_SLOT = Record(
    "own_slot",
    OWN_W,
    (
        Segment(
            "own_slot",
            0,
            (
                Field("OWN_VX", 2, "m/s", "own measured contact velocity at that step"),
                Field(
                    "OWN_PHI", 1, "N m s", "angular impulse regressor (Step 2): k_z S sum cos dt"
                ),
                Field(
                    "OWN_P",
                    2,
                    "N s",
                    "2-vector regressor (Step 3: -sum R^T F^perp dt; Step 4: sum F dt)",
                ),
                Reserved(1),
                Field("OWN_CX", 2, "m", "the centroid iterate this robot sent at that step"),
            ),
        ),
    ),
    "OWN_W",
)
EDGE_BLOCK = Record(
    "edge",
    EW,
    (
        Segment(
            "edge",
            0,
            (
                Field("E_STAMP", 1, "", "stamp (step) of the last neighbour sample used"),
                Field("E_WF", 2, "m/s", "filtered w_ij"),
                Field("E_IR", 2, "m", "raw (trapezoid) integral of w_ij since fit start"),
                Field("E_IF", 2, "m", "filtered integral"),
                Field("E_SW", 1, "m^2/s^2", "LS sum of weights w = |w_f|^2"),
                Field("E_HAVE", 1, "", "1 once the fit has started (t >= t_a)"),
                Field("E_SXX", 1, "m^4/s^2", "LS sum w |a|^2"),
                Field("E_SXY", 1, "m^3/s^2", "LS sum w (I_f . a)"),
                Field("E_ZB", 2, "m", "z_ij in frame B, agreed between the edge's two ends"),
                Overlay(
                    "E_ZB",
                    (Field("E_IM", 2, "m", "Step 1 before the fit ends: raw integral at t_m"),),
                ),
                Field("E_WLAST", 2, "m/s", "previous raw w_ij, for the trapezoid integral"),
                Field("E_TLAST", 1, "", "stamp of E_WLAST"),
                Field("E_W", 2, "m/s", "latest raw w_ij"),
                Field("E_ID", 1, "", "neighbour id of this slot (-1 unknown)"),
                Field("E_D", 1, "m", "fitted |z_ij| (own fit)"),
                Field("E_FRESH", 1, "", "1 if E_W was updated this step"),
                Field("E_SA", 2, "m^3/s^2", "LS sum w a"),
                Field("E_SI", 2, "m^3/s^2", "LS sum w I_f"),
                Field("E_RHOY", 4, "", "last running sum of mass received from this neighbour"),
                Overlay(
                    "E_RHOY",
                    (
                        Field("E_SW2A", 2, "m^5/s^4", "Step 1 only: LS sum w^2 a"),
                        Field("E_SA0", 2, "m", "Step 1 only: unweighted sum of the axis a"),
                    ),
                    "Step 1 only: avg_start clears them before the consensus uses E_RHOY",
                ),
                Field("E_RHOZ", 1, "", "last running sum of weight received"),
                Overlay(
                    "E_RHOZ",
                    (
                        Field(
                            "E_TM", 1, "s", "Step 1 before the fit ends: time of E_IM (< 0: none)"
                        ),
                    ),
                ),
                Field("E_SW2", 1, "m^4/s^4", "LS sum w^2 = |w_f|^4 (the filter's lag correction)"),
                Field("E_N", 1, "", "number of samples in the fit"),
            ),
        ),
    ),
    "EW",
)
CFG_TABLE = Segment(
    "cfg",
    L.C_EST_BASE,
    (
        Field("C_T1", 1, "s", "end of Step 1 (edge geometry)"),
        Field("C_T2", 1, "s", "end of Step 2 (z_i, S, omega, J)"),
        Field("C_T3", 1, "s", "end of Step 3 (z_C)"),
        Field("C_T4", 1, "s", "end of Step 4 (v_C, m): estimation done"),
        Field("C_TAU0", 1, "N m", "Step 1 excitation torque amplitude per robot"),
        Field("C_KZ", 1, "N/m", "Steps 2-3 excitation gain k_z"),
        Field("C_NU", 1, "rad/s", "Steps 2-3 excitation angular frequency nu"),
        Field("C_FBAR", 1, "N", "Steps 3-4 common force amplitude |f_bar| per robot"),
        Field("C_NUF", 1, "rad/s", "angular frequency of the rotating common force"),
        Field("C_FTAU", 1, "s", "low-pass time constant of Step 1's edge signals (0: none)"),
        Field("C_K1", 1, "1/s", "Step 3 observer gain k_1"),
        Field("C_COBS", 1, "", "Step 3 observer gain c"),
        Field("C_EPS", 1, "", "consensus step of the psi_hat agreement (0..1)"),
        Field("C_WIN", 1, "s", "duration of each consensus window inside a step"),
        Field("C_DEG", 1, "", "this robot's degree (number of neighbours)"),
        Field("C_PSI_GAIN", 1, "", "neighbour averaging of omega/v_C, gain on psi_hat (0: off)"),
        Field("C_PSI_TAU", 1, "s", "time constant of the attitude correction from edges"),
        Field("C_PSI_VREF", 1, "m/s", "relative speed below which that correction fades"),
        Field("C_LAT", 1, "rounds", "network latency (a property of the radio)"),
        Field("C_SIG", 1, "m/s", "the robot's own sensor noise std per component"),
        Field("C_JTAU", 1, "N m", "Step 2.3 local-torque excitation amplitude (0: forces)"),
        Field("C_GMAX", 1, "", "largest factor the team may scale its excitation by"),
        Reserved(L.NCFG - L.C_EST_BASE - 22),
    ),
)
STATE_TABLE = Segment(
    "state",
    L.S_EST_BASE,
    (
        Reserved(1),
        Field(
            "S_OWN", NOWN * OWN_W, "", "ring buffer of NOWN slots, indexed by step % NOWN", OWN_SLOT
        ),
        Field("S_PSI", 1, "rad", "psi_hat at time S_TPSI"),
        Field("S_TPSI", 1, "s", "time of S_PSI (time of the latest measurement pair)"),
        Field("S_WPAIR", 1, "rad/s", "team-smoothed omega_hat at S_TPSI"),
        Field("S_WLOC", 1, "rad/s", "this robot's local omega from its own edges"),
        Field("S_CX", 2, "m", "centroid iterate (frame B)"),
        Field("S_AVG", 4, "", "static-consensus mass y_i; the estimate is y_i / S_AVGZ"),
        Field("S_ZCB", 2, "m", "z_C estimate in frame B"),
        Field("S_WOBS", 1, "rad/s", "Step 3 observer's omega"),
        Field("S_ZIB", 2, "m", "z_i estimate in frame B (frozen after Step 2.1)"),
        Field("S_PHI", 3, "", "running regressor: angular impulse (Step 2) / 2-vector P (3, 4)"),
        Field("S_REG", NREG, "", "regression sums and observer memory, meaning per step"),
        Field("S_VLOC", 2, "m/s", "this robot's own v_C estimate at S_TPSI"),
        Field("S_PSI_OK", 1, "", "1 once psi_hat is defined (after Step 1's fit)"),
        Field("S_STAGE", 1, "code", "stage of the schedule (STAGE_*), -1 before"),
        Field("S_DIAG", 1, "flags", "diagnosis bit flags (DIAG_*), 0 when all is well"),
        Field("S_AVGWIN", 1, "", "id of the static-consensus window in progress (0: none)"),
        Field("S_CX_K0", 1, "", "first round of the centroid iteration"),
        Field("S_AVGZ", 1, "", "static-consensus weight z_i"),
        Field("S_SIGY", 4, "", "running sum of the mass this robot has sent"),
        Field("S_SIGZ", 1, "", "running sum of the weight it has sent"),
        Field("S_EDGE", DMAX * EW, "", "per-neighbour-slot blocks", EDGE_BLOCK),
        Field("S_GAIN", 1, "", "gain g of Step 1's current torque profile"),
        Field("S_G1START", 1, "s", "start of Step 1's (possibly restarted) excitation"),
        Field("S_PROBE", 1, "m^2/s^2", "Step 1 probe: team min of the predicted peak edge speed^2"),
        Field("S_PROBE_DONE", 1, "", "0: probe measuring, 1: own value in, 2: final profile"),
        Field("S_DIAGT", 1, "flags", "team diagnosis: OR of every robot's S_DIAG"),
        Field("S_GAINF", 1, "", "gain of the force excitation of Steps 3-4"),
        Field("S_INFO", NINFO, "", "per step k = 1..4: (signal, needed), see INFO_TEXT"),
        Field("S_PROBE_ROUND", 1, "", "number of probe decisions taken so far"),
        Field("S_BRAKE0", 1, "s", "start of the profile being mirrored to brake (NaN: none)"),
        Field("S_BRAKE_T", 1, "s", "time the brake started"),
        Field("S_BRAKE_G", 1, "", "gain of the profile being mirrored"),
        Field("S_GAINL", 1, "", "excitation gain of Steps 2-4 (nominal-profile equivalent)"),
        Field("S_WJF", 2, "rad/s", "Step 2.3: omega_hat low-passed once and twice"),
        Field("S_REGI", 9, "", "Step 2.3: sums of the fit of J on the integrated psi_hat"),
        Overlay(
            "S_REGI",
            (Field("S_P4REG", 9, "", "Step 4 probe: own v_C_hat on the impulse, LS sums"),),
            "Step 4 only: Step 2.3's sums are consumed when its consensus starts",
        ),
        Field("S_REG5", 20, "", "Step 2.3: weighted normal equations of the attitude fit"),
        Field("S_PSI_CS", 3, "rad, -, -", "S_PSI when last propagated, its cosine and sine"),
        Field("S_EXC_CS", 6, "rad, -, -", "anchors of the profile's and the force's phases"),
        Field("S_PROBE_VF", 2, "m/s", "Step 1 probe: own contact velocity, low-passed"),
        Field("S_PROBE_VLAST", 2, "m/s", "... its last sample well above the noise (NaN: none)"),
        Field("S_PROBE_TURN", 1, "rad", "... the angle it turned since the profile's start"),
        Field("S_STEP1_LEN", 1, "", "Step 1: predicted relative error of the weakest length"),
        Reserved(L.NSTATE - L.S_EST_BASE - 495),
    ),
)
MSG_TABLE = Segment(
    "msg",
    L.MSG_WIDTH_CORE,
    (
        Field("MSG_STAMP", 1, "", "step index of the MSG_VX/VY sample"),
        Field("MSG_DEG", 1, "", "sender's degree"),
        Field("MSG_WLOC", 1, "rad/s", "sender's local omega (from its edges)"),
        Field("MSG_PSI", 1, "rad", "sender's psi_hat (at MSG_TPSI)"),
        Field("MSG_TPSI", 1, "s", "time of MSG_PSI"),
        Field("MSG_CX", 2, "m", "sender's centroid iterate"),
        Field("MSG_AVG", 4, "", "sender's running sums of consensus mass sent"),
        Field("MSG_VF", 2, "m/s", "sender's v_C estimate"),
        Field("MSG_AVGWIN", 1, "", "id of the sender's static-consensus window"),
        Field("MSG_AVGZ", 1, "", "sender's running sum of consensus weight sent"),
        Field("MSG_PSI_OK", 1, "", "1 once the sender's MSG_PSI / MSG_WLOC are defined"),
        Field("MSG_DIAG", 1, "flags", "sender's team diagnosis (S_DIAGT), flooded"),
        Field("MSG_PROBE", 1, "m^2/s^2", "sender's Step 1 probe minimum (NaN until it has one)"),
        Field(
            "MSG_EDGES",
            3 * DMAX,
            "m",
            "per own edge: neighbour id, z_ij^B (x, y); from the fit to Step 2.1 only",
            shape=(DMAX, 3),
        ),
    ),
)
#: the full robot records, core (robot/layout.py) and estimator parts
CFG = Record("cfg", L.NCFG, (L.CFG_TABLE, CFG_TABLE), "NCFG")
STATE = Record("state", L.NSTATE, (L.STATE_TABLE, STATE_TABLE), "NSTATE")
MSG = Record("msg", MSG_WIDTH_EST, (L.MSG_TABLE, MSG_TABLE), "MSG_WIDTH_EST")
RECORDS = (CFG, STATE, MSG, EDGE_BLOCK, OWN_SLOT)
STAGES = {name: value for name, value in globals().items() if name.startswith("STAGE_")}
CODES = (
    Codes("stage", STAGES, "S_STAGE"),
    Codes(
        "diag",
        {n: v for n, v in globals().items() if n.startswith("DIAG_") and isinstance(v, int)},
        "S_DIAG",
    ),
)

check_constants(
    __name__,
    globals(),
    (CFG_TABLE, STATE_TABLE, MSG_TABLE, *OWN_SLOT.segments, *EDGE_BLOCK.segments),
    (OWN_SLOT, EDGE_BLOCK, MSG),
    CODES,
    sizes={
        "DMAX": DMAX,
        "NOWN": NOWN,
        "NREG": NREG,
        "NINFO": NINFO,
        "NSTATE_EST": STATE_TABLE.end,
    },
)
