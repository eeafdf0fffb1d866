"""Consensus kernels against theory: rates, invariants, fixed points, round complexity."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip import consensus as C


# ----------------------------------------------------------------------------------------
# Local graph helper (independent of coopmanip.network.graph)
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Net:
    name: str
    G: nx.Graph
    indptr: np.ndarray
    indices: np.ndarray
    L: np.ndarray
    lam: np.ndarray  # Laplacian eigenvalues, ascending
    deg: np.ndarray

    @property
    def n(self) -> int:
        return self.indptr.shape[0] - 1

    @property
    def diameter(self) -> int:
        return nx.diameter(self.G)

    def eps_max_degree(self) -> float:
        return float(C.max_degree_weight(int(self.deg.max())))

    def eps_best(self) -> float:
        return C.best_constant_eps(self.lam[1], self.lam[-1])


def _net(name: str, G: nx.Graph) -> Net:
    n = G.number_of_nodes()
    indptr = np.zeros(n + 1, dtype=np.int64)
    idx: list[int] = []
    for i in range(n):
        idx.extend(sorted(G.neighbors(i)))
        indptr[i + 1] = len(idx)
    indices = np.array(idx, dtype=np.int64)
    A = np.zeros((n, n))
    for i in range(n):
        A[i, indices[indptr[i] : indptr[i + 1]]] = 1.0
    L = np.diag(A.sum(1)) - A
    return Net(name, G, indptr, indices, L, np.linalg.eigvalsh(L), np.diff(indptr))


def _random_connected(n: int, p: float, seed: int) -> nx.Graph:
    while True:
        G = nx.gnp_random_graph(n, p, seed=seed)
        if nx.is_connected(G):
            return G
        seed += 1000


NETS = {
    "line4": _net("line4", nx.path_graph(4)),
    "line10": _net("line10", nx.path_graph(10)),
    "ring7": _net("ring7", nx.cycle_graph(7)),
    "ring8": _net("ring8", nx.cycle_graph(8)),
    "star6": _net("star6", nx.star_graph(5)),
    "complete5": _net("complete5", nx.complete_graph(5)),
    "random12": _net("random12", _random_connected(12, 0.3, 3)),
    "random20": _net("random20", _random_connected(20, 0.15, 7)),
}
ALL = list(NETS)


def _weights_matrix(net: Net, w_self: np.ndarray, w_nbr: np.ndarray) -> np.ndarray:
    W = np.diag(np.asarray(w_self, dtype=float))
    for i in range(net.n):
        k0, k1 = net.indptr[i], net.indptr[i + 1]
        W[i, net.indices[k0:k1]] = w_nbr[k0:k1]
    return W


def _disagreement_rate(W: np.ndarray) -> float:
    n = W.shape[0]
    return float(np.linalg.norm(W - np.ones((n, n)) / n, 2))


def _local_metropolis(net: Net) -> tuple[np.ndarray, np.ndarray]:
    """Each robot computes its own weights from its degree and its neighbours' degrees."""
    w_self = np.empty(net.n)
    w_nbr = np.empty(net.indices.shape[0])
    for i in range(net.n):
        k0, k1 = net.indptr[i], net.indptr[i + 1]
        buf = np.full(k1 - k0 + 2, np.nan)  # inbox larger than n_in
        nbr_deg = np.zeros(k1 - k0 + 2, dtype=np.int64)
        nbr_deg[: k1 - k0] = net.deg[net.indices[k0:k1]]
        w_self[i] = C.metropolis_weights(int(net.deg[i]), nbr_deg, k1 - k0, buf)
        w_nbr[k0:k1] = buf[: k1 - k0]
    return w_self, w_nbr


def _local_constant(net: Net, eps: float) -> tuple[np.ndarray, np.ndarray]:
    w_self = np.empty(net.n)
    w_nbr = np.empty(net.indices.shape[0])
    for i in range(net.n):
        k0, k1 = net.indptr[i], net.indptr[i + 1]
        buf = np.empty(k1 - k0)
        w_self[i] = C.constant_weights(k1 - k0, eps, buf)
        w_nbr[k0:k1] = buf
    return w_self, w_nbr


