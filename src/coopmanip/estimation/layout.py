"""Record layout of the decentralized estimator (Sec. IV-A), inside the robot records.

cfg ``C_EST_BASE ..``: the schedule agreed before the start and the gains; state
``S_EST_BASE ..``: the estimator's memory; msg ``MSG_WIDTH_CORE ..``: what it broadcasts.
Outputs (``S_PHASE``, ``S_M_HAT``, ...) are in ``robot/layout.py`` because the
controllers read them.

Frame B: the estimator's body frame is the load's attitude at ``t_m`` (``edges.FIT_MID``
inside Step 1's fit window), the same instant for every robot. Body-frame estimates
are constants in B; ``psi_hat = theta - theta(t_m)`` is each robot's attitude estimate (rad).
"""

from __future__ import annotations

from coopmanip.robot import layout as L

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
S_STAGE = _s + 100  #: current stage of the schedule (see estimation/robot.py), -1 before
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
S_REG5 = S_REGI + 9  #: Step 2.3: weighted normal equations of the attitude fit (20)
NSTATE_EST = S_REG5 + 20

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
#: per sender edge: neighbour id, z_ij^B (x, y) as the sender has it; sent only until the
#: edges are agreed (stages 0-1), so it comes last and the live length (``L.MSG_LEN``)
#: ends before it afterwards
MSG_EDGES = MSG_PROBE + 1
MSG_WIDTH_EST = MSG_EDGES + 3 * DMAX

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
    "contact velocities show too little rotation",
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
    1: ("predicted relative error of the weakest edge length", "", "max", "<="),
    2: ("attitude swing explained by the applied torque", "rad", "min", ">"),
    3: ("conditioning of the net-force regressor", "", "min", ">"),
    4: ("RMS velocity change explained by the applied force", "m/s", "min", ">"),
}
#: Step 1 detects rotation when the filtered relative-velocity power is this many times
#: the filtered noise power
STEP1_SNR_NEEDED = 25.0
#: Step 1 needs every edge length to a predicted relative error of at most this
#: (``sqrt(2 sigma^2 / (sum |w_ij|^2 var(a)))`` over the fit window, ``a`` the edge's axis;
#: a conservative figure: the presets predict about 1 % and reach well under it)
STEP1_REL_NEEDED = 0.10
#: above this predicted error the run succeeds with a warning (schedule short for the noise)
STEP1_REL_WARN = 0.02
#: Step 2 needs an attitude swing from the torque of this many rad per m/s of sensor
#: sigma (the attitude estimate's noise grows with it): 0.05 rad at sigma = 0.2 m/s
STEP2_SWING_PER_SIGMA = 0.25
#: Step 4 needs this RMS velocity change from the force, in units of the sensor sigma
STEP4_SPEED_NEEDED = 0.05

assert NSTATE_EST <= L.NSTATE, "estimator state does not fit in NSTATE"
