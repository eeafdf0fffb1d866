"""Step 1's excitation and the probe that adapts it (the robots know neither m nor J).

Every robot applies the local torque ``g tau_0 sin(2 pi (t - t_0) / (T1 - t_0))`` and no
force (``estimation/edges.py`` fits the edges from the rotation it causes).

The probe: at ``t_0 + PROBE_AT T1`` every
robot predicts, from its edges' raw integrals ``|int w_ij| ~ |z_ij| theta``, the peak edge
speed of the nominal profile on its weakest edge; the team agrees on the minimum by
min-flooding it through the messages until ``t_0 + PROBE_END T1`` (the decision is taken
by the clock, so every robot takes the same one at the same step). If the fit window will
see at least ``PROBE_LO`` times the needed relative-velocity power and the peak edge speed
is within ``[PROBE_U_LO, PROBE_U_HI]`` (m/s) the profile is kept (the presets: nothing
changes). Too weak for the noise or too slow for the fit's arc: the profile restarts now
with the gain aiming at ``PROBE_AIM`` times the needed power and at least ``PROBE_U_AIM``;
not resolved at all: the gain steps up by ``PROBE_STEP`` and the probe runs once more.
Too fast (a light load spins fast, which degrades the fit and the later steps; a quiet
sensor is no reason to weaken the excitation, since the later steps' accuracy is not set
by Step 1's noise alone): the team first brakes with the time
mirror of the torque so far, which returns the rotation rate to its initial value whatever
J is, then restarts gently. Gains stay within ``[1 / C_GMAX, C_GMAX]``; Steps 2-4 scale
their excitation by ``g D / T1`` of the final profile (``D`` its duration).

The probe's own value comes from the edges' integrals only while the load has turned
little: the integral is the chord ``2 |z_ij| sin(theta / 2)``, not the arc ``|z_ij|
theta``. A large team spins its load through several turns by the probe time (300 robots
on paper-n10's ring: 5.8 rad at ``t = 7 s``); read from the integrals alone, its weakest
edge is not even resolved and the gain would go up tenfold, twice. Each robot therefore also
counts the angle the load has turned since the profile's start, from the direction of its
own contact velocity (``probe_turn``: no force acts, so the centre of mass stays at rest
and that velocity turns with the load); from ``PROBE_TURN_BIG`` rad on, the edges' filtered
speeds are read instead (``u = omega_pk |z_ij|`` with the filter's lag taken out).
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit
from coopmanip.estimation import layout as E
from coopmanip.estimation.common import min_flood
from coopmanip.estimation.edges import FIT_POWER, wf_noise
from coopmanip.model.geometry import anchored_cos_sin
from coopmanip.robot import layout as L

__all__ = ["probe_decide", "probe_own", "probe_step", "probe_turn", "step1_excitation"]

PROBE_AT = 0.175  #: probe time after the profile's start, / T1: own value from the edges
PROBE_END = 0.2  #: decision time after the profile's start, / T1 (after a min-flood)
PROBE_LO = 1.6  #: keep the profile if the predicted fit power is >= this x the needed one
#: ... and the weakest edge's peak relative speed omega_pk |z_ij| (m/s) is in
#: [PROBE_U_LO, PROBE_U_HI]: below, the fit's arc is too short whatever the noise; above,
#: the spin is too fast for the later steps. Both are physical limits, independent of sigma
#: (an SNR far above the need is no reason to weaken the excitation).
PROBE_U_LO = 0.12
PROBE_U_HI = 0.7
PROBE_U_AIM = 0.3  #: when adapting, aim at least at this peak relative speed, m/s
PROBE_AIM = 4.0  #: when adapting up, aim at least at this x the needed power
PROBE_AIM_STRONG = 10.0  #: when adapting down, at least this x (keep the arc the fit needs)
PROBE_STEP = 10.0  #: gain step when the probe could not resolve the rotation
PROBE_ROUNDS = 2  #: at most this many probe decisions
#: the probe counts the load's turn over own-velocity samples this many times the noise
PROBE_TURN_SNR = 100.0
#: from this turn at the probe time (rad) the edges' integrals read the chord, not the arc,
#: too short to be taken (sin(x) / x = 0.91 at half of it): the edges' speeds are read
PROBE_TURN_BIG = 1.5


@njit
def step1_excitation(t: float, cfg: np.ndarray, state: np.ndarray, wrench: np.ndarray) -> None:
    """Step 1 wrench: no force, local torque ``g tau_0 sin(2 pi (t - t_0) / (T1 - t_0))``
    (N m), ``g = 1``, ``t_0 = 0`` unless the probe adapted it; while braking, the mirror
    image (in time, negated) of the profile being left, which returns the load's rotation
    rate to its value at that profile's start whatever J is. The profile's sine comes
    from the anchor ``S_EXC_CS`` of ``state``."""
    t0 = state[E.S_G1START]
    t1 = cfg[E.C_T1]
    if t < t0 and not np.isnan(state[E.S_BRAKE0]):
        b0 = state[E.S_BRAKE0]
        tm = 2.0 * state[E.S_BRAKE_T] - t  # mirror time
        wrench[2] = (
            -state[E.S_BRAKE_G] * cfg[E.C_TAU0] * np.sin(2.0 * np.pi * (tm - b0) / (t1 - b0))
        )
        return
    _c, sp = anchored_cos_sin(state, E.S_EXC_CS, 2.0 * np.pi * (t - t0) / (t1 - t0))
    wrench[2] = state[E.S_GAIN] * cfg[E.C_TAU0] * sp


@njit
def _theta_unit(a: float) -> float:
    """Angle turned at fraction ``a`` of a profile, per unit peak rate and duration."""
    return 0.5 * (a - np.sin(2.0 * np.pi * a) / (2.0 * np.pi))


@njit
def probe_own(cfg: np.ndarray, state: np.ndarray, n_in: int, t: float) -> float:
    """This robot's estimate of the nominal peak speed^2 ``u^2`` of its weakest edge
    (m^2/s^2): ``u = omega_pk |z_ij|`` with ``omega_pk = n tau_0 T1 / (pi J)`` the peak
    rate of the nominal profile; 0 when the edge's signal is not above its noise.

    The current profile (gain ``g``, start ``t_0``, duration ``D = T1 - t_0``) has turned
    the load by ``theta = g u (D / T1) D theta_unit(a) / |z_ij|`` at ``t = t_0 + a D``, so
    the raw integral since ``t_0``, ``|int w_ij| ~ |z_ij| theta``, gives ``u`` once the
    integrated noise power ``4 sigma^2 dt (t - t_0)`` is subtracted. The integral is a
    matched filter for this slow signal, far more sensitive than the power of ``w_ij``.
    """
    t1 = cfg[E.C_T1]
    t0 = state[E.S_G1START]
    D = t1 - t0
    dt = cfg[L.C_DT]
    noise = 4.0 * cfg[E.C_SIG] ** 2 * dt * (t - t0)
    a = (t - t0) / D
    scale = state[E.S_GAIN] * (D / t1) * D * _theta_unit(a)
    turn = abs(state[E.S_PROBE_TURN])
    if turn >= PROBE_TURN_BIG and scale > 0.0:
        return _probe_by_speed(cfg, state, n_in, a, D, turn / scale)
    best = np.inf
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        d2 = state[b + E.E_IR] ** 2 + state[b + E.E_IR + 1] ** 2 - noise
        # below 4x the noise power the signal is not resolved: report it as none
        v2 = d2 / (scale * scale) if d2 > 3.0 * noise + 1e-30 else 0.0
        if v2 < best:
            best = v2
    return best


@njit
def _probe_by_speed(
    cfg: np.ndarray, state: np.ndarray, n_in: int, a: float, D: float, w_pk: float
) -> float:
    """:func:`probe_own` for a load that has turned too far for the edges' integrals (a
    large team spins its load through several turns by the probe time): their integral is
    the chord ``|z_ij(t) - z_ij(t_0)| = 2 |z_ij| sin(theta / 2)``, not the arc. The peak
    rate of the nominal profile ``w_pk`` (rad/s) comes from the turn; each edge's filtered
    speed ``|w_f| = omega(t) |z_ij| / sqrt(1 + (omega tau)^2)`` gives ``u = omega_pk
    |z_ij|``. The turn says that the load rotates, so an edge whose speed does not stand
    above its noise is read at the noise's level (a weak edge, for which the probe raises
    the excitation by as much as it needs, not a rotation not seen at all)."""
    t1 = cfg[E.C_T1]
    tau = cfg[E.C_FTAU]
    noise_f = wf_noise(cfg)
    # omega(t) / omega_pk of the current profile at its fraction a
    rate = state[E.S_GAIN] * (D / t1) * 0.5 * (1.0 - np.cos(2.0 * np.pi * a))
    lag = 1.0 + (w_pk * rate * tau) ** 2
    best = np.inf
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        f2 = state[b + E.E_WF] ** 2 + state[b + E.E_WF + 1] ** 2 - noise_f
        v2 = max(f2, noise_f) * lag / (rate * rate) if rate > 0.0 else 0.0
        if v2 < best:
            best = v2
    return best


@njit
def probe_turn(cfg: np.ndarray, state: np.ndarray, vx: float, vy: float, t: float) -> None:
    """While the probe measures: the angle the load has turned since the current profile's
    start (``S_PROBE_TURN``, rad), from the direction of this robot's own contact velocity
    ``(vx, vy)`` (m/s, world frame), low-passed like the edges' signals.

    In Step 1 no robot pushes (``F = 0``), so the load's centre of mass keeps its initial
    velocity, and from rest a contact point's velocity turns with the load. (With an initial
    velocity the count reads less than the turn until the rotation dominates; reading the
    edges' speeds where their integrals would do only trades one reading of ``u`` for the
    other, less sensitive one.) The angle is the sum of
    the turns between consecutive samples whose power is ``PROBE_TURN_SNR`` times the
    filtered noise's (the sum telescopes: its error is that of the first and last sample's
    direction, not a random walk); samples during a brake (before the profile's start) and
    weaker ones are skipped."""
    tau = cfg[E.C_FTAU]
    dt = cfg[L.C_DT]
    alpha = dt / (tau + dt)
    fx = state[E.S_PROBE_VF] + alpha * (vx - state[E.S_PROBE_VF])
    fy = state[E.S_PROBE_VF + 1] + alpha * (vy - state[E.S_PROBE_VF + 1])
    state[E.S_PROBE_VF] = fx
    state[E.S_PROBE_VF + 1] = fy
    if t < state[E.S_G1START]:
        return
    noise = 2.0 * cfg[E.C_SIG] ** 2 * alpha / (2.0 - alpha)
    if not fx * fx + fy * fy > PROBE_TURN_SNR * noise + 1e-30:
        return
    px = state[E.S_PROBE_VLAST]
    py = state[E.S_PROBE_VLAST + 1]
    if not np.isnan(px):
        state[E.S_PROBE_TURN] += np.arctan2(px * fy - py * fx, px * fx + py * fy)
    state[E.S_PROBE_VLAST] = fx
    state[E.S_PROBE_VLAST + 1] = fy


@njit
def _restart(state: np.ndarray, n_in: int, t0: float, g: float) -> None:
    state[E.S_G1START] = t0
    state[E.S_GAIN] = g
    state[E.S_PROBE_TURN] = 0.0  # the turn is counted from the new profile's start
    state[E.S_PROBE_VLAST] = np.nan
    state[E.S_PROBE_VLAST + 1] = np.nan
    for sl in range(n_in):
        b = E.S_EDGE + sl * E.EW
        state[b + E.E_IR] = 0.0
        state[b + E.E_IR + 1] = 0.0


@njit
def _step_up(state: np.ndarray, n_in: int, t: float, g: float, gmax: float) -> None:
    """The rotation was not resolved: restart now with ``PROBE_STEP`` times the gain and
    probe once more, or, after the last probe, with the largest gain."""
    if state[E.S_PROBE_ROUND] < PROBE_ROUNDS:
        _restart(state, n_in, t, min(g * PROBE_STEP, gmax))
        state[E.S_PROBE_DONE] = 0.0
    else:
        _restart(state, n_in, t, gmax)


@njit
def probe_decide(cfg: np.ndarray, state: np.ndarray, n_in: int, t: float) -> None:
    """Decide Step 1's excitation from the team's weakest edge (``S_PROBE``, min-flooded,
    so every robot decides the same): keep the current profile if the fit window will see
    at least ``PROBE_LO`` times the needed power at a peak edge speed within
    ``[PROBE_U_LO, PROBE_U_HI]``; if the signal was not resolved, restart now with
    ``PROBE_STEP`` times the gain and probe again (once); if it was, restart now (too weak
    or too slow) or after braking (too fast) with the gain that aims at ``PROBE_AIM``
    (``PROBE_AIM_STRONG`` when braking) times the needed power and at least ``PROBE_U_AIM``,
    within ``[1 / C_GMAX, C_GMAX]``.
    """
    gmax = cfg[E.C_GMAX]
    state[E.S_PROBE_ROUND] += 1.0
    state[E.S_PROBE_DONE] = 2.0
    if not gmax > 1.0:
        return
    t1 = cfg[E.C_T1]
    noise = wf_noise(cfg)
    need = E.STEP1_SNR_NEEDED * noise
    u2 = state[E.S_PROBE]
    if not np.isfinite(u2):
        return  # no edge seen at all (no neighbour): nothing to base a decision on
    g = state[E.S_GAIN]
    t0 = state[E.S_G1START]
    D = t1 - t0

    if noise <= 0.0:
        if u2 > 0.0:
            return  # noise-free: any resolved rotation is enough
        _step_up(state, n_in, t, g, gmax)
        return
    sp2 = u2 * (g * D / t1) ** 2  # the weakest edge's peak relative speed^2, m^2/s^2
    p = FIT_POWER * sp2
    if u2 <= 0.0:  # not resolved: step the gain up and look again
        _step_up(state, n_in, t, g, gmax)
        return
    if p < PROBE_LO * need or sp2 < PROBE_U_LO**2:
        # too weak for the noise, or too slow for the fit's arc: restart now, stronger
        aim = max(PROBE_AIM * need / FIT_POWER, PROBE_U_AIM**2)
        Df = t1 - t
        gn = np.sqrt(aim / u2) * t1 / Df
        _restart(state, n_in, t, min(max(gn, g), gmax))
        return
    if sp2 <= PROBE_U_HI**2:
        return
    # too fast: brake by the mirror image of the profile so far, then restart gently
    aim = max(PROBE_AIM_STRONG * need / FIT_POWER, PROBE_U_AIM**2)
    tb = t + (t - t0)
    Df = t1 - tb
    gn = np.sqrt(aim / u2) * t1 / Df
    state[E.S_BRAKE0] = t0
    state[E.S_BRAKE_T] = t
    state[E.S_BRAKE_G] = g
    _restart(state, n_in, tb, min(max(gn, 1.0 / gmax), g))


@njit
def probe_step(cfg: np.ndarray, state: np.ndarray, inbox: np.ndarray, n_in: int, t: float):
    """The probe's work in one Step 1 control step (clock-driven, so the team is in step)."""
    if state[E.S_PROBE_DONE] == 2.0:
        return
    t1 = cfg[E.C_T1]
    t0 = state[E.S_G1START]
    if state[E.S_PROBE_DONE] == 0.0 and t >= t0 + PROBE_AT * t1:
        state[E.S_PROBE] = probe_own(cfg, state, n_in, t)
        state[E.S_PROBE_DONE] = 1.0
    if state[E.S_PROBE_DONE] == 1.0:
        min_flood(state, E.S_PROBE, inbox, n_in, E.MSG_PROBE)  # the team's weakest edge
        if t >= t0 + PROBE_END * t1:
            probe_decide(cfg, state, n_in, t)