def _rounds_for(rate: float, target: float = 1e-11, cap: int = 4000) -> int:
    if rate <= 1e-12:
        return 5
    return int(min(cap, np.ceil(np.log(target) / np.log(rate)) + 10))


def _err_norms(traj: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.sqrt(((traj - target) ** 2).reshape(traj.shape[0], -1).sum(1))


def _asymptotic_rate(err: np.ndarray, floor: float) -> float:
    """Geometric rate over the second half of the stretch where ``err > floor``."""
    K = int(np.nonzero(err > floor)[0][-1])
    assert K >= 40, "not enough rounds above the round-off floor to measure a rate"
    m = K // 2
    return float((err[K] / err[K - m]) ** (1.0 / m))


def _rel_meas(net: Net, p: np.ndarray) -> np.ndarray:
    """CSR-aligned ``rel[k] = p_i - p_j`` for the k-th (i, j) entry."""
    rows = np.repeat(np.arange(net.n), net.deg)
    return p[rows] - p[net.indices]


# ----------------------------------------------------------------------------------------
# Kernel-level behaviour
# ----------------------------------------------------------------------------------------
def test_kernels_ignore_rows_past_n_in_and_allow_in_place():
    rng = np.random.default_rng(0)
    x = rng.normal(size=3)
    inbox = np.full((5, 7), np.nan)  # max_degree = 5 rows, msg_width = 7
    inbox[:2, 2:5] = rng.normal(size=(2, 3))
    nbr = inbox[:, 2:5]  # non-contiguous view, as sliced from a message record
    w = np.array([0.25, 0.25, np.nan, np.nan, np.nan])
    out = np.empty(3)
    C.avg_update(x, nbr, 2, 0.5, w, out)
    np.testing.assert_allclose(out, 0.5 * x + 0.25 * (nbr[0] + nbr[1]), rtol=0, atol=1e-15)
    y = x.copy()
    C.avg_update(y, nbr, 2, 0.5, w, y)  # out aliases x_i
    np.testing.assert_array_equal(y, out)

    u_new, u_old = rng.normal(size=3), rng.normal(size=3)
    C.dac_update(x, nbr, 2, 0.3, u_new, u_old, out)
    ref = x + 0.3 * ((nbr[0] - x) + (nbr[1] - x)) + u_new - u_old
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-14)

    rel = np.full((5, 3), np.nan)
    rel[:2] = rng.normal(size=(2, 3))
    C.centroid_update(x, nbr, 2, rel, 0.3, out)
    ref = x + 0.3 * ((nbr[0] - x + rel[0]) + (nbr[1] - x + rel[1]))
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-14)

    wi = rng.normal(size=3)
    nbr_w = np.full((5, 3), np.nan)
    nbr_w[:2] = rng.normal(size=(2, 3))
    xo, wo = np.empty(3), np.empty(3)
    C.pi_dac_update(x, wi, nbr, nbr_w, 2, u_new, 0.1, 1.0, 2.0, 0.5, xo, wo)
    sx = (x - nbr[0]) + (x - nbr[1])
    sw = (wi - nbr_w[0]) + (wi - nbr_w[1])
    np.testing.assert_allclose(xo, x + 0.1 * (1.0 * (u_new - x) - 2.0 * sx + 0.5 * sw), atol=1e-14)
    np.testing.assert_allclose(wo, wi - 0.1 * 0.5 * sx, atol=1e-14)
    x2, w2 = x.copy(), wi.copy()
    C.pi_dac_update(x2, w2, nbr, nbr_w, 2, u_new, 0.1, 1.0, 2.0, 0.5, x2, w2)
    np.testing.assert_array_equal(x2, xo)
    np.testing.assert_array_equal(w2, wo)

    vals = np.array([1.0, 5.0, 99.0])
    assert C.max_update(2.0, vals, 2) == 5.0
    assert C.min_update(2.0, vals, 2) == 1.0
    assert C.min_update(0.5, vals, 0) == 0.5
    flags = np.array([True, False, True])
    assert C.flag_and_update(True, flags, 1) and not C.flag_and_update(True, flags, 2)
    assert not C.flag_or_update(False, ~flags, 1) and C.flag_or_update(False, ~flags, 2)


