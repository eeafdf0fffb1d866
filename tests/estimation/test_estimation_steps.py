"""Each step of the estimator (Sec. IV-A) alone, on synthetic noise-free data of a rigid
load whose answer is known in closed form: the step's kernels are fed the records a
robot would hold (its edge blocks, its ring buffer, its attitude), nothing else runs.

- Step 1 (edges.py): the load spins under the Step 1 torque profile, with the rate
  ``omega = A (1 - cos(2 pi t / T1))``; each edge sees ``w_ij = omega z_ij^perp``. The fit
  must return ``|z_ij|``, ``z_ij`` at frame B's instant and the attitude since then.
- Step 2 (inertia.py): from the agreed edges ``z_ij^B = z_i^B - z_j^B`` the centroid
  rounds give each robot its ``z_i^B`` (2.1); the load turns under the known team torque
  ``n tau_J cos(nu t)`` and the attitude read from one contact velocity gives ``1/J`` (2.3).
- Step 3 (com.py): ``J omega - Phi = J omega_0 + z_C^B . p`` (the integrated moment
  balance); the least-squares warm start returns ``z_C^B``, and the Lyapunov observer
  that follows it, driven alone from a wrong start, converges to it.
- Step 4 (mass.py): ``m v_C = m v_C(0) + P``; the team mean of the robots' sums gives
  ``1/m`` whatever the lever arms ``z_i``.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.estimation import layout as E
from coopmanip.estimation.com import common_force, ls3_add, ls3_solve
from coopmanip.estimation.edges import FIT_END, FIT_MID, step1_agree, step1_update
from coopmanip.estimation.inertia import (
    NR5,
    attitude_sample,
    centroid_step,
    reg5_solve,
    whole_periods,
)
from coopmanip.estimation.mass import mass_sample, reg_mass_slope, reg_mass_speed
from coopmanip.estimation.probe import PROBE_TURN_BIG, probe_own, probe_turn
from coopmanip.estimation.robot import _write_message, init_state
from coopmanip.robot import layout as L


def _perp(v):
    return np.array([-v[1], v[0]])


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _records(n: int = 4, sig: float = 0.0, dt: float = 0.01):
    cfg = np.zeros(L.NCFG)
    cfg[L.C_N] = n
    cfg[L.C_DT] = dt
    cfg[E.C_SIG] = sig
    state = np.zeros(L.NSTATE)
    init_state(state)
    return cfg, state


def _own_slot(state, k: int, v, p=(0.0, 0.0), phi: float = 0.0) -> None:
    """Write step ``k``'s ring-buffer slot: own velocity (m/s) and regressors."""
    b = E.S_OWN + (k % E.NOWN) * E.OWN_W
    state[b + E.OWN_VX : b + E.OWN_VX + 2] = v
    state[b + E.OWN_P : b + E.OWN_P + 2] = p
    state[b + E.OWN_PHI] = phi


