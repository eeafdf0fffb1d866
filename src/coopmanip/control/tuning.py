"""Tuning of the robust gain rho for a scenario (Sec. IV-C, ``coopmanip tune``): what it
needs of the scenario (:class:`TuneProblem`), an estimate of ``zeta_bar`` and
:func:`tune`, which combines the bound (13) (:mod:`coopmanip.control.bounds`) with a
Monte Carlo bound on G-hat (:mod:`coopmanip.control.montecarlo`).

The names of :mod:`coopmanip.control.ghat` (G-hat of eq. 11), of
:mod:`coopmanip.control.bounds` and of :mod:`coopmanip.control.montecarlo` are
re-exported here: this module is the API of Sec. IV-C.

``zeta`` and ``zeta_bar``: the proof bounds ``|zeta_dot|``, the *rate* of the twist
estimation error, while Sec. IV-C calls ``zeta_bar`` a bound on the error itself (units
would not match rho's). Here ``zeta_bar`` is a bound on ``|zeta_dot|`` (units of x-dot,
like rho); see :func:`zeta_bar_estimate` for the default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from coopmanip.control.bounds import (
    lyapunov_rate,
    reaching_time,
    rho_bound,
    rho_bound_from_stats,
    rho_bound_printed,
    rho_constant,
    rho_time_varying,
)
from coopmanip.control.ghat import (
    force_matrices,
    g_hat,
    g_hat_batch,
    g_hat_eq11,
    g_hat_from_run,
    g_stats,
)
from coopmanip.control.montecarlo import (
    PAPER_SENSOR_SIGMA,
    PAPER_SIGMAS,
    Geometry,
    GStats,
    Sigmas,
    default_sigmas,
    g_bar_monte_carlo,
    geometry_from_load,
    sample_estimates,
)
from coopmanip.errors import CoopmanipError

__all__ = [
    "GStats",
    "Geometry",
    "PAPER_SENSOR_SIGMA",
    "PAPER_SIGMAS",
    "Sigmas",
    "TuneProblem",
    "TuneReport",
    "force_matrices",
    "g_bar_monte_carlo",
    "g_hat",
    "g_hat_batch",
    "g_hat_eq11",
    "g_hat_from_run",
    "default_sigmas",
    "g_stats",
    "sample_estimates",
    "geometry_from_load",
    "lyapunov_rate",
    "reaching_time",
    "rho_bound",
    "rho_bound_from_stats",
    "rho_bound_printed",
    "rho_constant",
    "rho_time_varying",
    "tune",
    "zeta_bar_estimate",
]


@dataclass(frozen=True)
class TuneProblem:
    """What tuning needs of a scenario, as plain values (SI; the caller reads the scenario,
    e.g. :func:`coopmanip.runner.tune_problem`).

    ``geometry``: truth and nominal estimates (:func:`geometry_from_load`); ``reference``:
    the desired twist (a :mod:`coopmanip.sim.reference` reference, ``evaluate(t)`` ->
    ``(x^d, xdot^d)``); ``window``: ``(t_control, duration)`` s, where rho acts; ``x0``: the
    load's initial twist ``[v_Cx, v_Cy, omega]``; ``dt``: control step, s. Controller:
    ``controller_type``, ``rho``, ``rho_xd``, ``force_limit`` (N, 0 = none),
    ``twist_source`` (``"sensors"`` or ``"exact"``), ``xhat_tau`` (s). ``estimator``: the
    estimator runs; ``sensor_sigma`` (m/s) and ``sensor_period_steps``: the velocity sensors.
    """

    name: str
    geometry: Geometry
    reference: Any
    window: tuple[float, float]
    x0: np.ndarray
    dt: float
    controller_type: str
    rho: float
    rho_xd: float
    force_limit: float
    twist_source: str
    xhat_tau: float
    estimator: bool
    sensor_sigma: float
    sensor_period_steps: int


def zeta_bar_estimate(
    p: TuneProblem,
    sigmas: Sigmas | None = None,
    *,
    factor: float = 1.0,
) -> tuple[float, str]:
    """A documented estimate of ``zeta_bar``, a bound on ``|zeta_dot|`` (x-dot units), and
    a one-line explanation.

    Two contributions, added:

    - **noise** (``sensor_sigma > 0`` and the twist comes from sensors: estimator on or
      ``twist_source = "sensors"``): the team's twist error is taken as that of
      the least-squares twist from all n measured contact velocities, per component std
      ``s_v = sigma sqrt(1/n + |z_C|^2/S)`` for ``v_C`` and ``s_w = sigma/sqrt(S)`` for
      omega (the team average of the robots' own estimates, as in docs/paper-notes.md,
      "Twist noise model"). After the
      law's low-pass (``xhat_tau = tau``, sampled every ``T = sensor_period_steps dt``;
      ``a = T/(tau + T)``) the error is AR(1) with rms increment
      ``a s sqrt(2/(2 - a))`` per sample, so ``|zeta_dot|_rms = factor a s sqrt(2/(2-a)) / T``
      with ``s = |(s_v, s_v, s_w)|``. White noise has no finite pointwise bound on its
      derivative: this rms figure (``factor`` = 1) is a practical value, not a guarantee.
    - **z_C error** (the twist from sensors with a wrong ``z_C``): ``v_C_hat`` is off by
      ``omega (z_C - z_C_hat)^perp``, whose rate is at most
      ``|dz_C| (max|omega_dot^d| + max|omega^d|^2)`` over the control window;
      ``|dz_C|`` = nominal error, plus ``|sigma(z_C)|`` when the estimator runs.

    With the oracle twist (``twist_source = "exact"``, estimator off) zeta = 0.
    """
    geometry = p.geometry
    est = p.estimator
    if sigmas is None:
        sigmas = default_sigmas(est, p.sensor_sigma)
    sensors_twist = est or p.twist_source == "sensors"
    if not sensors_twist:
        return 0.0, "0 (oracle twist: x_hat = x)"
    sigma = float(p.sensor_sigma)
    nom = geometry.nominal()
    parts: list[str] = []
    noise = 0.0
    if sigma > 0.0:
        n = geometry.n
        S = float(np.sum(np.asarray(geometry.z_i) ** 2))
        zc2 = float(np.sum(np.asarray(geometry.z_C) ** 2))
        s_v = sigma * math.sqrt(1.0 / n + zc2 / S)
        s_w = sigma / math.sqrt(S)
        s_x = math.sqrt(2 * s_v**2 + s_w**2)
        T = int(p.sensor_period_steps) * float(p.dt)
        tau = float(p.xhat_tau)
        a = T / (tau + T)
        noise = factor * a * s_x * math.sqrt(2.0 / (2.0 - a)) / T
        parts.append(
            f"noise {noise:.3g} (rms rate of the team twist error, sigma = {sigma:g} m/s, "
            f"xhat_tau = {tau:g} s)"
        )
    dz = float(np.linalg.norm(np.asarray(nom["z_C_hat"]) - np.asarray(geometry.z_C)))
    if est:
        dz += float(np.linalg.norm(sigmas.z_C))
    geom = 0.0
    if dz > 0.0:
        t0, t1 = p.window
        tt = np.linspace(t0, t1, max(2, min(200_001, int((t1 - t0) / float(p.dt)) + 1)))
        x, xd = p.reference.evaluate(tt)
        geom = dz * (float(np.max(np.abs(xd[:, 2]))) + float(np.max(x[:, 2] ** 2)))
        parts.append(f"z_C error {geom:.3g} (|dz_C| = {dz:.3g} m)")
    total = noise + geom
    return total, (" + ".join(parts) if parts else "0 (noise-free sensors, exact z_C)")


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf"
    return "0" if abs(x) < 1e-12 else f"{x:.4g}"  # round-off of an exact G = I


def _ceil(x: float, digits: int = 3) -> float:
    """Round ``x`` up to ``digits`` significant digits (a written rho stays above a bound)."""
    if not math.isfinite(x) or x <= 0.0:
        return x
    r = float(f"{x:.{digits}g}")
    if r < x:
        r = float(f"{r + 10.0 ** (math.floor(math.log10(x)) - digits + 1):.{digits}g}")
    return r


@dataclass(frozen=True)
class TuneReport:
    """What :func:`tune` found. Gains in x-dot units (m/s^2, rad/s^2), times in s.

    ``g_bar`` = max |G-hat| (as Sec. IV-C), ``g_min`` = min lambda_min(sym G-hat),
    ``i_minus_g`` = max |I - G-hat| (Monte Carlo over the estimates); ``zeta_bar`` bounds
    ``|zeta_dot|``; ``xd_bar`` bounds ``|xd_dot^d|`` on the control window.
    ``rho_paper``: Sec. IV-C's constant rule as printed (with ``g_bar``); ``rho_bound``:
    the sufficient bound for a constant rho (module docstring); ``rho_bound_printed``: eq.
    (13) as printed (worst Monte Carlo sample); ``rho``: the recommended constant gain,
    ``max(rho_paper, rho_bound + epsilon)`` rounded up; ``(rho_c0, rho_c1)``: the time-varying
    rule; ``rho_required``: the least ``controller.rho`` that satisfies the sufficient bound
    with the scenario's ``controller.rho_xd``. ``e0``: ``|x^d(t_control) - x(0)|``;
    ``t_C`` / ``t_C_current``: eq. (14) with ``rho`` / the scenario's ``controller.rho``;
    ``t_C_guaranteed``: ``e0 / (g_min rho - i_minus_g xd_bar - zeta_bar)`` (the reaching time
    the sufficient analysis guarantees; ``t_C_guaranteed_current`` the same for the
    scenario's ``rho(t)``; inf if it is not above the bound). ``f_peak``: an
    upper bound of a robot's force with ``rho`` (nominal estimates). ``ok``: the scenario's
    gain satisfies the sufficient bound; ``message`` says so in words.
    """

    scenario: str
    controller_type: str
    n: int
    estimates: str
    samples: int
    seed: int
    quantile: float
    g_bar: float
    g_min: float
    i_minus_g: float
    g_nominal: np.ndarray
    zeta_bar: float
    zeta_source: str
    xd_bar: float
    window: tuple[float, float]
    epsilon: float
    rho_paper: float
    rho_bound: float
    rho_bound_printed: float
    rho: float
    rho_c0: float
    rho_c1: float
    rho_current: float
    rho_xd_current: float
    rho_required: float
    e0: float
    t_C: float
    t_C_current: float
    t_C_guaranteed: float
    t_C_guaranteed_current: float
    f_peak: float
    force_limit: float
    ok: bool
    message: str

    def to_overrides(self, *, time_varying: bool = False) -> list[str]:
        """``--set`` overrides applying the tuned gain: ``["controller.rho=..."]`` (constant
        rule), or ``controller.rho`` and ``controller.rho_xd`` for the time-varying one.
        Raises :class:`coopmanip.errors.CoopmanipError` (a ValueError) when no finite gain
        satisfies the bound."""
        if time_varying:
            if not (math.isfinite(self.rho_c0) and math.isfinite(self.rho_c1)):
                raise CoopmanipError(self._no_gain())
            return [f"controller.rho={self.rho_c0!r}", f"controller.rho_xd={self.rho_c1!r}"]
        if not math.isfinite(self.rho):
            raise CoopmanipError(self._no_gain())
        return [f"controller.rho={self.rho!r}"]

    def _no_gain(self) -> str:
        return (
            f"no finite rho satisfies the bound: lambda_min(sym G-hat) = {self.g_min:.3g} <= 0 "
            "for some estimates (the estimation errors are too large)"
        )

    def summary(self) -> str:
        """The report as text (what ``coopmanip tune`` prints)."""
        t0, t1 = self.window
        lines = [
            f"scenario {self.scenario!r}: n = {self.n}, controller.type = "
            f"{self.controller_type!r}, estimates: {self.estimates}",
            f"G-hat (eq. 11, {self.samples} Monte Carlo sample(s), seed {self.seed}, "
            f"quantile {self.quantile:g}):",
            f"  g_bar = max |G-hat|            = {_fmt(self.g_bar)}",
            f"  min lambda_min(sym G-hat)      = {_fmt(self.g_min)}",
            f"  max |I - G-hat|                = {_fmt(self.i_minus_g)}",
            f"zeta_bar (bound on |zeta_dot|)   = {_fmt(self.zeta_bar)}  [{self.zeta_source}]",
            f"xd_bar (bound on |xd_dot^d| over [{t0:g}, {t1:g}] s) = {_fmt(self.xd_bar)}",
            f"rho, Sec. IV-C rule xd/g + xd + zeta/g + eps (eps = {self.epsilon:g}) "
            f"= {_fmt(self.rho_paper)}",
            f"rho bound, eq. (13) as printed   = {_fmt(self.rho_bound_printed)}",
            f"rho bound, sufficient (|I-G| xd + zeta)/lambda_min = {_fmt(self.rho_bound)}",
            f"rho recommended                  = {_fmt(self.rho)}   "
            f"(time-varying: rho = {_fmt(self.rho_c0)}, rho_xd = {_fmt(self.rho_c1)})",
            f"|e_0| = |x^d(t_control) - x(0)| = {self.e0:.4g}",
            f"t_C = |e_0|/rho (eq. 14)          = {_fmt(self.t_C)} s with rho = "
            f"{_fmt(self.rho)}, {_fmt(self.t_C_current)} s with controller.rho = "
            f"{self.rho_current:g}",
            f"reaching time, sufficient bound  = {_fmt(self.t_C_guaranteed)} s with rho = "
            f"{_fmt(self.rho)}, {_fmt(self.t_C_guaranteed_current)} s with controller.rho = "
            f"{self.rho_current:g}",
            f"peak force per robot with the recommended rho <= {_fmt(self.f_peak)} N",
            ("OK: " if self.ok else "BELOW THE BOUND: ") + self.message,
        ]
        return "\n".join(lines) + "\n"


def tune(
    problem: TuneProblem,
    *,
    samples: int = 2000,
    seed: int = 0,
    epsilon: float = 0.05,
    zeta_bar: float | None = None,
    sigmas: Sigmas | None = None,
    quantile: float = 1.0,
) -> TuneReport:
    """Tune rho for a scenario's :class:`TuneProblem` (Sec. IV-C) and check its ``rho``.

    ``sigmas``: the estimates' spread for the Monte Carlo (default :func:`default_sigmas`:
    Sec. V's intervals scaled by ``sensor_sigma / 0.2`` when the estimator runs; none when
    it does not, since the robots' knowledge is then fixed: exact, or
    ``controller.knowledge``). ``zeta_bar``: a bound on ``|zeta_dot|``
    (default :func:`zeta_bar_estimate`). ``xd_bar``: :func:`coopmanip.sim.reference.
    bound_xdot` over ``problem.window``. ``e_0 = x^d(t_control) - x(0)`` (the load's
    initial twist; with the estimator the twist at ``t_control`` is not known in advance).
    """
    from coopmanip.sim.reference import bound_xdot

    if epsilon < 0.0:
        raise ValueError(f"epsilon must be >= 0, got {epsilon!r}")
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples!r}")
    geometry = problem.geometry
    if sigmas is None:
        sigmas = default_sigmas(problem.estimator, problem.sensor_sigma)
    stats = g_bar_monte_carlo(geometry, sigmas, samples, seed, quantile)
    if zeta_bar is not None and zeta_bar < 0.0:
        raise ValueError(f"zeta_bar must be >= 0, got {zeta_bar!r}")
    zb, zsrc = (
        zeta_bar_estimate(problem, sigmas) if zeta_bar is None else (float(zeta_bar), "given")
    )
    xd_bar = float(bound_xdot(problem.reference, *problem.window))
    return _report(problem, stats, sigmas, (zb, zsrc), xd_bar, epsilon, seed)


def _report(
    problem: TuneProblem,
    stats: GStats,
    sigmas: Sigmas,
    zeta: tuple[float, str],
    xd_bar: float,
    epsilon: float,
    seed: int,
) -> TuneReport:
    """The gains, reaching times and verdict of :func:`tune` from the Monte Carlo
    statistics, ``zeta = (zeta_bar, its source)`` and ``xd_bar``."""
    geometry, (zb, zsrc) = problem.geometry, zeta
    t0, t1 = problem.window
    g_bar, g_min, imn = stats.g_bar, stats.g_min, stats.i_minus_g

    rho_paper = rho_constant(xd_bar, g_bar, zb, epsilon)
    bound = rho_bound_from_stats(g_min, imn, xd_bar, zb)
    printed = float(np.max(((1.0 - stats.norms) * xd_bar + zb) / stats.norms))
    rho = _ceil(max(rho_paper, bound + epsilon))
    c0, c1 = rho_time_varying(g_bar, zb, epsilon, g_min=g_min, i_minus_g=imn)
    c0, c1 = _ceil(c0), _ceil(c1)

    rho_cur, rho_xd = float(problem.rho), float(problem.rho_xd)
    # least controller.rho with rho(t) = rho + rho_xd |xd_dot| above the bound for all
    # |xd_dot| in [0, xd_bar] (linear in |xd_dot|: check both ends)
    required = zb / g_min + max(0.0, imn / g_min - rho_xd) * xd_bar if g_min > 0.0 else math.inf
    ok = bool(rho_cur > required)

    x0 = np.asarray(problem.x0, dtype=np.float64)
    xref, _ = problem.reference.evaluate(t0)
    e0 = float(np.linalg.norm(xref - x0))
    eta = g_min * rho - imn * xd_bar - zb
    t_guar = e0 / eta if eta > 0.0 and math.isfinite(eta) else math.inf
    eta_cur = min(g_min * rho_cur - zb, g_min * (rho_cur + rho_xd * xd_bar) - imn * xd_bar - zb)
    t_guar_cur = e0 / eta_cur if eta_cur > 0.0 and math.isfinite(eta_cur) else math.inf

    f_peak = _peak_force(geometry, xd_bar + rho)
    msg = _verdict(problem, g_min, required, ok, rho, e0, t_guar_cur, f_peak)
    return TuneReport(
        scenario=str(problem.name),
        controller_type=str(problem.controller_type),
        n=geometry.n,
        estimates=geometry.source + ("" if sigmas.is_zero else " +- Monte Carlo sigmas"),
        samples=stats.samples,
        seed=int(seed),
        quantile=float(stats.quantile),
        g_bar=g_bar,
        g_min=g_min,
        i_minus_g=imn,
        g_nominal=stats.g_nominal,
        zeta_bar=zb,
        zeta_source=zsrc,
        xd_bar=float(xd_bar),
        window=(t0, t1),
        epsilon=float(epsilon),
        rho_paper=float(rho_paper),
        rho_bound=float(bound),
        rho_bound_printed=printed,
        rho=float(rho),
        rho_c0=float(c0),
        rho_c1=float(c1),
        rho_current=rho_cur,
        rho_xd_current=rho_xd,
        rho_required=float(required),
        e0=e0,
        t_C=reaching_time(e0, rho),
        t_C_current=reaching_time(e0, rho_cur),
        t_C_guaranteed=float(t_guar),
        t_C_guaranteed_current=float(t_guar_cur),
        f_peak=f_peak,
        force_limit=float(problem.force_limit),
        ok=ok,
        message=msg,
    )


def _peak_force(geometry: Geometry, input_norm: float) -> float:
    """Upper bound of a robot's force (N) for an input ``|u| <= input_norm`` (x-dot units)
    at the nominal estimates: the largest spectral norm of the force matrices times it."""
    nom = geometry.nominal()
    A = force_matrices(geometry.n, nom["m_hat"], nom["J_hat"], nom["S_hat"], nom["z_i_hat"],
                       nom["z_C_hat"])[0]  # fmt: skip
    return float(np.max(np.linalg.norm(A, 2, axis=(1, 2)))) * input_norm


def _verdict(
    problem: TuneProblem,
    g_min: float,
    required: float,
    ok: bool,
    rho: float,
    e0: float,
    t_guar_cur: float,
    f_peak: float,
) -> str:
    """The one-line verdict of :func:`tune` on the scenario's gain, with its notes."""
    rho_cur, rho_xd, fmax = float(problem.rho), float(problem.rho_xd), float(problem.force_limit)
    rho_text = f"controller.rho = {rho_cur:g}"
    if rho_xd != 0.0:
        rho_text += f" (with controller.rho_xd = {rho_xd:g})"
    if not math.isfinite(required):
        msg = (
            f"{rho_text} cannot be made large enough: lambda_min(sym G-hat) = {g_min:.3g} <= 0 "
            "for these estimation errors, so the robust law may not reach e_hat = 0 for any rho"
        )
    elif ok:
        msg = (
            f"{rho_text} is above the bound {_fmt(required)} for these estimation errors: "
            f"e_hat reaches 0, within t_C = {_fmt(reaching_time(e0, rho_cur))} s by eq. (14) "
            f"({_fmt(t_guar_cur)} s guaranteed by the sufficient bound)"
        )
    else:
        msg = (
            f"{rho_text} is below the bound {_fmt(required)} for these estimation errors: "
            f"the robust law may not reach e_hat = 0; use controller.rho = {_fmt(rho)} "
            f"(--set controller.rho={rho!r})"
        )
    if problem.controller_type != "robust":
        msg += (
            f" [note: controller.type = {problem.controller_type!r}; rho acts only with 'robust']"
        )
    if fmax > 0.0 and f_peak > fmax:
        msg += (
            f" [note: up to {f_peak:.3g} N per robot may be needed, controller.force_limit = "
            f"{fmax:g} N saturates it and voids the bound]"
        )
    return msg