def test_local_weight_helpers():
    assert C.max_degree_weight(3) == pytest.approx(0.25)
    assert C.metropolis_weight(2, 5) == pytest.approx(1 / 6)
    buf = np.empty(4)
    assert C.constant_weights(3, 0.2, buf) == pytest.approx(0.4)
    np.testing.assert_array_equal(buf[:3], 0.2)
    for net in NETS.values():
        W = _weights_matrix(net, *_local_metropolis(net))
        np.testing.assert_allclose(W, W.T, atol=0)  # symmetric from local data only
        np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-15)
        assert W.min() >= 0.0


def test_local_weights_match_commgraph_if_available():
    graph = pytest.importorskip("coopmanip.network.graph")
    CommGraph = getattr(graph, "CommGraph", None)
    if CommGraph is None or not hasattr(CommGraph, "line"):
        pytest.skip("CommGraph not available yet")
    for g in (CommGraph.line(6), CommGraph.ring(7), CommGraph.star(5), CommGraph.complete(4)):
        indptr = np.asarray(g.indptr, dtype=np.int64)
        indices = np.asarray(g.indices, dtype=np.int64)
        G = nx.Graph()
        n = indptr.shape[0] - 1
        G.add_nodes_from(range(n))
        for i in range(n):
            G.add_edges_from((i, int(j)) for j in indices[indptr[i] : indptr[i + 1]])
        net = Net("cg", G, indptr, indices, np.zeros((n, n)), np.zeros(n), np.diff(indptr))
        ws, wn = _local_metropolis(net)
        gs, gn = g.metropolis_weights()
        np.testing.assert_allclose(ws, gs, atol=1e-14)
        np.testing.assert_allclose(wn, gn, atol=1e-14)


def test_run_rounds_rejects_bad_input():
    net = NETS["line4"]
    ip, ix = net.indptr, net.indices
    with pytest.raises(ValueError, match="unknown"):
        C.run_rounds("median", np.zeros(4), ip, ix, rounds=1)
    with pytest.raises(ValueError, match="x0"):
        C.run_rounds("avg", np.zeros((5, 2)), ip, ix, rounds=1, eps=0.3)
    with pytest.raises(ValueError, match="CSR"):
        C.run_rounds("avg", np.zeros(4), ip[:-1], ix, rounds=1, eps=0.3)
    with pytest.raises(ValueError, match="range"):
        C.run_rounds("max", np.zeros(4), ip, ix + 1, rounds=1)
    with pytest.raises(ValueError, match="rel"):
        C.run_rounds("centroid", None, ip, ix, rounds=1, eps=0.3, rel=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="needs x0"):
        C.run_rounds("pi_dac", None, ip, ix, rounds=1, u=np.zeros(4), dt=0.1, gamma=1, kp=1, ki=1)


# ----------------------------------------------------------------------------------------
# 1. Static average consensus
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("step", ["max_degree", "best"])
@pytest.mark.parametrize("name", ALL)
def test_avg_contracts_no_slower_than_theory_and_preserves_sum(name, step):
    net = NETS[name]
    eps = net.eps_max_degree() if step == "max_degree" else net.eps_best()
    rate = C.constant_step_rate(eps, net.lam)
    ws, wn = _local_constant(net, eps)
    # theory rate == spectral norm of W - 11^T/n for W = I - eps L
    assert rate == pytest.approx(_disagreement_rate(_weights_matrix(net, ws, wn)), abs=1e-12)
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(net.n, 2)) * 3.0 + 1.0
    R = _rounds_for(rate)
    traj = C.run_rounds("avg", x0, net.indptr, net.indices, rounds=R, w_self=ws, w_nbr=wn)
    mean = x0.mean(0)
    err = _err_norms(traj, mean)
    scale = np.abs(x0).max()
    # per-round contraction bound (the disagreement stays orthogonal to 1)
    assert np.all(err[1:] <= rate * err[:-1] + 1e-13 * scale * net.n)
    # sum preserved to round-off at every round
    drift = np.abs(traj.sum(1) - x0.sum(0)).max()
    assert drift <= 1e-13 * scale * net.n * np.sqrt(R)
    np.testing.assert_allclose(traj[-1], np.broadcast_to(mean, x0.shape), atol=1e-9 * scale)
    # the eps form of run_rounds gives the same trajectory
    traj2 = C.run_rounds("avg", x0, net.indptr, net.indices, rounds=R, eps=eps)
    np.testing.assert_allclose(traj2, traj, atol=1e-12 * scale)