# ---------------------------------------------------------------------------- Step 1
@pytest.mark.parametrize("tau", [0.0, 0.05])
def test_step1_fits_edge_lengths_frame_b_and_attitude(tau):
    """Edge vectors (m) of a spinning load: length exact (O(dt^2)) without the filter and
    corrected to second order in its lag with it; z_ij^B = z_ij(t_m) in world axes;
    psi_hat(t_b) = theta(t_b) - theta(t_m); the rate, from the filtered pairs, is the one
    of t_b - tau."""
    t1, dt, amp = 10.0, 0.005, 0.6  # omega peaks at 2 * amp rad/s
    cfg, state = _records(dt=dt)
    cfg[E.C_T1] = t1
    cfg[E.C_FTAU] = tau
    state[E.S_PROBE_DONE] = 2.0  # the profile is final (the probe kept it)
    edges_body = np.array([[1.2, -0.4], [-0.3, 0.9], [0.05, -2.0]])  # z_ij in the body frame
    n_in = len(edges_body)

    def theta(t):
        return amp * (t - t1 / (2 * np.pi) * np.sin(2 * np.pi * t / t1))

    def omega(t):
        return amp * (1.0 - np.cos(2 * np.pi * t / t1))

    t_m = None
    for k in range(int(round(FIT_END * t1 / dt)) + 1):
        ts = k * dt
        for sl, zb in enumerate(edges_body):  # what common.pair_edges writes
            b = E.S_EDGE + sl * E.EW
            state[b + E.E_WLAST : b + E.E_WLAST + 2] = state[b + E.E_W : b + E.E_W + 2]
            state[b + E.E_TLAST] = state[b + E.E_STAMP]
            state[b + E.E_W : b + E.E_W + 2] = omega(ts) * _perp(_rot(theta(ts)) @ zb)
            state[b + E.E_STAMP] = k
            state[b + E.E_FRESH] = 1.0
        step1_update(cfg, state, n_in, ts, dt)
        if t_m is None and ts >= FIT_MID * t1:
            t_m = ts
    assert state[E.S_PSI_OK] == 1.0
    # trapezoid integral: O((omega dt)^2); the lag correction: second order in omega tau
    tol = 1e-5 if tau == 0.0 else 2e-3
    for sl, zb in enumerate(edges_body):
        b = E.S_EDGE + sl * E.EW
        d = np.hypot(*zb)
        assert state[b + E.E_D] == pytest.approx(d, rel=tol)
        np.testing.assert_allclose(
            state[b + E.E_ZB : b + E.E_ZB + 2], _rot(theta(t_m)) @ zb, atol=tol * d * 3
        )
    t_b = state[E.S_TPSI]
    assert t_b == pytest.approx(FIT_END * t1)
    assert state[E.S_PSI] == pytest.approx(theta(t_b) - theta(t_m), abs=3 * tol)
    assert state[E.S_WPAIR] == pytest.approx(omega(t_b - tau), rel=3 * tol)  # filter lag
    assert state[E.S_INFO + 1] == E.STEP1_REL_NEEDED


def _profile(amp: float, t1: float):
    """The Step 1 profile's rotation angle theta(t) and rate omega(t) (rad, rad/s), peak
    rate 2 amp."""

    def theta(t):
        return amp * (t - t1 / (2 * np.pi) * np.sin(2 * np.pi * t / t1))

    def omega(t):
        return amp * (1.0 - np.cos(2 * np.pi * t / t1))

    return theta, omega


@pytest.mark.parametrize("sig", [0.0, 0.2])
def test_probe_turn_is_the_angle_the_load_turned_through_several_turns(sig):
    """The probe's turn: the angle the own contact velocity turned since the profile's
    start, unwrapped through 9 rad; exact without noise, within the filter's lag and the
    noise of two directions with it. A restart counts afresh, and a brake is skipped."""
    t1, dt, amp = 40.0, 0.002, 2.5
    cfg, state = _records(sig=sig, dt=dt)
    cfg[E.C_T1] = t1
    cfg[E.C_FTAU] = 0.25 if sig else 0.0
    theta, omega = _profile(amp, t1)
    r = np.array([1.3, -0.6])  # contact point from the CoM, body frame (m)
    rng = np.random.default_rng(3)
    t_end = 10.0  # theta = 9.1 rad
    first = None
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        v = omega(t) * _perp(_rot(theta(t)) @ r) + sig * rng.standard_normal(2)
        probe_turn(cfg, state, v[0], v[1], t)
        if first is None and not np.isnan(state[E.S_PROBE_VLAST]):
            first = t
    assert theta(t_end) > 9.0
    if sig == 0.0:
        assert state[E.S_PROBE_TURN] == pytest.approx(theta(t_end) - theta(first), abs=1e-9)
    else:  # lag atan(omega tau) at the end (0.6 rad) less that at the first sample counted
        lag = np.arctan(omega(t_end) * 0.25) - np.arctan(omega(first) * 0.25)
        want = theta(t_end) - theta(first) - lag
        assert abs(state[E.S_PROBE_TURN] - want) < 0.15, (state[E.S_PROBE_TURN], want)
    # before the current profile's start (a brake) nothing is counted
    state[E.S_G1START] = t_end + 5.0
    turn = state[E.S_PROBE_TURN]
    probe_turn(cfg, state, 0.0, 3.0, t_end + 1.0)
    assert state[E.S_PROBE_TURN] == turn


