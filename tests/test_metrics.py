"""Metrics on analytically constructed runs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from builders import rectangle, synthetic_run
from coopmanip.metrics import compute_metrics, metrics_table
from coopmanip.results import RunResult

DT = 0.001
T_CONTROL = 2.0
E0 = 0.45
RATE = 4.0  # 1/s: e(t) = E0 exp(-RATE (t - T_CONTROL)) u after T_CONTROL
U = np.array([0.6, 0.0, 0.8])  # unit direction of the error


def make_run(t_end: float = 6.0, n: int = 4, t_control: float | None = T_CONTROL) -> RunResult:
    """Constant twist x; reference x + e(t), e constant = E0 u before T_CONTROL and
    decaying exponentially after it. Forces: constant per robot, with a spike at T_CONTROL."""
    tc = 0.0 if t_control is None else t_control

    def forces(t):
        f = np.zeros((t.size, n, 2))
        f[:] = np.array([[1.0, 2.0], [-3.0, 0.5], [0.0, -2.5], [2.0, 2.0]])[:n]
        f[(t >= tc) & (t < tc + 0.1), 0] = [7.0, -9.0]  # transient spike, robot 0
        return f

    return synthetic_run(
        n,
        t_end,
        DT,
        outline=rectangle(),
        contacts_body=np.array([[-2.0, -1.0], [1.5, -1.1], [2.0, 1.0], [-1.0, 1.1]])[:n],
        forces=forces,
        torques=0.25,
        ref_error=E0 * U,
        ref_rate=RATE,
        t_control=t_control,
    )


def test_convergence_time_matches_analytic():
    run = make_run()
    for threshold in (1e-1, 1e-3, 1e-5):
        m = compute_metrics(run, threshold=threshold)
        analytic = math.log(E0 / threshold) / RATE
        assert m["converged"] is True
        assert analytic <= m["convergence_time"] <= analytic + DT + 1e-9
        t_ss = T_CONTROL + m["convergence_time"]
        assert m["steady_state_window"] == pytest.approx([t_ss, 6.0])
        assert m["ss_max_error"] < threshold
        assert m["ss_max_error"] == pytest.approx(E0 * math.exp(-RATE * (t_ss - T_CONTROL)))
        ss = run.t >= t_ss - 1e-9
        assert m["ss_rms_error"] == pytest.approx(np.sqrt(np.mean(run.e_norm[ss] ** 2)))
    assert m["t_start"] == T_CONTROL and m["e0_norm"] == pytest.approx(E0)
    assert m["final_error"] == pytest.approx(E0 * math.exp(-RATE * 4.0))
    assert m["ss_max_abs_error_components"] == pytest.approx(m["ss_max_error"] * U, abs=1e-15)
    json.dumps(m, allow_nan=False)


def test_forces_steady_state_and_transient():
    run = make_run()
    m = compute_metrics(run, threshold=1e-3)  # converges at ~1.53 s > spike
    norms = np.linalg.norm(np.array([[1.0, 2.0], [-3.0, 0.5], [0.0, -2.5], [2.0, 2.0]]), axis=1)
    assert m["ss_max_force_per_robot"] == pytest.approx(norms.tolist())
    assert m["ss_max_force"] == pytest.approx(norms.max())
    assert m["ss_max_force_component"] == pytest.approx(3.0)
    assert m["ss_max_torque"] == pytest.approx(0.25)
    assert m["transient_max_force"] == pytest.approx(math.hypot(7.0, 9.0))
    assert m["n"] == 4 and "estimation" not in m


def test_t_start_and_settle_fraction_when_never_converging():
    run = make_run()
    m = compute_metrics(run, threshold=1e-12)  # E0 e^-16 ~ 5e-8 > 1e-12
    assert m["converged"] is False and m["convergence_time"] is None
    assert m["steady_state_window"] == pytest.approx([2.0 + 0.5 * 4.0, 6.0])
    m = compute_metrics(run, threshold=1e-12, settle_fraction=0.75, t_start=1.0)
    assert m["t_start"] == 1.0 and m["e0_norm"] == pytest.approx(E0)
    assert m["steady_state_window"] == pytest.approx([1.0 + 0.75 * 5.0, 6.0])
    # the transient window [1, 4.75) holds the spike
    assert m["transient_max_force"] == pytest.approx(math.hypot(7.0, 9.0))


def test_no_control_start_means_t0_and_converged_from_the_start():
    run = make_run(t_control=None)
    assert compute_metrics(run)["t_start"] == 0.0
    run.t_control = float("nan")
    m = compute_metrics(run, threshold=1.0)  # below from the first sample
    assert m["t_start"] == 0.0 and m["convergence_time"] == 0.0
    assert m["transient_max_force"] is None
    assert m["steady_state_window"] == [0.0, 6.0]


def test_convergence_counts_the_last_crossing():
    run = make_run()
    k = np.searchsorted(run.t, 5.0)
    run.omega_ref[k] += 0.1  # one excursion above the threshold at t = 5 s
    m = compute_metrics(run, threshold=1e-3)
    assert m["convergence_time"] == pytest.approx(5.0 + DT - T_CONTROL)


def test_nan_state_gives_none_not_nan():
    run = make_run()
    run.v_C = run.v_C.copy()
    run.v_C[-5:] = np.nan
    run.forces[-1, 2] = np.nan
    m = compute_metrics(run)
    assert m["converged"] is False and m["convergence_time"] is None
    assert m["final_error"] is None and m["ss_max_error"] is None and m["ss_rms_error"] is None
    assert m["ss_max_force_per_robot"][2] is None and m["ss_max_force"] is None
    assert m["ss_max_force_per_robot"][0] is not None
    json.dumps(m, allow_nan=False)
    assert "n/a" in metrics_table(m)


def test_estimation_metrics():
    run = make_run()
    K, n = run.K, run.n
    m_final = 50.0 * np.array([1.0, 1.01, 0.98, 1.002])
    run.m_hat = np.tile(m_final, (K, 1))
    run.m_hat[:100] = np.nan
    run.J_hat = np.full((K, n), 86.91 * 1.1)
    offsets = np.array([[0.0, 0.0], [0.03, 0.04], [0.0, 0.1], [0.0, 0.0]])
    run.z_C_hat = run.z_C_true[:, None, :] + offsets
    run.z_i_hat = run.z_i_true + offsets[::-1]
    run.v_C_hat = run.v_C[:, None, :] + np.array([0.0, 0.02]) + np.zeros((1, n, 1))
    run.omega_hat = run.omega[:, None] - 0.01 + np.zeros(n)
    phase = np.zeros((K, n), dtype=int)
    phase[run.t >= 1.0, :] = 1
    phase[run.t >= 1.5, 1:] = 2  # robot 0 stays in phase 1
    phase[run.t >= 3.0, 0] = 2
    run.phase = phase
    est = compute_metrics(run.validate())["estimation"]
    rel = np.abs(m_final - 50.0) / 50.0
    assert est["mass_rel_error"] == pytest.approx({"median": np.median(rel), "max": rel.max()})
    assert est["mass_spread"] == pytest.approx((m_final.max() - m_final.min()) / m_final.mean())
    assert est["inertia_rel_error"] == pytest.approx({"median": 0.1, "max": 0.1})
    assert est["inertia_spread"] == pytest.approx(0.0)
    assert est["z_C_error"] == pytest.approx({"median": 0.025, "max": 0.1})
    assert est["z_i_error"] == pytest.approx({"median": 0.025, "max": 0.1})
    assert est["v_C_error"] == pytest.approx({"median": 0.02, "max": 0.02})
    assert est["v_C_ss_rms_error"] == pytest.approx({"median": 0.02, "max": 0.02})
    assert est["omega_error"] == pytest.approx({"median": 0.01, "max": 0.01})
    assert est["phase_end_times"] == pytest.approx({"0": 0.0, "1": 1.0, "2": 3.0})
    json.dumps(est, allow_nan=False)


def test_estimation_nan_for_one_robot_is_none():
    run = make_run()
    run.m_hat = np.full((run.K, run.n), 50.0)
    run.m_hat[:, 3] = np.nan  # robot 3 never estimated m
    est = compute_metrics(run)["estimation"]
    assert est["mass_rel_error"] == {"median": None, "max": None}
    assert est["mass_spread"] is None
    assert set(est) == {"t_eval", "mass_rel_error", "mass_spread", "diagnosis", "ok", "reason"}
    assert est["ok"] is False and "m_hat" in est["reason"]  # a missing estimate is a failure


def test_metrics_table_markdown():
    run = make_run()
    run.m_hat = np.full((run.K, run.n), 50.5)
    table = metrics_table(compute_metrics(run))
    lines = table.strip().splitlines()
    assert lines[0] == "| metric | value | unit |" and lines[1] == "|---|---|---|"
    assert all(line.startswith("| ") and line.endswith(" |") for line in lines[2:])
    assert any(
        line.startswith("| convergence_time | ") and line.endswith("| s |") for line in lines
    )
    assert "| estimation.mass_rel_error.max | 0.01 |  |" in lines
    assert "| ss_max_force | 3.041 | N |" in lines
    assert "| converged | yes |  |" in lines


@pytest.mark.parametrize(
    "kwargs",
    [{"threshold": 0.0}, {"threshold": float("nan")}, {"settle_fraction": 1.5}, {"t_start": 7.0}],
)
def test_invalid_arguments(kwargs):
    with pytest.raises(ValueError):
        compute_metrics(make_run(), **kwargs)