@pytest.mark.parametrize("step", ["max_degree", "best"])
@pytest.mark.parametrize("name", [k for k in ALL if k != "complete5"])
def test_avg_asymptotic_rate_matches_theory(name, step):
    net = NETS[name]
    eps = net.eps_max_degree() if step == "max_degree" else net.eps_best()
    rate = C.constant_step_rate(eps, net.lam)
    x0 = np.random.default_rng(2).normal(size=net.n)
    traj = C.run_rounds("avg", x0, net.indptr, net.indices, rounds=_rounds_for(rate), eps=eps)
    err = _err_norms(traj, x0.mean())
    measured = _asymptotic_rate(err, 1e-8 * err[0])
    assert measured == pytest.approx(rate, rel=0.01)


@pytest.mark.parametrize("n", [4, 6, 10])
def test_line_rate_is_one_minus_eps_lambda2(n):
    net = _net(f"line{n}", nx.path_graph(n))
    lam2 = 2.0 * (1.0 - np.cos(np.pi / n))
    assert net.lam[1] == pytest.approx(lam2, rel=1e-12)
    eps = net.eps_max_degree()  # 1/3 on a line: lambda_2 mode dominates
    x0 = np.random.default_rng(n).normal(size=net.n)
    traj = C.run_rounds("avg", x0, net.indptr, net.indices, rounds=2000, eps=eps)
    err = _err_norms(traj, x0.mean())
    measured = _asymptotic_rate(err, 1e-8 * err[0])
    assert measured == pytest.approx(1.0 - eps * lam2, rel=0.01)
    assert np.all(err[1:] <= (1.0 - eps * lam2) * err[:-1] + 1e-14 * net.n)


@pytest.mark.parametrize(("n", "expected"), [(4, 0.707), (10, 0.951)])
def test_best_constant_rate_on_line(n, expected):
    net = _net(f"line{n}", nx.path_graph(n))
    eps = net.eps_best()
    assert eps == pytest.approx(0.5, abs=1e-12)  # 2 / (lambda_2 + lambda_n) = 1/2 on a line
    rate = C.constant_step_rate(eps, net.lam)
    assert rate == pytest.approx(np.cos(np.pi / n), abs=1e-12)
    x0 = np.random.default_rng(5).normal(size=(n, 3))
    traj = C.run_rounds("avg", x0, net.indptr, net.indices, rounds=_rounds_for(rate), eps=eps)
    err = _err_norms(traj, x0.mean(0))
    measured = _asymptotic_rate(err, 1e-8 * err[0])
    assert measured == pytest.approx(expected, abs=1e-3)
    # worst case (Fiedler-vector disagreement): rounds per factor 1000, ~20 and ~140
    # (docs/paper-notes.md, "Consensus")
    v2 = np.linalg.eigh(net.L)[1][:, 1]
    traj = C.run_rounds("avg", 1.0 + v2, net.indptr, net.indices, rounds=200, eps=eps)
    err = _err_norms(traj, 1.0)
    k1000 = int(np.argmax(err <= 1e-3 * err[0]))
    assert k1000 == int(np.ceil(np.log(1e-3) / np.log(rate)))
    assert k1000 == {4: 20, 10: 138}[n]