@pytest.mark.parametrize("sig", [0.0, 0.2])
def test_probe_reads_edge_speeds_once_the_load_turned_too_far_for_its_integrals(sig):
    """At the probe time a load that has turned 5 rad leaves each edge's integral at the
    chord, 2 |z| sin(theta / 2), not the arc |z| theta: read as before it says about 17x
    too little power. With the turn, the probe reads the edge's filtered speed, with the
    filter's lag taken out: u^2 = (omega_pk |z_ij|)^2 of the nominal profile."""
    t1, dt = 40.0, 0.001
    tau = 0.25 if sig else 0.0
    cfg, state = _records(sig=sig, dt=dt)
    cfg[E.C_T1] = t1
    cfg[E.C_FTAU] = tau
    t = 0.175 * t1  # the probe time
    amp = 5.0 / _profile(1.0, t1)[0](t)  # theta(t) = 5 rad
    theta, omega = _profile(amp, t1)
    w_pk = 2 * amp
    zb = np.array([0.03, 0.025])  # a short edge of a large team, body frame (m)
    z0, zt = zb, _rot(theta(t)) @ zb
    b = E.S_EDGE
    state[b + E.E_IR : b + E.E_IR + 2] = zt - z0  # the integral of w since the start
    w = omega(t) * _perp(zt)
    alpha = dt / (tau + dt)
    noise_f = 4.0 * sig**2 * alpha / (2.0 - alpha)
    # the filtered pair of a vector turning at omega: |w| / sqrt(1 + (omega tau)^2), and the
    # filtered noise's power on top
    wf = w / np.sqrt(1.0 + (omega(t) * tau) ** 2)
    state[b + E.E_WF : b + E.E_WF + 2] = wf * np.sqrt(1.0 + noise_f / (wf @ wf))
    u2 = (w_pk * np.hypot(*zb)) ** 2
    state[E.S_PROBE_TURN] = 0.0  # (no turn counted: the edges' integrals are read)
    chord = probe_own(cfg, state, 1, t)
    state[E.S_PROBE_TURN] = theta(t)
    speed = probe_own(cfg, state, 1, t)
    assert theta(t) > PROBE_TURN_BIG
    assert speed == pytest.approx(u2, rel=1e-9)
    if sig == 0.0:
        assert chord == pytest.approx(u2 * (np.sin(2.5) / 2.5) ** 2, rel=1e-9)
    assert chord < u2 / 15  # 0 with the noise: not resolved at all


def test_a_large_team_probe_does_not_mistake_a_fast_spin_for_a_weak_one():
    """300 robots on paper-n10's ring spin the load 5.8 rad by the probe time: read from
    the edges' integrals, the weakest edge was not even resolved and the gain was raised
    tenfold, twice (the load then spun at 566 rad/s and Step 1 failed). Read from their
    speeds, the weakest edge is weak for the noise, and the gain rises by what it needs."""
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.engine import EngineRun, run_in_chunks

    spec = build_spec(
        load_scenario(
            "paper-n10", ["team.n=300", 'graph.kind="ring"', "duration=8.1", "log.every=100"]
        )
    )
    run = EngineRun(spec)
    try:
        run_in_chunks(run, spec.n_steps + 1, run.advance, None, 0.1)
    finally:
        run.close_draws()
    gain = run.state[:, E.S_GAIN]
    assert np.all(gain == gain[0]) and np.all(run.state[:, E.S_G1START] == 8.0)
    assert 1.5 < gain[0] < 5.0, gain[0]  # restarted stronger at the decision (t = 8 s)


