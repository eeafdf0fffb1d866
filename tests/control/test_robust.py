"""Prop. IV.1 and Sec. IV-C: the input matrix G-hat (eq. 11), the bound on rho (eq. 13), the
reaching time (eq. 14), chattering of the discontinuous law, and ``coopmanip tune``.

Oracles: eq. (1) evaluated in numpy on the forces of the robots' own kernel (for G-hat),
the Lyapunov rate of the proof evaluated numerically (for the bound), and short closed-loop
runs of the engine (for the reaching time and the chattering).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from builders import run_preset, simulate_preset
from coopmanip.cli import main
from coopmanip.control import tuning as T
from coopmanip.control.partial import partial_force
from coopmanip.results import RunResult
from coopmanip.runner import tune_problem
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import simulate

finite = dict(allow_nan=False, allow_infinity=False)


def perp(a):
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


def random_geometry(rng, n):
    """True z_i (centred), z_C, world frame, m."""
    pts = rng.uniform(-3, 3, size=(n, 2))
    z_i = pts - pts.mean(axis=0)
    z_C = rng.uniform(-1.5, 1.5, size=2)
    return z_i, z_C


def xdot_eq1(m, J, z_i, z_C, forces):
    """Eq. (1) with p_Ci - p_C = z_i + z_C and no torques."""
    vdot = forces.sum(axis=0) / m
    wdot = np.sum(perp(z_i + z_C) * forces) / J
    return np.array([vdot[0], vdot[1], wdot])


def robot_forces(n, m_hat, J_hat, S_hat, z_i_hat, z_C_hat, u):
    """Each robot's eq. (9) force from the robots' own compiled kernel."""
    f = np.zeros((n, 2))
    w = np.zeros(3)
    for i in range(n):
        partial_force(
            float(n), m_hat[i], J_hat[i], S_hat[i], z_i_hat[i, 0], z_i_hat[i, 1],
            z_C_hat[i, 0], z_C_hat[i, 1], u, w,
        )  # fmt: skip
        f[i] = w[:2]
    return f


# ----------------------------------------------------------------------------------------
# G-hat, eq. (11)
# ----------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(2, 12),
    seed=st.integers(0, 2**32 - 1),
    m=st.floats(0.5, 500.0, **finite),
    J=st.floats(0.05, 500.0, **finite),
)
def test_g_hat_is_identity_for_exact_estimates(n, seed, m, J):
    rng = np.random.default_rng(seed)
    z_i, z_C = random_geometry(rng, n)
    if np.sum(z_i**2) < 1e-3:
        return
    S = float(np.sum(z_i**2))
    I3 = np.eye(3)
    # round-off grows with the ratio of m to J (the rows mix force / m and torque / J):
    # over 20,000 random cases the largest error was 0.95e-13 max(1, m/J, J/m)
    tol = 1e-12 * max(10.0, m / J, J / m)
    np.testing.assert_allclose(T.g_hat(m, J, z_i, z_C, m, J, S, z_i, z_C), I3, atol=tol)
    # per-robot arrays (every robot holding the exact values), and S_hat = None
    per = T.g_hat(m, J, z_i, z_C, np.full(n, m), np.full(n, J), None, z_i, np.tile(z_C, (n, 1)))
    np.testing.assert_allclose(per, I3, atol=tol)
    for printed in (False, True):
        G11 = T.g_hat_eq11(m, J, z_i, z_C, m, J, S, z_i, z_C, printed=printed)
        np.testing.assert_allclose(G11, I3, atol=tol)


@settings(max_examples=150, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 2**32 - 1))
def test_general_form_is_the_closed_loop_of_the_robots_kernel(n, seed):
    """x_dot = G u, with every robot holding different (wrong) estimates: eq. (1) evaluated
    on the forces computed by control/partial.py (the kernel robot_step calls)."""
    rng = np.random.default_rng(seed)
    z_i, z_C = random_geometry(rng, n)
    m, J = rng.uniform(1, 100), rng.uniform(1, 100)
    m_hat = m * rng.uniform(0.5, 1.5, n)
    J_hat = J * rng.uniform(0.5, 1.5, n)
    z_i_hat = z_i + rng.normal(scale=0.3, size=(n, 2))
    z_C_hat = z_C + rng.normal(scale=0.3, size=(n, 2))
    S_hat = np.sum(z_i**2) * rng.uniform(0.7, 1.3, n)
    G = T.g_hat(m, J, z_i, z_C, m_hat, J_hat, S_hat, z_i_hat, z_C_hat)
    for _ in range(3):
        u = rng.normal(size=3)
        f = robot_forces(n, m_hat, J_hat, S_hat, z_i_hat, z_C_hat, u)
        np.testing.assert_allclose(G @ u, xdot_eq1(m, J, z_i, z_C, f), rtol=1e-9, atol=1e-9)
    # the force matrices are the robots' forces
    A = T.force_matrices(n, m_hat[None], J_hat[None], S_hat[None], z_i_hat, z_C_hat[None])[0]
    u = rng.normal(size=3)
    np.testing.assert_allclose(A @ u, robot_forces(n, m_hat, J_hat, S_hat, z_i_hat, z_C_hat, u))


@settings(max_examples=150, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 2**32 - 1))
def test_closed_form_equals_general_form_for_common_estimates(n, seed):
    rng = np.random.default_rng(seed)
    z_i, z_C = random_geometry(rng, n)
    m, J = rng.uniform(1, 100), rng.uniform(1, 100)
    m_hat, J_hat = m * rng.uniform(0.5, 1.5), J * rng.uniform(0.5, 1.5)
    z_i_hat = z_i + rng.normal(scale=0.3, size=(n, 2))  # not centred: sum z_i_hat != 0
    z_C_hat = z_C + rng.normal(scale=0.3, size=2)
    S_hat = float(np.sum(z_i_hat**2)) * rng.uniform(0.8, 1.2)
    G = T.g_hat(m, J, z_i, z_C, m_hat, J_hat, S_hat, z_i_hat, z_C_hat)
    G11 = T.g_hat_eq11(m, J, z_i, z_C, m_hat, J_hat, S_hat, z_i_hat, z_C_hat)
    np.testing.assert_allclose(G11, G, rtol=1e-10, atol=1e-10)


def test_eq11_as_printed_has_three_errors():
    """The printed eq. (11) agrees with the true G-hat only for centred z_i_hat = z_i; with
    centred z_i_hat != z_i only g22 is wrong (by the factor sum z_i.z_i_hat / S_hat); with
    sum z_i_hat != 0 also G11 (not a multiple of I) and g21 (last term) are wrong."""
    rng = np.random.default_rng(3)
    n = 6
    z_i, z_C = random_geometry(rng, n)
    m, J = 50.0, 86.91
    mh, Jh, zch = 40.0, 95.0, z_C + np.array([0.2, -0.1])  # wrong m, J, z_C

    def both(zih, S=None):
        args = (m, J, z_i, z_C, mh, Jh, S, zih, zch)
        return T.g_hat(*args), T.g_hat_eq11(*args, printed=True), T.g_hat_eq11(*args)

    # (1) z_i_hat exact: the printed form is right (whatever m_hat, J_hat, z_C_hat)
    G, Gp, Gc = both(z_i)
    np.testing.assert_allclose(Gp, G, atol=1e-12)
    np.testing.assert_allclose(Gc, G, atol=1e-12)
    # (2) centred but wrong z_i_hat: only g22 differs, by sum z_i.z_i_hat / S_hat
    zih = z_i @ np.array([[np.cos(0.2), -np.sin(0.2)], [np.sin(0.2), np.cos(0.2)]]).T * 1.1
    G, Gp, Gc = both(zih)
    np.testing.assert_allclose(Gc, G, atol=1e-12)
    mask = np.ones((3, 3), bool)
    mask[2, 2] = False
    np.testing.assert_allclose(Gp[mask], G[mask], atol=1e-12)
    factor = np.sum(z_i * zih) / np.sum(zih**2)
    assert abs(factor - 1) > 0.05
    np.testing.assert_allclose(G[2, 2], Gp[2, 2] * factor, rtol=1e-12)
    # (3) sum z_i_hat != 0: G11 and g21 differ too
    zih = z_i + np.array([0.3, -0.2])
    G, Gp, Gc = both(zih)
    np.testing.assert_allclose(Gc, G, atol=1e-12)
    assert Gp[0, 1] == Gp[1, 0] == 0.0 and Gp[0, 0] == Gp[1, 1]  # printed: a multiple of I
    assert np.abs(G[:2, :2] - Gp[:2, :2]).max() > 1e-3
    assert abs(G[0, 1]) > 1e-4 and abs(G[0, 0] - G[1, 1]) > 1e-4  # true: an outer product
    assert np.abs(Gp[2, :2] - G[2, :2]).max() > 1e-3  # g21's last term
    np.testing.assert_allclose(Gp[:2, 2], G[:2, 2], atol=1e-12)  # g12 is printed right


def test_batch_matches_single_and_propagates_nan():
    rng = np.random.default_rng(5)
    n, K = 5, 7
    z_i, z_C = random_geometry(rng, n)
    m_hat = 50 * rng.uniform(0.8, 1.2, (K, n))
    J_hat = 80 * rng.uniform(0.8, 1.2, (K, n))
    S_hat = np.sum(z_i**2) * rng.uniform(0.8, 1.2, (K, n))
    z_i_hat = z_i + 0.1 * rng.normal(size=(K, n, 2))
    z_C_hat = z_C + 0.1 * rng.normal(size=(K, n, 2))
    G = T.g_hat_batch(50.0, 80.0, z_i, z_C, m_hat, J_hat, S_hat, z_i_hat, z_C_hat)
    for k in range(K):
        Gk = T.g_hat(50.0, 80.0, z_i, z_C, m_hat[k], J_hat[k], S_hat[k], z_i_hat[k], z_C_hat[k])
        np.testing.assert_allclose(G[k], Gk, rtol=1e-13, atol=1e-13)
    m_hat[2, 1] = np.nan
    S_hat[4] = 0.0
    G = T.g_hat_batch(50.0, 80.0, z_i, z_C, m_hat, J_hat, S_hat, z_i_hat, z_C_hat)
    assert np.isnan(G[2, :2, :2]).all() and np.isnan(G[4]).all() and np.isfinite(G[3]).all()


# ----------------------------------------------------------------------------------------
# the bound on rho, eq. (13)
# ----------------------------------------------------------------------------------------


def test_sufficient_bound_makes_V_decrease_and_the_printed_one_does_not():
    rng = np.random.default_rng(0)
    K = 20000
    G = np.eye(3) + 0.35 * rng.normal(size=(K, 3, 3))
    _, lam, _ = T.g_stats(G)
    G = G[lam > 0.02]
    K = G.shape[0]
    xd_bar, zeta_bar = 0.7, 0.3
    rho = T.rho_bound(G, xd_bar, zeta_bar) * (1 + 1e-9) + 1e-12

    def unit(v):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    e = rng.normal(size=(K, 3)) * rng.uniform(1e-6, 10, size=(K, 1))
    # random disturbances of at most the bounded norms ...
    xd = unit(rng.normal(size=(K, 3))) * rng.uniform(0, xd_bar, (K, 1))
    zd = unit(rng.normal(size=(K, 3))) * rng.uniform(0, zeta_bar, (K, 1))
    assert np.all(T.lyapunov_rate(G, e, xd, zd, rho) < 0)
    # ... and the worst ones for each e: xd along (I - G)^T e, zeta_dot along e; e along
    # the eigenvector of lambda_min(sym G)
    lam_vec = np.linalg.eigh(0.5 * (G + np.swapaxes(G, 1, 2)))[1][:, :, 0]
    for ee in (e, lam_vec):
        IG_T_e = np.einsum("kba,kb->ka", np.eye(3) - G, ee)
        xd_w = xd_bar * unit(IG_T_e)
        zd_w = zeta_bar * unit(ee)
        assert np.all(T.lyapunov_rate(G, ee, xd_w, zd_w, rho) < 0)

    # the printed eq. (13) is not sufficient: G = 2 I makes it negative ...
    G2 = 2 * np.eye(3)
    b = T.rho_bound_printed(G2, xd_bar, 0.0)
    assert b < 0
    e1 = np.array([1.0, 0.0, 0.0])
    assert T.lyapunov_rate(G2, e1, -xd_bar * e1, np.zeros(3), max(b, 0) + 1e-3) > 0
    # ... and a rotation-like G with |G| = 1 (G e is orthogonal to e) gives |zeta_dot|
    c, s = 0.0, 1.0
    Grot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    b = T.rho_bound_printed(Grot, xd_bar, zeta_bar)
    assert b == pytest.approx(zeta_bar)
    assert T.lyapunov_rate(Grot, e1, np.zeros(3), zeta_bar * e1, 10 * b) > 0
    assert math.isinf(T.rho_bound(Grot, xd_bar, zeta_bar))  # lambda_min(sym G) = 0


def test_rules_reaching_time_and_time_varying_gain():
    assert T.rho_constant(0.2, 1.0, 0.1, 0.05) == pytest.approx(0.2 + 0.2 + 0.1 + 0.05)
    assert T.rho_constant(0.2, 0.5, 0.1) == pytest.approx(0.4 + 0.2 + 0.2)
    # eq. (14): 0.45 / 0.5 = 0.9 s (docs/paper-notes.md, "Sec. IV-C and eq. (14)")
    assert T.reaching_time(0.45, 0.5) == pytest.approx(0.9)
    c0, c1 = T.rho_time_varying(1.0, 0.1, 0.05)
    assert (c0, c1) == pytest.approx((0.15, 2.0))
    # with lambda_min and |I - G|, rho(t) = c0 + c1 |xd_dot(t)| is above the bound at every t
    G = np.diag([0.4, 0.7, 1.3])
    _, lam, imn = T.g_stats(G)
    c0, c1 = T.rho_time_varying(1.3, 0.1, 0.0, g_min=float(lam), i_minus_g=float(imn))
    for x in np.linspace(0, 5, 11):
        assert c0 + c1 * x >= T.rho_bound(G, x, 0.1) - 1e-12


def test_monte_carlo_statistics():
    rng = np.random.default_rng(1)
    z_i, z_C = random_geometry(rng, 10)
    geo = T.Geometry(50.0, 86.91, z_i, z_C)
    exact = T.g_bar_monte_carlo(geo, T.Sigmas.zero(), samples=500)
    assert exact.samples == 1
    assert exact.g_bar == pytest.approx(1.0) and exact.g_min == pytest.approx(1.0)
    assert exact.i_minus_g < 1e-12
    st1 = T.g_bar_monte_carlo(geo, T.PAPER_SIGMAS, samples=1000, seed=4)
    st2 = T.g_bar_monte_carlo(geo, T.PAPER_SIGMAS, samples=1000, seed=4)
    assert st1.g_bar == st2.g_bar and st1.samples == 1000
    assert st1.g_bar > 1.0 > st1.g_min > 0.0 and st1.i_minus_g > 0.0
    assert np.max(st1.norms) == st1.g_bar and np.min(st1.lambda_min) == st1.g_min
    q = T.g_bar_monte_carlo(geo, T.PAPER_SIGMAS, samples=1000, seed=4, quantile=0.9)
    assert q.g_bar <= st1.g_bar and q.g_min >= st1.g_min and q.i_minus_g <= st1.i_minus_g
    np.testing.assert_allclose(st1.g_nominal, np.eye(3), atol=1e-12)  # sample 0 = nominal
    per = T.g_bar_monte_carlo(geo, T.Sigmas(common=False), samples=300, seed=4)
    assert per.samples == 300 and 0.0 < per.g_min < 1.0 < per.g_bar


def test_tune_with_the_estimator_scales_the_paper_sigmas():
    base = ["estimator.enabled=true", 'controller.type="robust"', "duration=200"]
    full = T.tune(
        tune_problem(load_scenario("paper-n4", [*base, "sensors.sigma=0.2"])), samples=400
    )
    half = T.tune(
        tune_problem(load_scenario("paper-n4", [*base, "sensors.sigma=0.1"])), samples=400
    )
    none = T.tune(tune_problem(load_scenario("paper-n4", [*base, "sensors.sigma=0"])), samples=400)
    assert full.samples == half.samples == 400 and none.samples == 1
    assert full.g_min < 1.0 < full.g_bar
    assert half.i_minus_g == pytest.approx(full.i_minus_g / 2, rel=0.1)
    assert none.i_minus_g < 1e-12 and none.zeta_bar == 0.0
    assert full.zeta_bar > half.zeta_bar > 0.0  # noise on the estimated twist
    assert full.window == (100.0, 200.0) or full.window[0] == pytest.approx(
        load_scenario("paper-n4", base).estimator.t4
    )


# ----------------------------------------------------------------------------------------
# closed loop
# ----------------------------------------------------------------------------------------

# the robust law on the knowledge of Sec. III (estimator off) isolates the law
ROBUST = ['controller.type="robust"', "estimator.enabled=false", "controller.xhat_tau=0"]
EXACT = [*ROBUST, "sensors.sigma=0", 'controller.smoothing="none"']


def _e_hat(a):
    """||x^d - x_hat|| per sample, worst robot."""
    xd = np.column_stack([a["v_C_ref"], a["omega_ref"]])
    return np.linalg.norm(xd[:, None, :] - a["x_hat"], axis=-1).max(axis=1)


def _e_true(a):
    xd = np.column_stack([a["v_C_ref"], a["omega_ref"]])
    return np.linalg.norm(xd - np.column_stack([a["v_C"], a["omega"]]), axis=1)


def test_exact_estimates_reach_e_hat_0_within_t_C():
    s = load_scenario("paper-n10", [*EXACT, "controller.rho=0.5", "duration=0.6", "log.every=1"])
    rep = T.tune(tune_problem(s))
    assert rep.ok and rep.rho_required < 1e-12  # G = I exactly: any rho > 0 is enough
    a, _ = simulate(build_spec(s))
    eh = _e_hat(a)
    dt, rho = s.dt, 0.5
    assert eh[0] == pytest.approx(rep.e0)
    thr = 1e-3
    k = int(np.argmax(eh < thr))
    t_reach = a["t"][k]
    assert t_reach <= rep.t_C_current + dt, (t_reach, rep.t_C_current)
    # with G = I the error norm falls at exactly rho: eq. (14) is attained
    assert abs(t_reach - (rep.e0 - thr) / rho) <= 2 * dt, (t_reach, rep.t_C_current)
    band = eh[a["t"] >= rep.t_C_current + dt]
    assert band.max() <= 2 * rho * dt, band.max()  # sampled sliding: |e_hat| ~ rho dt


def test_tune_flags_rho_below_the_bound_and_the_run_agrees():
    base = [*EXACT, "controller.knowledge.mass=35.0", "duration=10", "log.every=10"]
    low = load_scenario("paper-n10", [*base, "controller.rho=0.05"])
    rep = T.tune(tune_problem(low))
    # m_hat = 0.7 m: G = diag(0.7, 0.7, 1), |G| = 1 so the printed (13) asks for rho > 0
    assert rep.g_bar == pytest.approx(1.0) and rep.g_min == pytest.approx(0.7)
    assert rep.i_minus_g == pytest.approx(0.3) and rep.rho_bound_printed == pytest.approx(0.0)
    assert rep.rho_bound == pytest.approx(0.3 * rep.xd_bar / 0.7)
    assert not rep.ok
    assert "controller.rho = 0.05" in rep.message and "below the bound" in rep.message
    assert f"{rep.rho_bound:.4g}" in rep.message, rep.message
    assert rep.to_overrides() == [f"controller.rho={rep.rho!r}"] and rep.rho > rep.rho_bound
    high = load_scenario("paper-n10", [*base, "controller.rho=0.15"])
    rep_hi = T.tune(tune_problem(high))
    assert rep_hi.ok and "above the bound" in rep_hi.message
    # the closed loop: below the bound e_hat loses the sliding mode whenever
    # 0.3 |dv^d/dt| > 0.7 rho; above it e_hat stays in the sampled band (~ rho dt)
    a_lo, _ = simulate(build_spec(low))
    a_hi, _ = simulate(build_spec(high))
    after = a_hi["t"] >= rep_hi.t_C_guaranteed_current + 0.05
    assert rep_hi.t_C_guaranteed_current < 5.0 and after.sum() > 100
    late = a_lo["t"] >= 5.0
    e_lo, e_hi = _e_hat(a_lo)[late].max(), _e_hat(a_hi)[after].max()
    assert e_lo > 2e-3 and e_hi < 5e-4, (e_lo, e_hi)


def _tv_and_error(over, t_ss):
    a, _ = simulate_preset("paper-n10", over)
    ss = a["t"] >= t_ss
    f = a["forces"][ss]
    tv = float(np.sum(np.linalg.norm(np.diff(f, axis=0), axis=-1)))
    return tv, float(_e_true(a)[ss].max())


@pytest.mark.parametrize(
    "case, over, delta",
    [
        # knowledge mismatch (m_hat = 0.7 m), exact twist: a sliding mode at e_hat = 0
        ("mismatch", ["sensors.sigma=0", "controller.knowledge.mass=35.0", "duration=4",
                      "controller.xhat_tau=0"], 0.002),
        # noisy twist from the sensors (sigma = 0.2 m/s), 50 ms low-pass on x_hat
        ("noise", ['controller.twist_source="sensors"', "sensors.sigma=0.2", "duration=6",
                   "controller.xhat_tau=0.05"], 0.5),
    ],
)  # fmt: skip
def test_boundary_layer_removes_chattering(case, over, delta):
    common = ['controller.type="robust"', "estimator.enabled=false", "controller.rho=0.5",
              "log.every=1", "seed=1", *over]  # fmt: skip
    t_ss = 2.0 if case == "noise" else 1.0
    tv_none, e_none = _tv_and_error([*common, 'controller.smoothing="none"'], t_ss)
    tv_layer, e_layer = _tv_and_error(
        [*common, 'controller.smoothing="layer"', f"controller.delta={delta}"], t_ss
    )
    ratio = tv_none / tv_layer
    msg = (
        f"{case}: total variation of the forces on t >= {t_ss} s: none {tv_none:.4g} N, "
        f"layer (delta = {delta}) {tv_layer:.4g} N, ratio {ratio:.3g}; steady-state max |e|: "
        f"none {e_none:.3g}, layer {e_layer:.3g}"
    )
    print(msg)
    assert ratio >= 10.0, msg
    assert e_layer <= 1.25 * e_none, msg  # at a comparable (here: no larger) error bound


# ----------------------------------------------------------------------------------------
# G-hat(t) of an estimator run, logged and plotted
# ----------------------------------------------------------------------------------------

EST = [
    "estimator.enabled=true", 'controller.type="robust"', "sensors.sigma=0", "duration=18",
    "estimator.t1=3", "estimator.t2=7", "estimator.t3=11", "estimator.t4=15",
    "estimator.window=1", "log.every=50",
]  # fmt: skip


@pytest.fixture(scope="module")
def est_run():
    return run_preset("paper-n4", EST)


def test_a_run_left_without_g_hat_has_the_same_metrics_and_can_compute_it_later(est_run):
    # (what campaign trials without a run directory do: no metric reads G-hat)
    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario

    run = run_scenario(load_scenario("paper-n4", EST), None, plots=False, g_hat=False)
    assert run.G_hat is None and est_run.G_hat is not None
    mine = {k: v for k, v in run.metrics.items() if k != "provenance"}
    assert mine == {k: v for k, v in est_run.metrics.items() if k != "provenance"}
    np.testing.assert_array_equal(T.g_hat_from_run(run), est_run.G_hat)


def test_g_hat_of_an_estimator_run(est_run):
    run = est_run
    assert run.G_hat is not None and run.G_hat.shape == (run.K, 3, 3)
    np.testing.assert_array_equal(run.G_hat, T.g_hat_from_run(run))
    done = run.t >= 15.0
    before = np.all(np.isnan(run.m_hat), axis=1)
    assert before.any() and np.isnan(run.G_hat[before][:, :2, :2]).all()
    # noise-free estimation is (nearly) exact: G-hat = I
    np.testing.assert_allclose(run.G_hat[done], np.broadcast_to(np.eye(3), (done.sum(), 3, 3)),
                               atol=1e-5)  # fmt: skip
    # without the logged S_hat, sum |z_i_hat|^2 is used
    data = {k: v for k, v in run.arrays().items()}
    data["extras"] = {}
    G2 = T.g_hat_from_run(RunResult.from_dict(data))
    np.testing.assert_allclose(G2[done], run.G_hat[done], atol=1e-6)
    # and a run validates / saves with it (NaN allowed, no inf)
    run.validate()


def test_plot_g_hat(est_run, tmp_path):
    from coopmanip.viz.plots import plot_g_hat

    paths = plot_g_hat(est_run, tmp_path / "g_hat")
    assert [p.name for p in paths] == ["g_hat.png", "g_hat.pdf"]
    assert all(p.stat().st_size > 1000 for p in paths)
    plain = RunResult.from_dict({k: v for k, v in est_run.arrays().items() if k != "G_hat"})
    with pytest.raises(ValueError, match="G_hat"):
        plot_g_hat(plain, tmp_path / "x")


# ----------------------------------------------------------------------------------------
# coopmanip tune
# ----------------------------------------------------------------------------------------


def test_cli_tune_prints_and_writes(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    sets = ["--set", 'controller.type="robust"', "--set", "estimator.enabled=false",
            "--set", "controller.knowledge.mass=35.0", "--set", "sensors.sigma=0",
            "--set", "controller.rho=0.05", "--set", "duration=20"]  # fmt: skip
    code = main(["tune", "paper-n10", *sets, "--samples", "50", "--write", str(out)])
    text = capsys.readouterr().out
    assert code == 1, text  # the scenario's rho is below the bound
    for key in ("g_bar", "zeta_bar", "xd_bar", "rho recommended", "eq. (13)", "eq. 14", "t_C"):
        assert key in text, key
    assert "BELOW THE BOUND: controller.rho = 0.05 is below the bound 0.07251" in text
    assert out.is_file() and "wrote" in text
    assert main(["show", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "rho = 0.389" in shown and 'type = "robust"' in shown
    assert main(["tune", str(out)]) == 0  # the tuned scenario satisfies the bound
    assert "OK: controller.rho = 0.389 is above the bound" in capsys.readouterr().out
    assert main(["tune", str(out), "--time-varying", "--write", str(tmp_path / "tv.toml")]) == 0
    assert "controller.rho_xd=" in capsys.readouterr().out
    assert main(["show", str(tmp_path / "tv.toml")]) == 0


@pytest.mark.parametrize(
    "argv, what",
    [
        (["tune", "no-such-preset"], "neither a scenario file nor a preset"),
        (["tune", "paper-n10", "--samples", "0"], "samples"),
        (["tune", "paper-n10", "--set", "controller.rho=-1"], "controller.rho"),
        (["tune", "paper-n10", "--epsilon", "-1"], "epsilon"),
    ],
)
def test_cli_tune_errors(argv, what, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coopmanip: error:") and what in err and "\n" not in err
