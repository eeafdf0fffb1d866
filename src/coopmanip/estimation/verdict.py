"""A run's estimation verdict, ``metrics.json``'s ``estimation.ok``, ``reason`` and
``diagnosis``: from the robots' own flags (``est_diag``) and the numbers behind them
(``est_info``), and, for a simulated run, from the load's true motion, which the robots
cannot see: a Step 1 that failed because the excitation spun the load too fast, and a
schedule that passed every check while the load spun faster than the robots sample it.
A failed Step 1 also names the sensor noise that would pass it."""

from __future__ import annotations

import math

import numpy as np

from coopmanip.results import RunResult

__all__ = [
    "STEP1_SIGMA_MARGIN", "STEP1_TURN_PER_STEP", "estimation_diagnosis", "estimation_spin",
    "estimation_status", "estimation_verdict",
]  # fmt: skip


def _team_flags(run: RunResult) -> int:
    flags = run.extras.get("est_diag") if run.extras else None
    if flags is None:
        return 0
    return int(np.bitwise_or.reduce(np.asarray(flags)[-1].astype(np.int64)))


#: a load that turns more than this per control step spins too fast for robots that
#: sample it once a step, rad: in Step 1 for the edges' fit (their sampled relative
#: velocities turn as fast), and for the estimates of the whole schedule. Measured: 300
#: robots on paper-n10's ring fit their edge lengths to 1.6 % at 0.025 rad per step, and
#: fitted none of a third of them at 0.57
STEP1_TURN_PER_STEP = 0.1


def _too_fast(run: RunResult, before: int) -> tuple[float, float, int] | None:
    """``(peak |omega| in rad/s, the same in rad per control step, its sample)`` of the
    simulated load over the samples where the team is in a phase below ``before`` (1: Step
    1; 4: the whole schedule), when it turned more than :data:`STEP1_TURN_PER_STEP` rad per
    control step there; else None."""
    if run.phase is None or run.omega is None or run.dt is None:
        return None
    during = np.asarray(run.phase).min(axis=1) < before
    rates = np.where(during, np.abs(np.asarray(run.omega, dtype=float)), 0.0)
    if not during.any() or not np.isfinite(rates).all():
        return None
    k = int(np.argmax(rates))
    peak = float(rates[k])
    per_step = peak * run.dt
    return (peak, per_step, k) if per_step > STEP1_TURN_PER_STEP else None


def _probe_gain(run: RunResult) -> str:
    """``"; the probe's excitation gain: g"`` (the team's median at the end), or empty."""
    gain = run.extras.get("est_gain") if run.extras else None
    if gain is None:
        return ""
    return f"; the probe's excitation gain: {float(np.median(np.asarray(gain)[-1])):.3g}"


def _step1_spin(run: RunResult) -> str:
    """For a failed Step 1: what the simulated load's true rotation rate says, when the
    excitation spun it too fast for the fit (empty otherwise). The robots cannot tell this
    (too fast and too weak look alike to the edges' fit); the simulation's truth can."""
    fast = _too_fast(run, 1)
    if fast is None:
        return ""
    peak, per_step, _ = fast
    return (
        f"; the simulated load did turn, at up to {peak:.3g} rad/s ({per_step:.2g} rad "
        "per control step): too fast for the fit, so Step 1's excitation is too strong for "
        "this team (lower estimator.torque, which acts per robot, or estimator.gain_max, "
        f"which bounds the probe's gain{_probe_gain(run)})"
    )


#: the share of the sensor noise at which the weakest edge meets Step 1's check that a
#: Step 1 failure suggests (a margin below the value at which it just meets it)
STEP1_SIGMA_MARGIN = 0.9


def _scenario_sigma(run: RunResult) -> float | None:
    """``sensors.sigma`` (m/s) of the run's scenario text, if it has a positive one."""
    if not run.scenario_text:
        return None
    import tomllib

    try:
        sensors = tomllib.loads(run.scenario_text).get("sensors", {})
    except tomllib.TOMLDecodeError:
        return None
    sigma = sensors.get("sigma") if isinstance(sensors, dict) else None
    if isinstance(sigma, bool) or not isinstance(sigma, int | float) or not sigma > 0.0:
        return None
    return float(sigma)


def _step1_noise_remedy(run: RunResult, value: float, need: float) -> str:
    """For Step 1 failed on a finite predicted error: the sensor noise that would meet the
    check (empty otherwise). Both parts of the predicted error, the edge's length and its
    direction, scale with ``sigma`` (``estimation/edges.py::_fit_edge``); measured on a
    line of 100 robots of paper-n10: 0.119 at 0.2 m/s, 0.102 at 0.17 (0.101 predicted)."""
    sigma = _scenario_sigma(run)
    if sigma is None or not (np.isfinite(value) and np.isfinite(need) and value > need > 0.0):
        return ""
    lower = STEP1_SIGMA_MARGIN * sigma * need / value
    return (
        f"; that error scales with the sensor noise: sensors.sigma <= about {lower:.2g} m/s "
        f"(now {sigma:g}) would meet the check, as would longer edges (its direction's "
        "error falls as 1 / |z_ij|)"
    )


def estimation_status(run: RunResult) -> tuple[bool | None, str]:
    """``(ok, reason)`` of a run's estimation, as recorded in ``metrics.json``.

    ``ok`` is True when every robot finished the schedule (phase 4) and no step failed;
    False when a step failed (``reason`` names the first one, the quantity it measures, the
    signal the team saw, the weakest robot's, and the signal it needed), an estimate is
    missing, or the simulated load spun too fast for the robots (:func:`estimation_spin`);
    None when the run ended before the schedule did without any step failing (``reason``
    says so): the estimation did not fail, it was not finished, and no control ran on it.
    """
    ok, reason, _ = estimation_verdict(run)
    return ok, reason