@pytest.mark.parametrize("weights", ["metropolis", "max_degree"])
@pytest.mark.parametrize("name", ALL)
def test_metropolis_and_max_degree_converge_to_average(name, weights):
    net = NETS[name]
    if weights == "metropolis":
        ws, wn = _local_metropolis(net)
    else:
        ws, wn = _local_constant(net, net.eps_max_degree())
    rate = _disagreement_rate(_weights_matrix(net, ws, wn))
    assert rate < 1.0
    x0 = np.random.default_rng(3).uniform(-5, 5, size=(net.n, 2))
    R = _rounds_for(rate)
    traj = C.run_rounds("avg", x0, net.indptr, net.indices, rounds=R, w_self=ws, w_nbr=wn)
    err = _err_norms(traj, x0.mean(0))
    assert np.all(err[1:] <= rate * err[:-1] + 1e-12)
    np.testing.assert_allclose(traj[-1], np.broadcast_to(x0.mean(0), x0.shape), atol=1e-9)
    assert np.abs(traj.sum(1) - x0.sum(0)).max() < 1e-11


def test_complete_graph_max_degree_is_one_round():
    net = NETS["complete5"]
    x0 = np.random.default_rng(4).normal(size=net.n)
    traj = C.run_rounds("avg", x0, net.indptr, net.indices, rounds=2, eps=net.eps_max_degree())
    np.testing.assert_allclose(traj[1], x0.mean(), atol=1e-15)


# ----------------------------------------------------------------------------------------
# 2. Dynamic average consensus
# ----------------------------------------------------------------------------------------
def _slow_inputs(n: int, rounds: int, freq: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 2)) * 2.0
    b = rng.uniform(0.5, 1.5, size=(n, 2))
    ph = rng.uniform(0, 2 * np.pi, size=(n, 2))
    k = np.arange(rounds + 1)[:, None, None]
    return a + b * np.sin(freq * k + ph)


