"""Tuning of the robust gain rho (Sec. IV-C): the bound (13) on rho, the reaching time
(14), a Monte Carlo bound on G-hat, an estimate of zeta_bar and :func:`tune`.

The input matrix G-hat of eq. (11) (general and closed form, and what eq. (11) gets
wrong) is in :mod:`coopmanip.control.ghat`; its names are re-exported here.

The bound (13)
--------------
With ``e = x^d - x_hat`` and ``x = x_hat + zeta``, ``e_dot = xd_dot - x_dot + zeta_dot``
(the proof prints ``xd_dot - x_hat_dot + zeta_dot``, a typo) and the proof needs, for all
``e != 0``,
``V_dot = e^T [(I - G) xd_dot - rho G e/|e| + zeta_dot] < 0``. The printed bound
``rho > ((1 - |G|) |xd_dot| + |zeta_dot|) / |G|`` is *not* sufficient: it uses
``e^T (I - G) xd_dot <= (1 - |G|) |xd_dot| |e|`` (false; ``1 - |G|`` may even be negative,
e.g. ``G = 2 I``) and ``e^T G e >= |G| |e|^2`` (false; the right constant is
``lambda_min(sym G) = lambda_min((G + G^T)/2)``, which may be 0 for a rotation-like G even
though ``|G| = 1``). The sufficient bound implemented by :func:`rho_bound` is::

    rho > (|I - G| |xd_dot| + |zeta_dot|) / lambda_min(sym G),   lambda_min(sym G) > 0

(spectral norms). If ``lambda_min(sym G) <= 0`` no rho suffices (returned as ``inf``).
Under it ``d|e|/dt <= -(lambda_min rho - |I - G| |xd_dot| - |zeta_dot|)``, so ``e`` reaches 0
within ``|e_0| / (lambda_min rho - ...)``; eq. (14), ``t_C = |e_0| / rho``, is that time for
``G = I``, ``zeta = 0`` (exact, and attained, then).

``zeta`` and ``zeta_bar``
-------------------------
The proof bounds ``|zeta_dot|``, the *rate* of the twist estimation error, while Sec. IV-C
calls ``zeta_bar`` a bound on the error itself (units would not match rho's). Here
``zeta_bar`` is a bound on ``|zeta_dot|`` (units of x-dot, like rho); see
:func:`zeta_bar_estimate` for the default.

Units: ``x = [v_Cx, v_Cy, omega]`` mixes m/s and rad/s as in the paper; rho, ``xd_bar``
and ``zeta_bar`` are in units of x-dot (m/s^2, rad/s^2), norms are Euclidean over the three.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.control.ghat import (
    force_matrices,
    g_hat,
    g_hat_batch,
    g_hat_eq11,
    g_hat_from_run,
    g_stats,
)
from coopmanip.errors import CoopmanipError

if TYPE_CHECKING:
    from coopmanip.scenario.models import Scenario

__all__ = [
    "GStats",
    "Geometry",
    "PAPER_SENSOR_SIGMA",
    "PAPER_SIGMAS",
    "Sigmas",
    "TuneReport",
    "force_matrices",
    "g_bar_monte_carlo",
    "g_hat",
    "g_hat_batch",
    "g_hat_eq11",
    "g_hat_from_run",
    "default_sigmas",
    "g_stats",
    "geometry_from_scenario",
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


# ----------------------------------------------------------------------------------------
# bounds on rho: eqs. (13), (14) and Sec. IV-C
# ----------------------------------------------------------------------------------------


def rho_bound_from_stats(g_min: float, i_minus_g: float, xd_bar: float, zeta_bar: float) -> float:
    """Sufficient bound ``(|I - G| xd_bar + zeta_bar) / lambda_min(sym G)``; ``inf`` if
    ``lambda_min <= 0`` (no rho makes V decrease for every error direction)."""
    if not g_min > 0.0:
        return math.inf
    return (i_minus_g * xd_bar + zeta_bar) / g_min


def rho_bound(G: Any, xd_dot_norm: Any, zeta_dot_norm: Any) -> Any:
    """Sufficient version of eq. (13) (module docstring): rho must exceed
    ``(|I - G| |xd_dot| + |zeta_dot|) / lambda_min(sym G)`` (inf if ``lambda_min <= 0``).

    ``G`` (3, 3) or (K, 3, 3); the norms scalars or (K,). Returns a float or (K,) array.
    Then ``V_dot = e^T [(I - G) xd_dot - rho G e/|e| + zeta_dot] < 0`` for every
    ``e != 0``, every ``xd_dot``, ``zeta_dot`` of at most these norms.
    """
    _, lam, imn = g_stats(G)
    with np.errstate(divide="ignore", invalid="ignore"):
        b = (imn * np.asarray(xd_dot_norm, float) + np.asarray(zeta_dot_norm, float)) / lam
    b = np.where(lam > 0.0, b, np.where(np.isnan(lam), np.nan, np.inf))
    return float(b) if np.ndim(b) == 0 else b


def rho_bound_printed(G: Any, xd_dot_norm: Any, zeta_dot_norm: Any) -> Any:
    """Eq. (13) exactly as printed: ``((1 - |G|) |xd_dot| + |zeta_dot|) / |G|``.

    Not sufficient in general (module docstring; e.g. ``G = 2 I`` makes it negative, a
    rotation-like G with ``|G| = 1`` gives ``|zeta_dot|`` although V does not decrease).
    """
    norm, _, _ = g_stats(G)
    b = ((1.0 - norm) * np.asarray(xd_dot_norm, float) + np.asarray(zeta_dot_norm, float)) / norm
    return float(b) if np.ndim(b) == 0 else b


def lyapunov_rate(G: Any, e_hat: Any, xd_dot: Any, zeta_dot: Any, rho: Any) -> np.ndarray:
    """``V_dot = e^T [(I - G) xd_dot - rho G e/|e| + zeta_dot]`` of the proof of Prop. IV.1
    with ``V = |e|^2 / 2``; all arguments broadcast over leading axes (vectors (..., 3))."""
    G = np.asarray(G, dtype=np.float64)
    e = np.asarray(e_hat, dtype=np.float64)
    xd = np.asarray(xd_dot, dtype=np.float64)
    zd = np.asarray(zeta_dot, dtype=np.float64)
    ne = np.linalg.norm(e, axis=-1, keepdims=True)
    Ge = np.einsum("...ab,...b->...a", G, e)
    Gx = np.einsum("...ab,...b->...a", G, xd)
    w = xd - Gx - np.asarray(rho, dtype=np.float64)[..., None] * Ge / ne + zd
    return np.sum(e * w, axis=-1)


def rho_constant(xd_bar: float, g_bar: float, zeta_bar: float, eps: float = 0.0) -> float:
    """Sec. IV-C's constant gain, as printed: ``xd_bar/g_bar + xd_bar + zeta_bar/g_bar + eps``.

    ``xd_bar`` bounds ``|xd_dot^d|``, ``g_bar`` bounds ``|G-hat|``, ``zeta_bar`` bounds
    ``|zeta_dot|`` (module docstring), ``eps >= 0``. It follows from the printed (13) with
    ``|1 - |G|| <= 1 + |G|``; it is sufficient only when ``g_bar`` is replaced by a lower
    bound of ``lambda_min(sym G)`` and ``|I - G| <= 1 + g_bar`` (true whenever
    ``g_bar >= |G|``, by the triangle inequality), see :func:`rho_bound`.
    """
    if not g_bar > 0.0:
        raise ValueError(f"rho_constant: g_bar must be > 0, got {g_bar!r}")
    return xd_bar / g_bar + xd_bar + zeta_bar / g_bar + eps


def rho_time_varying(
    g_bar: float,
    zeta_bar: float,
    eps: float = 0.0,
    *,
    g_min: float | None = None,
    i_minus_g: float | None = None,
) -> tuple[float, float]:
    """``(c0, c1)`` of the time-varying gain ``rho(t) = c0 + c1 |xd_dot^d(t)|``
    (``controller.rho = c0``, ``controller.rho_xd = c1``).

    Paper style (the constant rule with ``xd_bar`` replaced by ``|xd_dot^d(t)|``):
    ``c1 = 1/g_bar + 1``, ``c0 = zeta_bar/g_bar + eps``. If ``g_min`` (a lower bound of
    ``lambda_min(sym G)``) and ``i_minus_g`` (an upper bound of ``|I - G|``) are given, each
    coefficient is raised to the sufficient one: ``c1 >= i_minus_g/g_min``,
    ``c0 >= zeta_bar/g_min + eps`` (then ``rho(t)`` exceeds :func:`rho_bound` at every t).
    """
    if not g_bar > 0.0:
        raise ValueError(f"rho_time_varying: g_bar must be > 0, got {g_bar!r}")
    c1 = 1.0 / g_bar + 1.0
    c0 = zeta_bar / g_bar + eps
    if g_min is not None and i_minus_g is not None:
        if not g_min > 0.0:
            return math.inf, math.inf
        c1 = max(c1, i_minus_g / g_min)
        c0 = max(c0, zeta_bar / g_min + eps)
    return c0, c1


def reaching_time(e0_norm: float, rho: float) -> float:
    """Eq. (14): ``t_C = |e_0| / rho`` (s); exact for ``G = I`` and ``zeta = 0``."""
    if not rho > 0.0:
        return math.inf
    return float(e0_norm) / float(rho)


# ----------------------------------------------------------------------------------------
# Monte Carlo bound on |G-hat| (Sec. IV-C)
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sigmas:
    """Standard deviations of the estimates (Gaussian confidence intervals).

    Defaults from Sec. V: ``m_hat = m +- 0.0113 kg``, ``J_hat = J +- 0.0004 kg m^2``,
    ``sigma(z_C_hat) = (0.075, 0.033) m`` (world x, y); ``sigma(z_i_hat) = 0.03 m`` per
    component is our choice (the paper gives none). ``common``: one ``m_hat, J_hat,
    z_C_hat`` for the whole team (what consensus produces; eq. 11's setting) or an
    independent one per robot. ``z_i_hat`` is always per robot and ``S_hat`` the sampled
    ``sum_i |z_i_hat|^2``.
    """

    mass: float = 0.0113
    inertia: float = 0.0004
    z_C: tuple[float, float] = (0.075, 0.033)
    z_i: float = 0.03
    common: bool = True

    @classmethod
    def zero(cls) -> Sigmas:
        """No uncertainty: the estimates are exactly the nominal ones."""
        return cls(0.0, 0.0, (0.0, 0.0), 0.0)

    def scaled(self, factor: float) -> Sigmas:
        """Every standard deviation times ``factor``."""
        f = float(factor)
        zc = (self.z_C[0] * f, self.z_C[1] * f)
        return Sigmas(self.mass * f, self.inertia * f, zc, self.z_i * f, self.common)

    @property
    def is_zero(self) -> bool:
        return self.mass == 0 and self.inertia == 0 and not any(self.z_C) and self.z_i == 0


#: the confidence intervals of Sec. V (and sigma(z_i) = 0.03 m)
PAPER_SIGMAS = Sigmas()
#: the sensor noise with which Sec. V obtained them, m/s
PAPER_SENSOR_SIGMA = 0.2


def default_sigmas(s: Scenario) -> Sigmas:
    """The estimates' spread assumed for a resolved scenario.

    Estimator on: :data:`PAPER_SIGMAS` scaled by ``sensors.sigma / 0.2`` (Sec. V's intervals
    come from sigma = 0.2 m/s; least-squares errors scale linearly with the noise, and the
    estimator is exact without noise). Estimator off: none (the robots' knowledge is fixed:
    exact, or ``controller.knowledge``).
    """
    if not s.estimator.enabled:
        return Sigmas.zero()
    return PAPER_SIGMAS.scaled(float(s.sensors.sigma) / PAPER_SENSOR_SIGMA)


@dataclass(frozen=True)
class Geometry:
    """Truth and nominal estimates (centres of the confidence intervals), world frame, SI.

    ``z_i`` (n, 2), ``z_C`` (2,): true ``p_Ci - p_G`` and ``p_G - p_C``. The estimates
    default to the truth; ``S_hat = None`` means ``sum_i |z_i_hat|^2``. ``source`` says
    where the nominal estimates come from (for reports).
    """

    mass: float
    inertia: float
    z_i: np.ndarray
    z_C: np.ndarray
    m_hat: float | None = None
    J_hat: float | None = None
    S_hat: float | None = None
    z_i_hat: np.ndarray | None = None
    z_C_hat: np.ndarray | None = None
    source: str = "exact"

    @property
    def n(self) -> int:
        return int(np.shape(self.z_i)[0])

    def nominal(self) -> dict[str, Any]:
        """The nominal estimates as keyword arguments of :func:`g_hat`."""
        zih = np.asarray(self.z_i if self.z_i_hat is None else self.z_i_hat, dtype=np.float64)
        return {
            "m_hat": float(self.mass if self.m_hat is None else self.m_hat),
            "J_hat": float(self.inertia if self.J_hat is None else self.J_hat),
            "S_hat": float(np.sum(zih**2)) if self.S_hat is None else float(self.S_hat),
            "z_i_hat": zih,
            "z_C_hat": np.asarray(self.z_C if self.z_C_hat is None else self.z_C_hat, float),
        }

    def g_nominal(self) -> np.ndarray:
        """``G-hat`` at the nominal estimates (3, 3)."""
        return g_hat(self.mass, self.inertia, self.z_i, self.z_C, **self.nominal())


@dataclass(frozen=True)
class GStats:
    """Statistics of ``G-hat`` over Monte Carlo samples of the estimates.

    ``g_bar``: the ``quantile`` of ``|G|`` (max for 1.0); ``g_min``: the ``1 - quantile``
    quantile of ``lambda_min(sym G)`` (min for 1.0); ``i_minus_g``: the ``quantile`` of
    ``|I - G|``; ``g_nominal``: G at the nominal estimates; ``samples`` drawn (the nominal
    one included); ``norms``, ``lambda_min``, ``i_minus_norms``: the per-sample values.
    """

    g_bar: float
    g_min: float
    i_minus_g: float
    g_nominal: np.ndarray
    samples: int
    quantile: float
    norms: np.ndarray = field(repr=False)
    lambda_min: np.ndarray = field(repr=False)
    i_minus_norms: np.ndarray = field(repr=False)


def sample_estimates(
    geometry: Geometry, sigmas: Sigmas, samples: int, seed: int = 0
) -> dict[str, np.ndarray]:
    """Draw ``samples`` estimate sets around the nominal ones (sample 0 is the nominal).

    Returns keyword arguments of :func:`g_hat_batch`: ``m_hat, J_hat`` (K,) or (K, n),
    ``S_hat`` (K,), ``z_i_hat`` (K, n, 2), ``z_C_hat`` (K, 2) or (K, n, 2).
    """
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples!r}")
    rng = np.random.default_rng(seed)
    nom = geometry.nominal()
    n, K = geometry.n, int(samples)
    lead = (K,) if sigmas.common else (K, n)
    m_hat = nom["m_hat"] + sigmas.mass * rng.standard_normal(lead)
    J_hat = nom["J_hat"] + sigmas.inertia * rng.standard_normal(lead)
    z_C_hat = nom["z_C_hat"] + np.asarray(sigmas.z_C, float) * rng.standard_normal((*lead, 2))
    z_i_hat = nom["z_i_hat"] + sigmas.z_i * rng.standard_normal((K, n, 2))
    m_hat[0] = nom["m_hat"]  # sample 0: the nominal estimates
    J_hat[0] = nom["J_hat"]
    z_C_hat[0] = nom["z_C_hat"]
    z_i_hat[0] = nom["z_i_hat"]
    S_hat = np.sum(z_i_hat**2, axis=(1, 2))
    if geometry.S_hat is not None:  # a given nominal S_hat: perturb it like the z_i do
        S_hat = S_hat - S_hat[0] + nom["S_hat"]
    return dict(m_hat=m_hat, J_hat=J_hat, S_hat=S_hat, z_i_hat=z_i_hat, z_C_hat=z_C_hat)


def g_bar_monte_carlo(
    geometry: Geometry,
    sigmas: Sigmas = PAPER_SIGMAS,
    samples: int = 2000,
    seed: int = 0,
    quantile: float = 1.0,
) -> GStats:
    """Sec. IV-C: bound ``|G-hat|`` by Monte Carlo over the estimates' confidence intervals.

    Samples estimates with :func:`sample_estimates` (Gaussian, ``sigmas``; sigma 0 = the
    nominal value), computes ``G-hat`` (general form) for each and returns the ``quantile``
    (1.0: max) of ``|G|``, the matching lower quantile (1.0: min) of ``lambda_min(sym G)``
    and the ``quantile`` of ``|I - G|`` (:class:`GStats`).
    """
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"quantile must be in (0, 1], got {quantile!r}")
    K = 1 if sigmas.is_zero else int(samples)
    est = sample_estimates(geometry, sigmas, K, seed)
    G = g_hat_batch(geometry.mass, geometry.inertia, geometry.z_i, geometry.z_C, **est)
    norm, lam, imn = g_stats(G)
    if np.any(np.isnan(norm)):
        raise CoopmanipError(
            "tune: G-hat is undefined for some samples (S_hat = 0 or a NaN estimate); check "
            "the scenario's grasp (grasp.points) and sensors.sigma"
        )
    return GStats(
        g_bar=float(np.quantile(norm, quantile)),
        g_min=float(np.quantile(lam, 1.0 - quantile)),
        i_minus_g=float(np.quantile(imn, quantile)),
        g_nominal=G[0],
        samples=K,
        quantile=float(quantile),
        norms=norm,
        lambda_min=lam,
        i_minus_norms=imn,
    )


# ----------------------------------------------------------------------------------------
# a scenario's geometry, zeta_bar and the report
# ----------------------------------------------------------------------------------------


def _rot2(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def geometry_from_scenario(s: Scenario) -> Geometry:
    """Truth and the robots' nominal estimates of a resolved scenario, at its initial attitude.

    Estimator off: the nominal estimates are what the robots are given (the truth, or
    ``controller.knowledge``; exactly the records ``scenario.build`` writes). Estimator on:
    the truth (the estimates' expected values; :class:`Sigmas` gives their spread).
    """
    from coopmanip.robot import layout as L
    from coopmanip.scenario.build import build_graph_for, build_load, build_robot_cfg

    built = build_load(s)
    rb = np.asarray(built.model.contacts_body, dtype=np.float64)
    g0 = rb.mean(axis=0)
    R = _rot2(float(s.load.initial.theta))
    z_i = (rb - g0) @ R.T
    z_C = R @ g0
    m, J = float(built.model.mass), float(built.model.inertia)
    if s.estimator.enabled:
        return Geometry(m, J, z_i, z_C, source="estimator (expected values: the truth)")
    cfg = build_robot_cfg(s, built, build_graph_for(s, built.contacts_shape))
    kn = s.controller.knowledge
    given = [k for k in ("mass", "inertia", "com") if getattr(kn, k) is not None]
    source = "controller.knowledge (" + ", ".join(given) + ")" if given else "exact knowledge"
    return Geometry(
        m, J, z_i, z_C,
        m_hat=float(cfg[0, L.C_M]), J_hat=float(cfg[0, L.C_J]), S_hat=float(cfg[0, L.C_S]),
        z_i_hat=cfg[:, L.C_ZI : L.C_ZI + 2] @ R.T, z_C_hat=R @ cfg[0, L.C_ZC : L.C_ZC + 2],
        source=source,
    )  # fmt: skip


def _window(s: Scenario) -> tuple[float, float]:
    from coopmanip.scenario.build import control_start

    t0 = control_start(s)
    return t0, max(t0, float(s.duration))


def zeta_bar_estimate(
    s: Scenario,
    geometry: Geometry | None = None,
    sigmas: Sigmas | None = None,
    *,
    factor: float = 1.0,
) -> tuple[float, str]:
    """A documented estimate of ``zeta_bar``, a bound on ``|zeta_dot|`` (x-dot units), and
    a one-line explanation.

    Two contributions, added:

    - **noise** (``sensors.sigma > 0`` and the twist comes from sensors: estimator on or
      ``controller.twist_source = "sensors"``): the team's twist error is taken as that of
      the least-squares twist from all n measured contact velocities, per component std
      ``s_v = sigma sqrt(1/n + |z_C|^2/S)`` for ``v_C`` and ``s_w = sigma/sqrt(S)`` for
      omega (the team average of the robots' own estimates, as in docs/paper-notes.md,
      "Twist noise model"). After the
      law's low-pass (``controller.xhat_tau = tau``, sampled every ``T = period_steps dt``;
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
    from coopmanip.scenario.build import build_reference

    if geometry is None:
        geometry = geometry_from_scenario(s)
    est = bool(s.estimator.enabled)
    if sigmas is None:
        sigmas = default_sigmas(s)
    sensors_twist = est or s.controller.twist_source == "sensors"
    if not sensors_twist:
        return 0.0, "0 (oracle twist: x_hat = x)"
    sigma = float(s.sensors.sigma)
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
        T = int(s.sensors.period_steps) * float(s.dt)
        tau = float(s.controller.xhat_tau)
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
        t0, t1 = _window(s)
        ref = build_reference(s.reference)
        tt = np.linspace(t0, t1, max(2, min(200_001, int((t1 - t0) / float(s.dt)) + 1)))
        x, xd = ref.evaluate(tt)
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
    scenario: Scenario,
    *,
    samples: int = 2000,
    seed: int = 0,
    epsilon: float = 0.05,
    zeta_bar: float | None = None,
    sigmas: Sigmas | None = None,
    quantile: float = 1.0,
) -> TuneReport:
    """Tune rho for a resolved scenario (Sec. IV-C) and check its ``controller.rho``.

    ``sigmas``: the estimates' spread for the Monte Carlo (default :func:`default_sigmas`:
    Sec. V's intervals scaled by ``sensors.sigma / 0.2`` when the estimator runs; none when
    it does not, since the robots' knowledge is then fixed: exact, or
    ``controller.knowledge``). ``zeta_bar``: a bound on ``|zeta_dot|``
    (default :func:`zeta_bar_estimate`). ``xd_bar``: :func:`coopmanip.sim.reference.
    bound_xdot` over ``[t_control, duration]``. ``e_0 = x^d(t_control) - x(0)`` (the load's
    initial twist; with the estimator the twist at ``t_control`` is not known in advance).
    """
    from coopmanip.scenario.build import build_reference
    from coopmanip.sim.reference import bound_xdot

    if epsilon < 0.0:
        raise ValueError(f"epsilon must be >= 0, got {epsilon!r}")
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples!r}")
    geometry = geometry_from_scenario(scenario)
    if sigmas is None:
        sigmas = default_sigmas(scenario)
    stats = g_bar_monte_carlo(geometry, sigmas, samples, seed, quantile)
    if zeta_bar is None:
        zb, zsrc = zeta_bar_estimate(scenario, geometry, sigmas)
    else:
        if zeta_bar < 0.0:
            raise ValueError(f"zeta_bar must be >= 0, got {zeta_bar!r}")
        zb, zsrc = float(zeta_bar), "given"
    t0, t1 = _window(scenario)
    ref = build_reference(scenario.reference)
    xd_bar = bound_xdot(ref, t0, t1)
    g_bar, g_min, imn = stats.g_bar, stats.g_min, stats.i_minus_g

    rho_paper = rho_constant(xd_bar, g_bar, zb, epsilon)
    bound = rho_bound_from_stats(g_min, imn, xd_bar, zb)
    printed = float(np.max(((1.0 - stats.norms) * xd_bar + zb) / stats.norms))
    rho = _ceil(max(rho_paper, bound + epsilon))
    c0, c1 = rho_time_varying(g_bar, zb, epsilon, g_min=g_min, i_minus_g=imn)
    c0, c1 = _ceil(c0), _ceil(c1)

    c = scenario.controller
    rho_cur, rho_xd = float(c.rho), float(c.rho_xd)
    # least controller.rho with rho(t) = rho + rho_xd |xd_dot| above the bound for all
    # |xd_dot| in [0, xd_bar] (linear in |xd_dot|: check both ends)
    if g_min > 0.0:
        required = zb / g_min + max(0.0, imn / g_min - rho_xd) * xd_bar
    else:
        required = math.inf
    ok = bool(rho_cur > required)

    x0 = np.array([*scenario.load.initial.velocity, scenario.load.initial.omega])
    xref, _ = ref.evaluate(t0)
    e0 = float(np.linalg.norm(xref - x0))
    eta = g_min * rho - imn * xd_bar - zb
    t_guar = e0 / eta if eta > 0.0 and math.isfinite(eta) else math.inf
    eta_cur = min(g_min * rho_cur - zb, g_min * (rho_cur + rho_xd * xd_bar) - imn * xd_bar - zb)
    t_guar_cur = e0 / eta_cur if eta_cur > 0.0 and math.isfinite(eta_cur) else math.inf

    nom = geometry.nominal()
    A = force_matrices(geometry.n, nom["m_hat"], nom["J_hat"], nom["S_hat"], nom["z_i_hat"],
                       nom["z_C_hat"])[0]  # fmt: skip
    f_peak = float(np.max(np.linalg.norm(A, 2, axis=(1, 2)))) * (xd_bar + rho)
    fmax = float(c.force_limit)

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
    if c.type != "robust":
        msg += f" [note: controller.type = {c.type!r}; rho acts only with 'robust']"
    if fmax > 0.0 and f_peak > fmax:
        msg += (
            f" [note: up to {f_peak:.3g} N per robot may be needed, controller.force_limit = "
            f"{fmax:g} N saturates it and voids the bound]"
        )
    return TuneReport(
        scenario=str(scenario.name),
        controller_type=str(c.type),
        n=geometry.n,
        estimates=geometry.source + ("" if sigmas.is_zero else " +- Monte Carlo sigmas"),
        samples=stats.samples,
        seed=int(seed),
        quantile=float(quantile),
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
        force_limit=fmax,
        ok=ok,
        message=msg,
    )
