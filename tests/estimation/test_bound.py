"""The Cramér–Rao bound (estimation/bound.py) against a Monte Carlo of a centralized
least-squares estimator on synthetic data, and the ``coopmanip bound`` command."""

from __future__ import annotations

import numpy as np

from coopmanip.estimation.bound import bounds_from_fisher, fisher_information

DT = 0.01
K = 200
SIGMA = 0.003
N = 3
M_TRUE, J_TRUE = 5.0, 2.0
R_TRUE = np.array([[1.0, 0.1], [-0.5, 0.8], [-0.4, -0.7]])
V0, W0 = np.array([0.1, -0.05]), 0.2
EDGES = np.array([[0, 1], [1, 2]])


def _wrenches():
    t = np.arange(K) * DT
    f = np.empty((K, N, 2))
    for i in range(N):
        f[:, i, 0] = 3.0 * np.sin(1.3 * (i + 1) * t + i)
        f[:, i, 1] = 2.0 * np.cos(0.9 * (i + 2) * t - i)
    tau = 0.5 * np.sin(2.1 * t)[:, None] * np.array([1.0, -0.5, 0.7])
    return f, tau


def _predict(P: np.ndarray, f: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Contact velocities (C, K, N, 2) for parameter rows P (C, 5 + 2N), written
    independently of the library: one step = ZOH wrench, attitude at the midpoint."""
    C = P.shape[0]
    m, J = P[:, 0], P[:, 1]
    v = P[:, 2:4].copy()
    w = P[:, 4].copy()
    r = P[:, 5:].reshape(C, N, 2)
    th = np.zeros(C)
    out = np.empty((C, K, N, 2))
    F = f.sum(axis=1)
    T0 = tau.sum(axis=1)
    for k in range(K):
        c, s = np.cos(th), np.sin(th)
        rw = np.stack([c[:, None] * r[..., 0] - s[:, None] * r[..., 1],
                       s[:, None] * r[..., 0] + c[:, None] * r[..., 1]], axis=-1)  # fmt: skip
        out[:, k, :, 0] = v[:, None, 0] - w[:, None] * rw[..., 1]
        out[:, k, :, 1] = v[:, None, 1] + w[:, None] * rw[..., 0]
        thm = th + 0.5 * DT * w
        c, s = np.cos(thm), np.sin(thm)
        rx = c[:, None] * r[..., 0] - s[:, None] * r[..., 1]
        ry = s[:, None] * r[..., 0] + c[:, None] * r[..., 1]
        T = T0[k] + np.sum(-ry * f[k, :, 0] + rx * f[k, :, 1], axis=1)
        wn = w + DT * T / J
        th = th + 0.5 * DT * (w + wn)
        w = wn
        v = v + DT * F[k] / m[:, None]
    return out


def _gauss_newton(Y: np.ndarray, p: np.ndarray, f, tau, iters: int = 3) -> np.ndarray:
    """Nonlinear least squares of every trial at once: Y (T, K, N, 2), p (T, P) starts."""
    T, P = p.shape
    for _ in range(iters):
        step = np.maximum(1e-6 * np.abs(p), 1e-8)  # (T, P)
        Pm = np.concatenate([p[:, None, :], p[:, None, :] + step[:, :, None] * np.eye(P)], 1)
        h = _predict(Pm.reshape(-1, P), f, tau).reshape(T, P + 1, -1)
        Jac = (h[:, 1:] - h[:, :1]) / step[:, :, None]  # (T, P, data)
        r = Y.reshape(T, -1) - h[:, 0]
        A = np.einsum("tpd,tqd->tpq", Jac, Jac)
        g = np.einsum("tpd,td->tp", Jac, r)
        p = p + np.linalg.solve(A, g[..., None])[..., 0]
    return p


def test_bound_matches_monte_carlo_of_centralized_least_squares():
    f, tau = _wrenches()
    p_true = np.concatenate([[M_TRUE, J_TRUE], V0, [W0], R_TRUE.ravel()])
    clean = _predict(p_true[None], f, tau)[0]
    rng = np.random.default_rng(0)
    trials = 500
    Y = clean + SIGMA * rng.standard_normal((trials, *clean.shape))
    start = p_true * (1.0 + 0.002 * rng.standard_normal((trials, p_true.size)))
    est = _gauss_newton(Y, start, f, tau)
    info = fisher_information(M_TRUE, J_TRUE, V0, W0, R_TRUE, f, tau, DT, SIGMA)
    b = bounds_from_fisher(info, M_TRUE, J_TRUE, R_TRUE, EDGES)
    rr = est[:, 5:].reshape(-1, N, 2)
    lengths = np.linalg.norm(rr[:, 0] - rr[:, 1], axis=-1)
    zc = rr.mean(axis=1)
    mc = {
        "m": est[:, 0].std(ddof=1),
        "J": est[:, 1].std(ddof=1),
        "edge01": lengths.std(ddof=1),
        "z_Cx": zc[:, 0].std(ddof=1),
    }
    crb = {"m": b["m"]["abs"], "J": b["J"]["abs"], "edge01": b["edges"]["abs"][0],
           "z_Cx": b["z_C"]["abs"][0]}  # fmt: skip
    for k in mc:
        assert abs(mc[k] / crb[k] - 1.0) < 0.10, (k, mc[k], crb[k])
    # an efficient estimator is unbiased here: the mean error is within its own noise
    assert abs(est[:, 0].mean() - M_TRUE) < 4 * mc["m"] / np.sqrt(trials)


def test_bound_grows_as_sigma_and_geometry_knowledge_helps():
    f, tau = _wrenches()
    i1 = fisher_information(M_TRUE, J_TRUE, V0, W0, R_TRUE, f, tau, DT, SIGMA)
    i2 = fisher_information(M_TRUE, J_TRUE, V0, W0, R_TRUE, f, tau, DT, 2 * SIGMA)
    b1 = bounds_from_fisher(i1, M_TRUE, J_TRUE, R_TRUE, EDGES)
    b2 = bounds_from_fisher(i2, M_TRUE, J_TRUE, R_TRUE, EDGES)
    np.testing.assert_allclose(b2["m"]["abs"], 2 * b1["m"]["abs"], rtol=1e-6)
    assert b1["J_geometry_known"]["abs"] <= b1["J"]["abs"]
    # no torque and no force: nothing about m or J can be learnt
    z = fisher_information(M_TRUE, J_TRUE, V0, W0, R_TRUE, 0 * f, 0 * tau, DT, SIGMA)
    bz = bounds_from_fisher(z, M_TRUE, J_TRUE, R_TRUE, EDGES)
    assert bz["m"]["abs"] == np.inf and bz["J"]["abs"] == np.inf


def test_claim_bounds_are_kept_while_the_scenario_and_the_sources_are_the_same(
    tmp_path, monkeypatch
):
    import coopmanip.estimation.claims as bound
    import coopmanip.provenance as provenance
    from coopmanip.scenario.loader import load_scenario

    calls = []

    def integrate(scenario):
        calls.append(scenario.seed)
        return {"m": {"window": np.float64(0.5), "note": "b"}, "z_C": {"window": np.ones(2)}}

    monkeypatch.setattr(bound, "_claim_bounds", integrate)
    kept = tmp_path / "bounds.json"
    sc = load_scenario("paper-n4", [])
    first = bound.claim_bounds(sc, kept=kept)
    assert first == bound.claim_bounds(sc, kept=kept) == {
        "m": {"window": 0.5, "note": "b"}, "z_C": {"window": [1.0, 1.0]}
    } and calls == [sc.seed]  # fmt: skip
    assert bound.claim_bounds(load_scenario("paper-n4", ["seed=8"]), kept=kept) == first
    assert calls == [sc.seed, 8]  # another scenario: integrated again
    kept.write_text("{ not json")
    bound.claim_bounds(sc, kept=kept)
    monkeypatch.setattr(provenance, "source_hash", lambda: "other sources")
    bound.claim_bounds(sc, kept=kept)
    assert calls == [sc.seed, 8, sc.seed, sc.seed]  # a corrupt file, other sources
    bound.claim_bounds(sc)
    assert len(calls) == 5  # nothing kept: integrated
    assert not [p for p in tmp_path.iterdir() if p.name != "bounds.json"]  # no temporaries


def test_bounds_beside_computes_them_in_another_process_and_stops_it_on_an_interrupt(
    tmp_path, monkeypatch
):
    import multiprocessing

    import pytest

    import coopmanip.estimation.claims as claims
    from coopmanip.reproduce import trial_scenario

    sc = trial_scenario("paper-n4", 0, True)  # a short schedule: under a second of bounds

    def not_here(scenario):
        raise AssertionError("computed in this process")

    monkeypatch.setattr(claims, "_claim_bounds", not_here)  # (a spawned child has its own)
    kept = tmp_path / "bounds.json"
    with claims.bounds_beside(sc, kept):
        pass  # (the report draws its figures here)
    assert claims.claim_bounds(sc, kept=kept)["m"]["schedule"] > 0  # read, not computed
    assert not multiprocessing.active_children()
    kept.unlink()
    with pytest.raises(KeyboardInterrupt), claims.bounds_beside(sc, kept):
        raise KeyboardInterrupt
    assert not multiprocessing.active_children()  # stopped and reaped