@pytest.mark.parametrize("name", ["line10", "ring8", "star6", "random12"])
def test_dac_tracks_slowly_varying_average_with_bounded_error(name):
    net = NETS[name]
    eps = net.eps_best()
    ws, wn = _local_constant(net, eps)
    rho = _disagreement_rate(_weights_matrix(net, ws, wn))
    R = 1500
    u = _slow_inputs(net.n, R, 0.01, seed=11)
    x = C.run_rounds("dac", None, net.indptr, net.indices, rounds=R, eps=eps, u=u)
    # invariant: sum x = sum u at every round
    assert np.abs(x.sum(1) - u.sum(1)).max() < 1e-11
    # tracking error against the theoretical ISS bound
    err = _err_norms(x, u.mean(1, keepdims=True))
    du = np.diff(u, axis=0)
    pdu = _err_norms(du, du.mean(1, keepdims=True)).max()
    k = np.arange(R + 1)
    bound = rho**k * err[0] + pdu * (1 - rho**k) / (1 - rho)
    assert np.all(err <= bound * (1 + 1e-9) + 1e-12)
    # bounded and small compared with the inputs' own disagreement
    spread = _err_norms(u, u.mean(1, keepdims=True))
    assert err[R // 2 :].max() < pdu / (1 - rho) * 1.0001
    assert err[R // 2 :].max() < 0.2 * spread.min()


def test_dac_wrong_initialisation_keeps_constant_offset():
    net = NETS["random12"]
    eps = net.eps_max_degree()
    R = _rounds_for(C.constant_step_rate(eps, net.lam))
    rng = np.random.default_rng(12)
    u_const = rng.normal(size=(net.n, 2))
    u = np.broadcast_to(u_const, (R + 1, net.n, 2)).copy()
    offset = rng.normal(size=(net.n, 2))
    x = C.run_rounds("dac", u[0] + offset, net.indptr, net.indices, rounds=R, eps=eps, u=u)
    bias = x.mean(1) - u.mean(1)  # (R+1, 2)
    np.testing.assert_allclose(bias, np.broadcast_to(offset.mean(0), bias.shape), atol=1e-13)
    # converges, but to the wrong value: mean(u) + mean(offset), never to mean(u)
    np.testing.assert_allclose(
        x[-1], np.broadcast_to(u_const.mean(0) + offset.mean(0), (net.n, 2)), atol=1e-9
    )
    assert np.abs(x[-1] - u_const.mean(0)).min() > 0.5 * np.abs(offset.mean(0)).min()


def _pi_gains(net: Net, dt: float = 0.1, gamma: float = 1.0):
    """Gains from the local sufficient condition (only Delta_max needed)."""
    dmax = float(net.deg.max())
    kp = (1.5 / dt - gamma) / (2 * dmax)  # dt (gamma + 2 kp Dmax) = 1.5 < 2
    ki = 0.95 * np.sqrt(kp / (2 * dt * dmax))  # 2 dt ki^2 Dmax = 0.9 kp < kp
    return dt, gamma, kp, ki


@pytest.mark.parametrize("name", ALL)
def test_pi_dac_recovers_from_arbitrary_initialisation(name):
    net = NETS[name]
    dt, gamma, kp, ki = _pi_gains(net)
    rate = C.pi_dac_rate(dt, gamma, kp, ki, net.lam)
    assert rate < 1.0
    rng = np.random.default_rng(13)
    u = rng.normal(size=(net.n, 2))
    x0 = rng.normal(size=(net.n, 2)) * 10.0
    w0 = rng.normal(size=(net.n, 2)) * 10.0
    R = _rounds_for(rate, target=1e-13, cap=30000)
    x, w = C.run_rounds(
        "pi_dac",
        x0,
        net.indptr,
        net.indices,
        rounds=R,
        u=u,
        w0=w0,
        dt=dt,
        gamma=gamma,
        kp=kp,
        ki=ki,
    )
    # sum of the integrator states is invariant
    assert np.abs(w.sum(1) - w0.sum(0)).max() < 1e-11
    # fixed point: x_i = mean(u) for every robot, w* = -L^+ gamma (u - mean u) / ki + mean(w0)
    np.testing.assert_allclose(x[-1], np.broadcast_to(u.mean(0), u.shape), atol=1e-9)
    w_star = -np.linalg.pinv(net.L) @ (gamma * (u - u.mean(0)) / ki) + w0.mean(0)
    np.testing.assert_allclose(w[-1], w_star, atol=1e-8)
    # contraction at the predicted rate (window-averaged: dominant modes may be complex)
    err = _err_norms(x, u.mean(0)) + _err_norms(w, w_star)
    measured = _asymptotic_rate(err, 1e-8 * err[0])
    assert measured == pytest.approx(rate, rel=0.02)


def test_pi_dac_diverges_when_gain_condition_fails():
    net = NETS["line10"]
    dt, gamma, kp, ki = 0.1, 1.0, 12.0, 1.0  # dt (gamma + kp lambda_n) > 2
    rate = C.pi_dac_rate(dt, gamma, kp, ki, net.lam)
    assert rate > 1.0
    rng = np.random.default_rng(14)
    x, _ = C.run_rounds(
        "pi_dac",
        rng.normal(size=net.n),
        net.indptr,
        net.indices,
        rounds=400,
        u=rng.normal(size=net.n),
        dt=dt,
        gamma=gamma,
        kp=kp,
        ki=ki,
    )
    assert np.abs(x[-1]).max() > 1e6


def test_pi_dac_tracks_slow_inputs_with_bounded_error():
    net = NETS["ring8"]
    dt, gamma, kp, ki = _pi_gains(net, dt=0.1, gamma=2.0)
    R = 3000
    u = _slow_inputs(net.n, R, 0.002, seed=15)
    rng = np.random.default_rng(16)
    x, _ = C.run_rounds(
        "pi_dac",
        rng.normal(size=(net.n, 2)) * 5,
        net.indptr,
        net.indices,
        rounds=R,
        u=u,
        dt=dt,
        gamma=gamma,
        kp=kp,
        ki=ki,
    )
    err = _err_norms(x, u.mean(1, keepdims=True))
    spread = _err_norms(u, u.mean(1, keepdims=True))
    assert err[R // 2 :].max() < 0.1 * spread.min()


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(ALL),
    dt=st.floats(0.001, 0.5),
    gamma_frac=st.floats(0.01, 0.99),
    kp_frac=st.floats(0.01, 0.99),
    ki_frac=st.floats(0.01, 0.99),
)
def test_pi_dac_local_gain_condition_is_sufficient(name, dt, gamma_frac, kp_frac, ki_frac):
    net = NETS[name]
    dmax = float(net.deg.max())
    gamma = gamma_frac * 2.0 / dt  # dt gamma < 2
    kp = kp_frac * (2.0 / dt - gamma) / (2.0 * dmax)  # dt (gamma + 2 kp Dmax) < 2
    ki = np.sqrt(ki_frac * kp / (2.0 * dt * dmax))  # 2 dt ki^2 Dmax < kp
    assert C.pi_dac_rate(dt, gamma, kp, ki, net.lam) < 1.0


# ----------------------------------------------------------------------------------------
# 3. Centroid estimation from relative measurements
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALL)
def test_centroid_converges_to_offsets_and_keeps_zero_sum(name):
    net = NETS[name]
    eps = net.eps_max_degree()
    rate = C.constant_step_rate(eps, net.lam)
    p = np.random.default_rng(21).uniform(-2, 2, size=(net.n, 2))
    rel = _rel_meas(net, p)
    R = _rounds_for(rate)
    x = C.run_rounds("centroid", None, net.indptr, net.indices, rounds=R, eps=eps, rel=rel)
    assert np.abs(x.sum(1)).max() < 1e-12 * net.n
    target = p - p.mean(0)
    err = _err_norms(x, target)
    assert np.all(err[1:] <= rate * err[:-1] + 1e-13 * net.n)
    np.testing.assert_allclose(x[-1], target, atol=1e-9)


def test_centroid_noisy_measurements():
    net = NETS["random12"]
    eps = net.eps_max_degree()
    R = _rounds_for(C.constant_step_rate(eps, net.lam))
    rng = np.random.default_rng(22)
    p = rng.uniform(-2, 2, size=(net.n, 2))
    noisy = _rel_meas(net, p) + 0.05 * rng.normal(size=(net.indices.shape[0], 2))
    # (a) each edge agrees on one estimate (z_ji = -z_ij): sum 0 kept, least-squares limit
    rows = np.repeat(np.arange(net.n), net.deg)
    anti = noisy.copy()
    for k in range(anti.shape[0]):
        i, j = rows[k], net.indices[k]
        if i > j:
            kk = net.indptr[j] + np.searchsorted(net.indices[net.indptr[j] : net.indptr[j + 1]], i)
            anti[k] = -anti[kk]
    x = C.run_rounds("centroid", None, net.indptr, net.indices, rounds=R, eps=eps, rel=anti)
    assert np.abs(x.sum(1)).max() < 1e-12
    b = np.zeros((net.n, 2))
    np.add.at(b, rows, anti)
    np.testing.assert_allclose(x[-1], np.linalg.pinv(net.L) @ b, atol=1e-9)
    # (b) raw, inconsistent measurements: the sum drifts by eps * sum(z) every round
    x = C.run_rounds("centroid", None, net.indptr, net.indices, rounds=50, eps=eps, rel=noisy)
    drift = eps * noisy.sum(0)
    np.testing.assert_allclose(x.sum(1), np.arange(51)[:, None] * drift, atol=1e-12)
    assert np.abs(drift).max() > 1e-3


# ----------------------------------------------------------------------------------------
# 4. Max / min / flag flooding: round complexity
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 5, 9])
def test_max_min_flags_take_exactly_diameter_rounds_on_line(n):
    net = _net(f"line{n}", nx.path_graph(n))
    D = net.diameter
    assert D == n - 1
    x0 = np.arange(n, dtype=float)  # max at one end, min at the other
    for kind, target in (("max", n - 1.0), ("min", 0.0)):
        tr = C.run_rounds(kind, x0, net.indptr, net.indices, rounds=D + 2)
        done = np.all(tr == target, axis=1)
        assert not done[D - 1] and done[D:].all()
    ready = np.ones(n, dtype=bool)
    ready[-1] = False  # the last robot is not ready yet
    tr = C.run_rounds("and", ready, net.indptr, net.indices, rounds=D + 2)
    assert tr[D - 1].any() and not tr[D:].any()
    tr = C.run_rounds("and", np.ones(n, dtype=bool), net.indptr, net.indices, rounds=D + 2)
    assert tr.all()  # all ready: never a false "not ready"
    alarm = np.zeros(n, dtype=bool)
    alarm[0] = True
    tr = C.run_rounds("or", alarm, net.indptr, net.indices, rounds=D + 2)
    assert not tr[D - 1].all() and tr[D:].all()


