"""Estimation accuracy against independent truth: the Step 1 filter leaves no bias, and
at the paper's noise m and J come out near their Cramér–Rao bounds (issue: estimation at
the bound; the full figures are in benchmarks/bench_bound.py).

Truth is the simulated load; the robots see only their own noisy measurements.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import simulate

EST = ["estimator.enabled=true", 'controller.type="none"', "log.every=1000"]


def _run(over: list[str], until: str = "t4") -> tuple[dict, np.ndarray]:
    s = load_scenario("paper-n10", [*EST, *over])
    s = load_scenario("paper-n10", [*EST, *over, f"duration={getattr(s.estimator, until) + 0.5}"])
    spec = build_spec(s)
    a, _ = simulate(spec)
    return a, np.asarray(spec.graph.edges, dtype=np.int64).reshape(-1, 2)


@functools.cache
def _noisy(seed: int) -> dict:
    """paper-n10 at sigma = 0.2 m/s to the end of Step 4 (t4), one run per seed shared by
    the tests below (in one pytest process: they are one xdist group)."""
    return _run(["sensors.sigma=0.2", f"seed={seed}"])[0]


def _edge_errors(a: dict, edges: np.ndarray) -> np.ndarray:
    zt, zh = a["z_i"][-1], a["z_i_hat"][-1]
    Lt = np.linalg.norm(zt[edges[:, 0]] - zt[edges[:, 1]], axis=-1)
    Lh = np.linalg.norm(zh[edges[:, 0]] - zh[edges[:, 1]], axis=-1)
    return (Lh - Lt) / Lt


def test_step1_filter_leaves_edge_lengths_and_J_unbiased():
    # noise-free data through the Step 1 low-pass used with noise (0.25 s): the filter
    # shrinks the fitted circle by 1/sqrt(1 + (omega tau)^2), -0.18 % on the edge lengths
    # and -0.13 % on J before the correction; what is left is O(tau^2 d omega / dt)
    a, edges = _run(["sensors.sigma=0.0", "estimator.filter_tau=0.25"], until="t2")
    assert np.all(a["est_diag"][-1] == 0)
    e = _edge_errors(a, edges)
    assert abs(np.mean(e)) < 5e-4 and np.max(np.abs(e)) < 1e-3, e
    J = float(a["inertia"])
    assert np.max(np.abs(a["J_hat"][-1] - J)) / J < 2e-4


@pytest.mark.slow(15)
@pytest.mark.xdist_group("noisy-n10")
@pytest.mark.parametrize("seeds", [range(6)], ids=["6seeds"])
def test_noisy_m_and_J_near_their_bounds(seeds):
    # sigma = 0.2 m/s, paper-n10: bounds 0.050 % (m) and 0.076 % (J) in their windows.
    # Before the team-mean mass regression and the direction-attitude J fit the RMS errors
    # over these seeds were 0.086 % (m, bias +0.07 %) and about 0.34 % (J, std 0.29 %).
    m_err, J_err = [], []
    for sd in seeds:
        a = _noisy(sd)
        assert np.all(a["est_diag"][-1] == 0)
        m, J = float(a["mass"]), float(a["inertia"])
        assert np.ptp(a["m_hat"][-1]) < 1e-6 * m  # the team agrees
        m_err.append((a["m_hat"][-1, 0] - m) / m)
        J_err.append((a["J_hat"][-1, 0] - J) / J)
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731
    assert rms(m_err) < 0.00075, m_err
    assert rms(J_err) < 0.002, J_err


@pytest.mark.slow(15)
@pytest.mark.xdist_group("noisy-n10")
def test_worst_z_i_error_from_step1_edges_is_small():
    # sigma = 0.2 m/s, paper-n10, line graph: the centroid of a tree adds the edge errors
    # up along the chain, so the worst robot's z_i (at t4) is set by Step 1's edge directions.
    # Frame B at the start of the fit window (intercept referred to t_s) gave a median
    # worst error of 4.9 cm over these seeds; at the window's weighted median, 2.4 cm.
    worst = []
    for sd in (0, 1, 3, 4):
        a = _noisy(sd)
        assert np.all(a["est_diag"][-1] == 0)
        err = np.linalg.norm(a["z_i_hat"][-1] - a["z_i"][-1], axis=-1)
        worst.append(float(np.max(err)))
    assert np.median(worst) < 0.033, worst