def estimation_verdict(run: RunResult) -> tuple[bool | None, str, bool | None]:
    """:func:`estimation_status` and ``control_ran``: for an estimation that only the
    simulation's truth failed (:func:`estimation_spin`; no robot stopped), whether the
    controller ran on its estimates; None otherwise."""
    from coopmanip.estimation.layout import DIAG_NO_ROTATION, DIAG_STEP, DIAG_TEXT, INFO_TEXT

    flags = _team_flags(run)
    if flags:
        bit = min(b for b in DIAG_TEXT if flags & b)  # the earliest step is the cause
        step = DIAG_STEP[bit]
        text = DIAG_TEXT[bit]
        info = run.extras.get("est_info")
        value = need_max = math.nan
        if info is not None:
            info = np.asarray(info, dtype=float)[-1]  # (n, 8)
            sig = info[:, 2 * (step - 1)]
            need = info[:, 2 * (step - 1) + 1]
            what, unit, team, test = INFO_TEXT[step]
            u = f" {unit}" if unit else ""
            if np.any(~np.isnan(sig)):
                value = float(np.nanmax(sig) if team == "max" else np.nanmin(sig))
                need_max = float(np.nanmax(need))
                need_text = f"needed {test} {need_max:.3g}{u}"
                if np.isfinite(value):
                    text += f" ({what}: {value:.3g}{u}, {need_text})"
                else:  # Step 1: a robot with an edge whose fit gave no length
                    bad = int(np.sum(~np.isfinite(sig)))
                    text += f" ({what}: not obtained by {bad} of {sig.size} robots; {need_text})"
        if step == 1:
            spin = _step1_spin(run)
            if not spin and bit == DIAG_NO_ROTATION:
                spin = _step1_noise_remedy(run, value, need_max)
            text += spin
        return False, text, None
    if run.phase is not None:
        last = np.asarray(run.phase)[-1]
        if np.any(last < 4):
            step = int(last.min()) + 1
            why = (
                f"the run ended at t = {float(run.t[-1]):g} s, before the estimation schedule "
                f"finished (the team was in Step {step})"
            )
            return None, why, None
    for name in ("m_hat", "J_hat"):
        v = getattr(run, name)
        if v is not None and not np.all(np.isfinite(np.asarray(v, dtype=float)[-1])):
            return False, f"the estimator published no {name} (NaN)", None
    spin = estimation_spin(run)
    if spin:
        tc = run.control_start
        return False, spin, bool(tc is None or tc < float(run.t[-1]))
    return True, "", None


def estimation_spin(run: RunResult) -> str:
    """For a schedule that finished with no step failed: why its estimates are not to be
    trusted when the simulated load turned more than :data:`STEP1_TURN_PER_STEP` rad per
    control step during it (empty otherwise). The robots sample the load once a step, so
    they cannot follow such a spin, and they cannot tell either; the simulation's truth
    can (a 3.6 x 2.4 cm load at paper-n4's excitation: 84,000 rad/s, J off by 48 %)."""
    fast = _too_fast(run, 4)
    if fast is None:
        return ""
    peak, per_step, k = fast
    step = int(np.asarray(run.phase)[k].min()) + 1
    return (
        f"the simulated load spun at up to {peak:.3g} rad/s ({per_step:.2g} rad per "
        f"control step) at t = {float(run.t[k]):.4g} s, in Step {step}: more than "
        f"{STEP1_TURN_PER_STEP:g} rad per step, faster than robots that sample it once a "
        "step can follow, so the estimates are not to be trusted (the robots cannot tell; "
        "the simulation's truth can). The excitation is too strong for this load: "
        f"estimator.torque acts per robot, estimator.gain_max bounds the probe's gain"
        f"{_probe_gain(run)}"
    )


def estimation_diagnosis(run: RunResult) -> list[str]:
    """Plain-language problems the robots' estimators flagged (empty when all is well).

    Decoded from the per-robot flags ``est_diag`` (``coopmanip.estimation.layout.DIAG_*``)
    at the last sample, e.g. ``"robots 0-3: no rotation seen in Step 1: ..."``.
    """
    flags = run.extras.get("est_diag") if run.extras else None
    if flags is None:
        return []
    from coopmanip.estimation.layout import DIAG_TEXT

    last = np.asarray(flags)[-1].astype(np.int64)
    msgs = []
    for bit, text in DIAG_TEXT.items():
        who = np.flatnonzero(last & bit)
        if who.size:
            ids = ", ".join(str(int(i)) for i in who[:8]) + (", ..." if who.size > 8 else "")
            msgs.append(f"robots {ids}: {text}")
    info = run.extras.get("est_info")
    if not last.any() and info is not None:
        from coopmanip.estimation.layout import STEP1_REL_NEEDED, STEP1_REL_WARN

        eps = np.asarray(info, dtype=float)[-1, :, 0]
        if np.any(np.isfinite(eps)) and STEP1_REL_WARN < np.nanmax(eps) <= STEP1_REL_NEEDED:
            msgs.append(
                f"Step 1: predicted relative error of the weakest edge vector "
                f"{np.nanmax(eps):.3g} (> {STEP1_REL_WARN:g}): the schedule or the edges are "
                "short for this sensor noise; expect degraded estimates (a longer estimator.t1 "
                "sharpens the edge lengths, not the directions of short edges)"
            )
    return msgs


# ----------------------------------------------------------------------------------------
# markdown
# ----------------------------------------------------------------------------------------