@pytest.mark.parametrize("name", ALL)
def test_max_flooding_is_r_hop_maximum(name):
    net = NETS[name]
    dist = np.array(nx.floyd_warshall_numpy(net.G), dtype=float)
    x0 = np.random.default_rng(31).permutation(net.n).astype(float)
    D = net.diameter
    tr = C.run_rounds("max", x0, net.indptr, net.indices, rounds=D + 1)
    for r in range(D + 2):
        expect = np.array([x0[dist[i] <= r].max() for i in range(net.n)])
        np.testing.assert_array_equal(tr[r], expect)
    src = int(np.argmax(x0))
    agree = np.all(tr == x0.max(), axis=1)
    first = int(np.argmax(agree))
    assert first == int(dist[src].max()) <= D
    # AND flag from one not-ready robot: everyone knows after ecc(robot) <= diameter rounds
    for s in range(net.n):
        f0 = np.ones(net.n, dtype=bool)
        f0[s] = False
        tr = C.run_rounds("and", f0, net.indptr, net.indices, rounds=D)
        assert int(np.argmax(~tr.any(axis=1))) == int(dist[s].max())


# ----------------------------------------------------------------------------------------
# NUMBA_DISABLE_JIT=1 gives the same numbers
# ----------------------------------------------------------------------------------------
_SCRIPT = textwrap.dedent(
    """
    import numpy as np
    from coopmanip import consensus as C
    ip = np.array([0, 1, 3, 5, 6]); ix = np.array([1, 0, 2, 1, 3, 2])
    rng = np.random.default_rng(0)
    x0 = rng.normal(size=(4, 2)); u = rng.normal(size=(31, 4, 2))
    rel = rng.normal(size=(6, 2))
    out = [
        C.run_rounds("avg", x0, ip, ix, rounds=30, eps=0.3),
        C.run_rounds("dac", None, ip, ix, rounds=30, eps=0.3, u=u),
        C.run_rounds("centroid", None, ip, ix, rounds=30, eps=0.3, rel=rel),
        *C.run_rounds("pi_dac", x0, ip, ix, rounds=30, u=u[0], dt=0.1, gamma=1.0, kp=1.0, ki=1.0),
        C.run_rounds("max", x0[:, 0], ip, ix, rounds=4).astype(float),
        C.run_rounds("or", x0[:, 0] > 1.0, ip, ix, rounds=4).astype(float),
    ]
    result = json.dumps([o.tolist() for o in out])
    """
)


def test_same_results_with_jit_disabled():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    src = str(Path(C.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    code = "import json\n" + _SCRIPT + "\nprint(result)\n"
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    nojit = json.loads(res.stdout)
    ns: dict = {"json": json}
    exec(_SCRIPT, ns)  # same script in this (compiled, unless disabled) process
    jit = json.loads(ns["result"])
    assert len(nojit) == len(jit) == 7
    for a, b in zip(nojit, jit, strict=True):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=0, atol=1e-13)