def test_step1_predicts_the_direction_error_of_short_edges():
    """The fit's intercept fixes an edge's direction to sigma window / sqrt(6 N) metres
    across it, whatever its length. 100 robots on paper-n10's ring have 12 cm edges: their
    lengths are known to 1-2 %, their directions to about 10 %; the edge vector's predicted
    error (``S_INFO``) says so, and Step 1 fails instead of handing Step 2 a geometry
    whose errors add up around the ring (J came out 13 % off)."""
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.engine import EngineRun, run_in_chunks

    over = ["team.n=100", 'graph.kind="ring"', "duration=40.05", "log.every=5"]
    spec = build_spec(load_scenario("paper-n10", over))
    run = EngineRun(spec)
    try:
        run_in_chunks(run, spec.n_steps + 1, run.advance, None, 0.1)
    finally:
        run.close_draws()
    a = run.arrays()
    st, cb = run.state, run.contacts_body
    across, predicted = [], []
    for i in range(100):
        for sl in range(int(run.n_in[i])):
            b = E.S_EDGE + sl * E.EW
            j = int(st[i, b + E.E_ID])
            th = np.interp(st[i, b + E.E_TM], a["t"], a["theta"])  # frame B's attitude
            z = _rot(th) @ (cb[i] - cb[j])
            got = st[i, b + E.E_ZB : b + E.E_ZB + 2]
            across.append((z[0] * got[1] - z[1] * got[0]) / np.hypot(*z))  # m
            window = 0.5 * (40.0 - st[i, E.S_G1START])
            predicted.append(0.2 * window / np.sqrt(6.0 * st[i, b + E.E_N]))
    ratio = np.sqrt(np.mean(np.square(across))) / np.sqrt(np.mean(np.square(predicted)))
    assert 0.75 < ratio < 1.33, ratio  # measured 0.97 on rings of 10, 100 and 300
    assert np.all(st[:, E.S_STEP1_LEN] < 0.03)  # the lengths alone would pass
    assert np.max(st[:, E.S_INFO]) > E.STEP1_REL_NEEDED
    assert np.any(st[:, E.S_DIAG].astype(int) & E.DIAG_NO_ROTATION)


def test_step1_without_rotation_fits_nothing():
    """No rotation, no edge: the fit leaves every length undefined (0) at t_b."""
    cfg, state = _records(sig=0.01)
    cfg[E.C_T1] = 1.0
    b = E.S_EDGE
    for k in range(int(FIT_END / 0.01) + 2):
        state[b + E.E_TLAST] = state[b + E.E_STAMP]
        state[b + E.E_STAMP] = k
        state[b + E.E_FRESH] = 1.0
        with np.errstate(invalid="ignore"):  # 0/0 in plain Python (NUMBA_DISABLE_JIT)
            step1_update(cfg, state, 1, k * 0.01, 0.01)
    assert state[E.S_PSI_OK] == 1.0 and state[b + E.E_D] == 0.0
    assert state[E.S_INFO] == np.inf  # no signal: the predicted error is unbounded


def _edge_records(me: int, edges: dict[int, tuple[float, float]]):
    """A robot ``me`` whose inbox slots hold the neighbours ``edges`` (id -> own z_ij^B)."""
    cfg, state = _records(n=6)
    cfg[0], cfg[E.C_DEG] = me, len(edges)  # C_INDEX
    for sl, (j, zb) in enumerate(edges.items()):
        b = E.S_EDGE + sl * E.EW
        state[b + E.E_ID] = j
        state[b + E.E_ZB : b + E.E_ZB + 2] = zb
    return cfg, state


def test_step1_messages_carry_the_own_edges_from_the_end_of_the_fit_to_step2():
    """The (id, z_ij^B) entries go out from the end of Step 1's fit to the end of the
    centroid stage, one per own edge (the live length counts them), none otherwise."""
    cfg, state = _edge_records(2, {1: (0.5, -0.25), 4: (-1.0, 2.0)})
    msg = np.full(E.MSG_WIDTH_EST, -7.0)
    cases = [(E.STAGE_EDGES, 0.0, 0), (E.STAGE_EDGES, 1.0, 2), (E.STAGE_CENTROID, 1.0, 2)]
    cases += [(E.STAGE_S_AVG, 1.0, 0), (E.STAGE_TRACK, 1.0, 0)]
    for stage, psi_ok, entries in cases:
        state[E.S_PSI_OK] = psi_ok
        msg[:] = -7.0
        _write_message(cfg, state, 2, 10, stage, msg)
        assert msg[L.MSG_LEN] == E.MSG_EDGES + 3 * entries
        got = msg[E.MSG_EDGES : E.MSG_EDGES + 3 * entries].reshape(-1, 3)
        want = np.array([[1, 0.5, -0.25], [4, -1.0, 2.0]])[:entries]
        np.testing.assert_array_equal(got, want)
        assert np.all(msg[E.MSG_EDGES + 3 * entries :] == -7.0)  # beyond: not written


