"""Performance metrics of a run (Sec. V): convergence time, steady-state error and forces,
estimation accuracy.

:func:`compute_metrics` returns a JSON-ready dict (plain floats, ints, bools, lists and
dicts; NaN becomes None); :func:`metrics_table` renders it as a markdown table.

Definitions (``e = x^d - x`` is the *true* twist error, ``||e||`` its Euclidean norm over
the three components ``[v_Cx, v_Cy, omega]`` in SI units):

- ``t_start``: ``run.t_control`` if finite, else ``t[0]`` (or the ``t_start`` argument);
  metrics look only at samples ``t >= t_start``.
- ``convergence_time``: time, relative to ``t_start``, of the first sample after which
  ``||e||`` stays below ``threshold`` up to the end of the run (None if the last sample is
  not below it).
- ``reaching_band``: ``max(5 % of ||e(t_start)||, 99th percentile of ||e|| over the last
  half of the run)``, the band the error settles in (under sensor noise the fixed
  ``threshold`` may lie below it); ``reaching_time``: time, relative to ``t_start``, when
  ``||e||`` first enters that band (None if never).
- ``steady_state_window = [t_ss, t_end]``: ``t_ss = t_start + convergence_time`` if the run
  converged, else ``t_start + settle_fraction * (t_end - t_start)``; the transient is
  ``[t_start, t_ss)``.
- Force metrics use the force each robot applies from ``t[k]`` to the next step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from coopmanip.estimation.verdict import estimation_diagnosis, estimation_verdict
from coopmanip.results import RunResult, to_jsonable

__all__ = ["compute_metrics", "metrics_table"]


def _f(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _median_max(values: np.ndarray) -> dict[str, float | None]:
    """Median and max over robots; a NaN for any robot (no estimate) gives None."""
    values = np.asarray(values, dtype=float)
    return {"median": _f(np.median(values)), "max": _f(np.max(values))}


def _spread(values: np.ndarray) -> float | None:
    """``(max - min) / mean`` among robots."""
    values = np.asarray(values, dtype=float)
    mean = np.mean(values)
    if not np.isfinite(mean) or mean == 0:
        return None
    return _f((np.max(values) - np.min(values)) / abs(mean))


def compute_metrics(
    run: RunResult,
    *,
    threshold: float = 1e-3,
    t_start: float | None = None,
    settle_fraction: float = 0.5,
) -> dict[str, Any]:
    """Metrics of ``run``; see the module docstring for the definitions.

    Keys: ``t_start``, ``t_end``, ``threshold``, ``settle_fraction``, ``n``, ``converged``,
    ``convergence_time`` (s, relative to ``t_start``), ``steady_state_window`` ([t_ss, t_end]),
    ``e0_norm`` (``||e(t_start)||``), ``final_error``, ``ss_max_error``, ``ss_rms_error``,
    ``ss_max_abs_error_components`` ([v_x, v_y, omega]), ``ss_max_force_per_robot`` (n
    values, max ``||f_i||``), ``ss_max_force``, ``ss_max_force_component`` (max of
    ``|f_ix|``, ``|f_iy|``), ``ss_max_torque`` (max ``|tau_i|``), ``transient_max_force``
    (max ``||f_i||`` over ``[t_start, t_ss)``, None if empty) and, if estimator outputs are
    present, ``estimation`` (see :func:`_estimation_metrics`).
    """
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive number, got {threshold!r}")
    if not 0.0 <= settle_fraction <= 1.0:
        raise ValueError(f"settle_fraction must be in [0, 1], got {settle_fraction!r}")
    t = np.asarray(run.t, dtype=float)
    K = t.shape[0]
    t_start, tol, k0 = _control_window(run, t, t_start)
    t_end = float(t[-1])

    e = np.asarray(run.e, dtype=float)
    # (the norms only where the metrics read them, from k0 on: a row's norm is the same)
    e_norm = np.full(K, np.nan)
    e_norm[k0:] = np.linalg.norm(e[k0:], axis=1)
    below = e_norm[k0:] < threshold  # NaN counts as not below
    converged = bool(below[-1])
    if converged:
        above = np.flatnonzero(~below)
        k_ss = k0 + (int(above[-1]) + 1 if above.size else 0)
        convergence_time = float(t[k_ss]) - t_start
        t_ss = float(t[k_ss])
    else:
        convergence_time = None
        t_ss = t_start + settle_fraction * (t_end - t_start)
        k_ss = min(int(np.searchsorted(t, t_ss - tol, side="left")), K - 1)
    ss = slice(k_ss, K)
    transient = slice(k0, k_ss)

    forces = np.asarray(run.forces, dtype=float)
    f_norm = np.full(forces.shape[:2], np.nan)  # (K, n), from k0 on (ss, transient)
    f_norm[k0:] = np.linalg.norm(forces[k0:], axis=-1)
    ss_force_per_robot = np.max(f_norm[ss], axis=0)
    e_ss = e_norm[ss]

    out: dict[str, Any] = {
        "t_start": t_start,
        "t_end": t_end,
        "threshold": float(threshold),
        "settle_fraction": float(settle_fraction),
        "n": int(run.n),
        "converged": converged,
        "convergence_time": convergence_time,
        "steady_state_window": [t_ss, t_end],
        "e0_norm": _f(e_norm[k0]),
        "final_error": _f(e_norm[-1]),
        "ss_max_error": _f(np.max(e_ss)),
        "ss_rms_error": _f(np.sqrt(np.mean(e_ss**2))),
        "ss_max_abs_error_components": [_f(v) for v in np.max(np.abs(e[ss]), axis=0)],
        "ss_max_force_per_robot": [_f(v) for v in ss_force_per_robot],
        "ss_max_force": _f(np.max(ss_force_per_robot)),
        "ss_max_force_component": _f(np.max(np.abs(forces[ss]))),
        "ss_max_torque": _f(np.max(np.abs(np.asarray(run.torques, dtype=float)[ss]))),
        "transient_max_force": (
            _f(np.max(f_norm[transient])) if k_ss > k0 else None  # empty transient
        ),
    }
    out["reaching_band"], out["reaching_time"] = _reaching(t, e_norm, k0, t_start, t_end)
    estimation = _estimation_metrics(run, ss)
    if estimation is not None:
        out["estimation"] = estimation
    return to_jsonable(out)


def _control_window(
    run: RunResult, t: np.ndarray, t_start: float | None
) -> tuple[float, float, int]:
    """(t_start s, time tolerance s, first sample index) of the metrics window: from the
    control start (or ``t[0]``) unless ``t_start`` is given."""
    K = t.shape[0]
    if K == 0:
        raise ValueError("the run has no samples")
    t_end = float(t[-1])
    if t_start is None:
        tc = run.control_start
        t_start = tc if tc is not None else float(t[0])
        if tc is not None and tc > t_end:  # the run ended before control started
            t_start = float(t[0])
    t_start = float(t_start)
    if not math.isfinite(t_start):
        raise ValueError(f"t_start must be finite, got {t_start!r}")
    # a control start logged a hair after its sample (float accumulation) selects that sample
    tol = 1e-6 * float(np.median(np.diff(t))) if K > 1 else 0.0
    if t_start > t_end + tol:
        raise ValueError(f"t_start = {t_start} s is after the end of the run ({t_end} s)")
    t_start = max(t_start, float(t[0]))
    k0 = int(np.searchsorted(t, t_start - tol, side="left"))
    return t_start, tol, k0


def _reaching(
    t: np.ndarray, e_norm: np.ndarray, k0: int, t_start: float, t_end: float
) -> tuple[float | None, float | None]:
    """(band, reaching time s): when ||e|| first enters the band it settles in, relative
    to ``t_start`` (None when undefined)."""
    # meaningful under noise, where the fixed threshold may sit below the noise floor
    e_ctrl = e_norm[k0:]
    late_vals = e_ctrl[t[k0:] >= t_start + 0.5 * (t_end - t_start)]
    band = None
    reaching_time = None
    if e_ctrl.size and np.isfinite(e_ctrl[0]) and late_vals.size:
        q99 = float(np.quantile(late_vals, 0.99)) if np.all(np.isfinite(late_vals)) else None
        if q99 is not None:
            band = max(0.05 * float(e_ctrl[0]), q99)
            inside = np.flatnonzero(e_ctrl <= band)
            reaching_time = float(t[k0 + inside[0]]) - t_start if inside.size else None
    return band, reaching_time


def _estimation_metrics(run: RunResult, ss: slice) -> dict[str, Any] | None:
    """Accuracy of the estimator outputs, at the last sample unless said otherwise.

    - ``mass_rel_error`` / ``inertia_rel_error``: ``|m_hat_i - m| / m`` (``J`` alike),
      ``{"median", "max"}`` over robots; ``mass_spread`` / ``inertia_spread``:
      ``(max - min) / mean`` of the robots' estimates.
    - ``z_C_error`` / ``z_i_error``: ``||z_hat - z||`` [m], median/max over robots.
    - ``v_C_error`` [m/s] / ``omega_error`` [rad/s]: final error, median/max over robots;
      ``v_C_ss_rms_error`` / ``omega_ss_rms_error``: RMS over the steady-state window.
    - ``phase_end_times``: for each phase value k present, the first time every robot's
      phase is ``>= k`` (i.e. when the whole team has left phase k - 1), None if never.

    A robot without an estimate (NaN) makes the median/max None.
    """
    if not run.has_estimates and run.phase is None:
        return None
    out: dict[str, Any] = {"t_eval": float(run.t[-1])}
    m, J = float(run.mass), float(run.inertia)
    if run.m_hat is not None:
        m_hat = np.asarray(run.m_hat, dtype=float)[-1]
        out["mass_rel_error"] = _median_max(np.abs(m_hat - m) / m)
        out["mass_spread"] = _spread(m_hat)
    if run.J_hat is not None:
        J_hat = np.asarray(run.J_hat, dtype=float)[-1]
        out["inertia_rel_error"] = _median_max(np.abs(J_hat - J) / J)
        out["inertia_spread"] = _spread(J_hat)
    if run.z_C_hat is not None:
        err = np.linalg.norm(np.asarray(run.z_C_hat, float)[-1] - run.z_C_true[-1], axis=-1)
        out["z_C_error"] = _median_max(err)
    if run.z_i_hat is not None:
        err = np.linalg.norm(np.asarray(run.z_i_hat, float)[-1] - run.z_i_true[-1], axis=-1)
        out["z_i_error"] = _median_max(err)
    # the twist errors over the steady-state window only (it ends at the last sample)
    if run.v_C_hat is not None:
        err = np.linalg.norm(
            np.asarray(run.v_C_hat, float)[ss] - np.asarray(run.v_C, float)[ss, None, :], axis=-1
        )  # (K_ss, n)
        out["v_C_error"] = _median_max(err[-1])
        out["v_C_ss_rms_error"] = _median_max(np.sqrt(np.mean(err**2, axis=0)))
    if run.omega_hat is not None:
        err = np.abs(np.asarray(run.omega_hat, float)[ss] - np.asarray(run.omega, float)[ss, None])
        out["omega_error"] = _median_max(err[-1])
        out["omega_ss_rms_error"] = _median_max(np.sqrt(np.mean(err**2, axis=0)))
    if run.phase is not None:
        phase = np.asarray(run.phase)
        team_phase = phase.min(axis=1)
        times: dict[str, float | None] = {}
        for k in np.unique(phase):
            reached = np.flatnonzero(team_phase >= k)
            times[str(int(k))] = float(run.t[reached[0]]) if reached.size else None
        out["phase_end_times"] = times
    out["diagnosis"] = estimation_diagnosis(run)
    ok, reason, control_ran = estimation_verdict(run)
    out["ok"] = ok
    out["reason"] = reason
    if control_ran is not None:  # (failed by the simulation's truth: no robot stopped)
        out["control_ran"] = control_ran
    gain = run.extras.get("est_gain") if run.extras else None
    if gain is not None:
        out["excitation_gain"] = _f(np.median(np.asarray(gain, dtype=float)[-1]))
    return out


_UNITS = {
    "t_start": "s",
    "t_end": "s",
    "convergence_time": "s",
    "reaching_time": "s",
    "reaching_band": "SI",
    "steady_state_window": "s",
    "e0_norm": "SI",
    "final_error": "SI",
    "threshold": "SI",
    "ss_max_error": "SI",
    "ss_rms_error": "SI",
    "ss_max_abs_error_components": "m/s, m/s, rad/s",
    "ss_max_force_per_robot": "N",
    "ss_max_force": "N",
    "ss_max_force_component": "N",
    "ss_max_torque": "N m",
    "transient_max_force": "N",
    "estimation.t_eval": "s",
    "estimation.z_C_error": "m",
    "estimation.z_i_error": "m",
    "estimation.v_C_error": "m/s",
    "estimation.v_C_ss_rms_error": "m/s",
    "estimation.omega_error": "rad/s",
    "estimation.omega_ss_rms_error": "rad/s",
    "estimation.phase_end_times": "s",
}


def _fmt_value(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "n/a" if not math.isfinite(value) else f"{value:.4g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_fmt_value(v) for v in value) + "]"
    return str(value)


def _flatten(metrics: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            rows.extend(_flatten(value, name + "."))
        else:
            rows.append((name, value))
    return rows


def _unit(name: str) -> str:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):  # longest known prefix
        unit = _UNITS.get(".".join(parts[:i]))
        if unit is not None:
            return unit
    return ""


def metrics_table(metrics: Mapping[str, Any]) -> str:
    """Markdown table ``| metric | value | unit |`` of a :func:`compute_metrics` dict
    (nested dicts flattened with dots, floats to 4 significant digits, None as n/a)."""
    lines = ["| metric | value | unit |", "|---|---|---|"]
    for name, value in _flatten(metrics):
        lines.append(f"| {name} | {_fmt_value(value)} | {_unit(name)} |")
    return "\n".join(lines) + "\n"