def test_step1_agree_adopts_the_lower_end_from_the_live_entries_only():
    """Robot 3 adopts ``z_3j = -z_j3`` from its lower-indexed neighbour 1 when 1's message
    lists the edge within its live length; an entry beyond the live length (left from an
    older message) is not read, nor is the higher neighbour 5's."""
    for live, adopted in ((2, True), (1, False)):
        cfg, state = _edge_records(3, {1: (9.0, 9.0), 5: (8.0, 8.0)})
        inbox = np.zeros((E.DMAX, E.MSG_WIDTH_EST))
        inbox[0, E.MSG_EDGES : E.MSG_EDGES + 6] = (0, 0.1, 0.2, 3, 0.7, -0.4)  # from 1
        inbox[0, L.MSG_LEN] = E.MSG_EDGES + 3 * live
        inbox[1, E.MSG_EDGES : E.MSG_EDGES + 3] = (3, 1.0, 1.0)  # from 5 (higher)
        inbox[1, L.MSG_LEN] = E.MSG_EDGES + 3
        step1_agree(cfg, state, inbox, 2)
        z1 = state[E.S_EDGE + E.E_ZB : E.S_EDGE + E.E_ZB + 2]
        np.testing.assert_array_equal(z1, (-0.7, 0.4) if adopted else (9.0, 9.0))
        z5 = state[E.S_EDGE + E.EW + E.E_ZB : E.S_EDGE + E.EW + E.E_ZB + 2]
        np.testing.assert_array_equal(z5, (8.0, 8.0))


# ---------------------------------------------------------------------------- Step 2
def test_step2_centroid_rounds_give_each_robot_its_contact_point():
    """Jacobi rounds x_i += sum_j w_ij (x_j - x_i + z_ij^B) (Metropolis weights, one round
    of latency) on a ring: x_i -> z_i^B (contacts about their centroid); the team sum of
    x stays 0 at every round."""
    rng = np.random.default_rng(7)
    n = 5
    z = rng.normal(size=(n, 2))
    z -= z.mean(axis=0)  # frame B about the centroid G: sum z_i = 0
    nbrs = [((i - 1) % n, (i + 1) % n) for i in range(n)]
    recs = []
    for i in range(n):
        cfg, state = _records(n=n)
        cfg[E.C_DEG], cfg[E.C_LAT] = 2, 1
        state[E.S_CX_K0] = 0.0
        for sl, j in enumerate(nbrs[i]):
            state[E.S_EDGE + sl * E.EW + E.E_ZB : E.S_EDGE + sl * E.EW + E.E_ZB + 2] = z[i] - z[j]
        recs.append((cfg, state))
    sent = np.zeros((n, 2))  # x_i as sent in the previous round
    for k in range(1, 120):
        for i, (cfg, state) in enumerate(recs):
            inbox = np.zeros((E.DMAX, E.MSG_WIDTH_EST))
            for sl, j in enumerate(nbrs[i]):
                inbox[sl, [L.MSG_VALID, E.MSG_STAMP, E.MSG_DEG]] = (1.0, k - 1, 2.0)
                inbox[sl, E.MSG_CX : E.MSG_CX + 2] = sent[j]
            b = E.S_OWN + ((k - 1) % E.NOWN) * E.OWN_W + E.OWN_CX  # own value of round k-1
            state[b : b + 2] = sent[i]
            centroid_step(cfg, state, inbox, len(nbrs[i]), k)
        sent = np.array([state[E.S_CX : E.S_CX + 2] for _, state in recs])
        np.testing.assert_allclose(sent.sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(sent, z, atol=1e-10)


def test_step2_inertia_from_the_attitude_under_a_known_torque():
    """psi(t) = psi_0 + omega_0 t + Phi2(t) / J under the team torque n tau_J cos(nu t),
    with Phi2 its double integral; the attitude read from the robot's own contact
    velocity (with v_C and the lever arm unknown to the fit) gives 1/J, omega_0, v_C."""
    n, tau_j, nu, big_j, w0, psi0 = 4, 0.8, 1.3, 6.5, 0.6, 0.2
    v_c = np.array([0.03, -0.02])  # m/s, constant: no net force in Step 2.3
    z_ib, z_cb = np.array([1.1, 0.4]), np.array([0.15, -0.1])  # frame B, m
    cfg, state = _records(n=n)
    state[E.S_ZIB : E.S_ZIB + 2] = z_ib
    b = E.S_EDGE  # one edge, for the noise-free rate (common.omega_from_edges)
    z_edge = np.array([0.7, -0.5])
    state[b + E.E_ZB : b + E.E_ZB + 2] = z_edge
    state[b + E.E_FRESH] = 1.0
    t_m = 3.0
    for k, ts in enumerate(np.arange(0.0, 12.0, 0.02)):
        phi2 = n * tau_j * (1.0 - np.cos(nu * ts)) / nu**2
        psi = psi0 + w0 * ts + phi2 / big_j
        w = w0 + n * tau_j * np.sin(nu * ts) / (nu * big_j)
        state[E.S_PSI], state[E.S_TPSI], state[E.S_WPAIR] = psi, ts, w
        state[b + E.E_W : b + E.E_W + 2] = w * _perp(_rot(psi) @ z_edge)
        v = v_c + w * _perp(_rot(psi) @ (z_ib + z_cb))  # own contact velocity
        _own_slot(state, k, v, p=(phi2, 0.0))
        attitude_sample(cfg, state, 1, k, ts, t_m)
    assert reg5_solve(state, E.S_REG5, E.S_REG)
    coef = state[E.S_REG5 + 15 : E.S_REG5 + 15 + NR5]
    assert coef[2] == pytest.approx(1.0 / big_j, rel=1e-9)
    assert coef[1] == pytest.approx(w0, rel=1e-9)
    np.testing.assert_allclose(coef[3:5], v_c, atol=1e-10)
    assert state[E.S_REG + 2] > 0.0  # the (Phi2, Phi2) entry of the inverse: a variance


def test_whole_periods_returns_the_twist_to_its_start():
    """The excitation frequency is rounded to whole periods of the window (>= 1)."""
    w = whole_periods(1.3, 20.0)
    assert (w * 20.0 / (2 * np.pi)) == pytest.approx(round(1.3 * 20.0 / (2 * np.pi)))
    assert whole_periods(0.01, 20.0) == pytest.approx(2 * np.pi / 20.0)


# ---------------------------------------------------------------------------- Step 3
def test_step3_least_squares_recovers_the_centre_of_mass():
    """The integrated moment balance J omega - Phi = J omega_0 + z_C^B . p (frame B, p the
    rotated impulse -sum R^T F^perp dt) is linear in z_C^B: the warm start is exact."""
    rng = np.random.default_rng(3)
    z_c, big_j, w0 = np.array([0.21, -0.13]), 4.0, 0.4
    state = np.zeros(L.NSTATE)
    t = np.linspace(0.0, 20.0, 400)
    p = np.column_stack([np.sin(0.7 * t) * t, 1.0 - np.cos(0.3 * t)])  # any rich p(t)
    phi = rng.normal(size=t.size)  # any angular impulse
    omega = (big_j * w0 + phi + p @ z_c) / big_j
    for k in range(t.size):
        ls3_add(state, E.S_REG, p[k, 0], p[k, 1], big_j * omega[k] - phi[k])
    out = np.zeros(2)
    assert ls3_solve(state, E.S_REG, out)
    np.testing.assert_allclose(out, z_c, atol=1e-10)
    # p along one direction only: z_C is not observable, the solve says so
    state[:] = 0.0
    for k in range(t.size):
        ls3_add(state, E.S_REG, p[k, 0], 2.0 * p[k, 0], big_j * omega[k] - phi[k])
    assert not ls3_solve(state, E.S_REG, out)


def test_step3_common_force_turns_whole_periods_in_its_window():
    """f_bar(t) has the amplitude gain |f_bar| and whole turns in [t0, t1): its impulse
    over the window is zero, so the load ends Step 3 with the velocity it began with."""
    cfg, state = _records()
    cfg[E.C_FBAR], cfg[E.C_NUF] = 2.5, 0.9
    t0, t1, dt, gain = 40.0, 67.0, 0.01, 1.5
    impulse = np.zeros(2)
    for t in np.arange(t0, t1, dt):
        wrench = np.zeros(3)
        fx, fy = common_force(cfg, state, t, t0, t1, wrench, gain)
        assert (wrench[0], wrench[1]) == (fx, fy) and wrench[2] == 0.0
        assert np.hypot(fx, fy) == pytest.approx(gain * 2.5)
        impulse += np.array([fx, fy]) * dt
    np.testing.assert_allclose(impulse, 0.0, atol=10 * gain * 2.5 * dt)


# ---------------------------------------------------------------------------- Step 4
def test_step4_team_mean_of_the_sums_gives_the_mass():
    """m v_C(t) = m v_C(0) + P(t); each robot's u_i = v~_i - omega (R z_C^B)^perp summed
    over the same samples and averaged over the team gives slope 1/m: the lever arms z_i
    (mean 0) drop out, the explained RMS speed is |1/m| sqrt(var P)."""
    m, w, psi0 = 12.0, 0.25, 0.4
    z_cb = np.array([0.2, -0.1])
    z_i = np.array([[1.0, 0.5], [-1.2, 0.3], [0.4, -0.9], [-0.2, 0.1]])
    z_i -= z_i.mean(axis=0)  # about the contacts' centroid G
    v0 = np.array([0.05, 0.02])
    t = np.arange(0.0, 8.0, 0.05)
    p_imp = np.column_stack([3.0 * np.sin(0.9 * t), 2.0 * (1.0 - np.cos(0.6 * t))])  # N s
    sums = []
    for zi in z_i:
        cfg, state = _records(n=len(z_i))
        state[E.S_ZCB : E.S_ZCB + 2] = z_cb
        for q, tq in enumerate(t):
            psi = psi0 + w * tq
            v_c = v0 + p_imp[q] / m
            v = v_c + w * _perp(_rot(psi) @ (z_cb + zi))  # contact i: p_C + z_C + z_i
            _own_slot(state, q, v, p=p_imp[q])
            state[E.S_PSI], state[E.S_TPSI], state[E.S_WPAIR] = psi, tq, w
            mass_sample(state, q, tq)
        sums.append(state[E.S_REG : E.S_REG + 9].copy())
    team = np.zeros(L.NSTATE)
    team[E.S_REG : E.S_REG + 9] = np.mean(sums, axis=0)  # what the consensus agrees on
    slope = reg_mass_slope(team, E.S_REG)
    assert 1.0 / slope == pytest.approx(m, rel=1e-9)
    spread = np.sqrt(p_imp.var(axis=0).sum())
    assert reg_mass_speed(team, E.S_REG, slope) == pytest.approx(spread / m, rel=1e-9)
    # one robot alone carries its lever arm: its own slope is not 1/m
    own = np.zeros(L.NSTATE)
    own[E.S_REG : E.S_REG + 9] = sums[0]
    assert abs(1.0 / reg_mass_slope(own, E.S_REG) - m) > 1e-3 * m
    # an impulse that never varies explains nothing
    flat = np.zeros(L.NSTATE)
    for _ in range(5):
        flat[E.S_REG : E.S_REG + 9] += [1, 2.0, 1.0, 0.1, 0.2, 4.0, 1.0, 0.2, 0.2]
    assert np.isnan(reg_mass_slope(flat, E.S_REG))


# ---------------------------------------------------------------------------- Step 3 observer
def _observe_step3(z_c, z_start, force: float, w_off: float = 0.05, n_steps: int = 4000):
    """Drive the Step 3 observer's per-pair update alone (past its warm start) on the
    integrated moment balance of a load with centre of mass ``z_c`` (frame B, m):
    ``J omega = J omega_0 + Phi + z_C^B . p``, with the angular impulse ``Phi`` of the
    torque excitation and ``p`` the impulse of a common force of magnitude ``force`` (N)
    turning in B at ``lam`` (``p_dot = -R(psi)^T F^perp``); ``omega_o`` starts ``w_off``
    (rad/s) below ``omega``, the pairs are 0.01 s apart. Returns the estimates ``z_hat``
    (n_steps + 1, 2) and the Lyapunov function ``V = J e^2 / 2 + |z_C - z_hat|^2 / (2 c)``,
    ``e = omega - omega_o``, after every update."""
    from coopmanip.estimation.com import step3_pair  # the observer's per-pair update

    big_j, w0, k1, c_obs, lam, dt = 4.0, 0.3, 2.0, 1.0, 0.45, 0.01
    cfg, state = _records(dt=dt)
    cfg[E.C_K1], cfg[E.C_COBS] = k1, c_obs
    t = dt * np.arange(n_steps + 1)
    phi = 0.6 * np.sin(0.8 * t) / 0.8  # k_z S int cos(nu t) dt
    p = force * np.column_stack([(1.0 - np.cos(lam * t)) / lam, -np.sin(lam * t) / lam])
    omega = w0 + (phi + p @ z_c) / big_j
    state[L.S_J_HAT] = big_j
    r = E.S_REG  # the observer's memory: the previous pair's Phi, p and time
    state[r + 9], state[r + 10], state[r + 11], state[r + 12] = phi[0], *p[0], t[0]
    state[E.S_WOBS] = omega[0] - w_off  # not NaN: past the warm start
    state[E.S_ZCB : E.S_ZCB + 2] = z_start
    z_hat, lyap = [np.array(z_start, float)], []
    for k in range(1, n_steps + 1):
        _own_slot(state, k, (0.0, 0.0), p=p[k], phi=phi[k])
        state[E.S_WPAIR] = omega[k]
        step3_pair(cfg, state, k, t[k])
        z_hat.append(state[E.S_ZCB : E.S_ZCB + 2].copy())
        e_z = z_c - z_hat[-1]
        lyap.append(big_j * (omega[k] - state[E.S_WOBS]) ** 2 / 2 + e_z @ e_z / (2 * c_obs))
    return np.array(z_hat), np.array(lyap)


def test_step3_observer_converges_to_the_centre_of_mass():
    """The observer J domega_o/dt = T + z_hat . p_dot + J k_1 e, dz_hat/dt = c e p_dot
    (docs/paper-notes.md, "Step 3") alone, from a wrong z_hat: V never grows (its
    derivative is -k_1 J e^2), a turning net force makes p_dot persistently exciting and
    z_hat -> z_C^B; the true z_C^B is its fixed point; without a net force z_C is not
    observable and z_hat stays where it started."""
    z_c = np.array([0.21, -0.13])
    z_start = np.array([-0.3, 0.25])  # 0.6 m off
    z_hat, lyap = _observe_step3(z_c, z_start, force=2.0)
    assert np.all(np.diff(lyap) <= 1e-12 * lyap[:-1])
    assert lyap[-1] < 1e-6 * lyap[0]
    err = np.linalg.norm(z_hat - z_c, axis=1)
    assert err[-1] < 1e-5 * err[0]
    assert err[len(err) // 2] > err[-1]  # still converging halfway: not a one-step jump
    at_truth, _ = _observe_step3(z_c, z_c, force=2.0, w_off=0.0, n_steps=500)
    np.testing.assert_allclose(at_truth, np.broadcast_to(z_c, at_truth.shape), atol=1e-12)
    no_force, _ = _observe_step3(z_c, z_start, force=0.0, n_steps=500)
    np.testing.assert_array_equal(no_force[-1], z_start)
