"""The spread of the robots' estimates and a Monte Carlo bound on G-hat (Sec. IV-C): the
estimates' standard deviations (:class:`Sigmas`), the truth and nominal estimates
(:class:`Geometry`, :func:`geometry_from_load`) and the statistics of G-hat over samples
of the estimates (:func:`g_bar_monte_carlo`). World frame, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coopmanip.control.ghat import g_hat, g_hat_batch, g_stats
from coopmanip.errors import CoopmanipError
from coopmanip.model.geometry import rot

__all__ = [
    "GStats",
    "Geometry",
    "PAPER_SENSOR_SIGMA",
    "PAPER_SIGMAS",
    "Sigmas",
    "default_sigmas",
    "g_bar_monte_carlo",
    "geometry_from_load",
    "sample_estimates",
]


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


def default_sigmas(estimator: bool, sensor_sigma: float) -> Sigmas:
    """The estimates' spread assumed for a team with or without the ``estimator`` and
    sensor noise ``sensor_sigma`` (m/s, the scenario's ``sensors.sigma``).

    Estimator on: :data:`PAPER_SIGMAS` scaled by ``sensor_sigma / 0.2`` (Sec. V's intervals
    come from sigma = 0.2 m/s; least-squares errors scale linearly with the noise, and the
    estimator is exact without noise). Estimator off: none (the robots' knowledge is fixed:
    exact, or ``controller.knowledge``).
    """
    if not estimator:
        return Sigmas.zero()
    return PAPER_SIGMAS.scaled(float(sensor_sigma) / PAPER_SENSOR_SIGMA)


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


def geometry_from_load(
    contacts_body: np.ndarray,
    mass: float,
    inertia: float,
    theta0: float,
    *,
    robot_cfg: np.ndarray | None = None,
    knowledge: tuple[str, ...] = (),
) -> Geometry:
    """Truth and the robots' nominal estimates at the initial attitude ``theta0`` (rad).

    ``contacts_body`` (n, 2): contact points in the body frame (m, origin at the CoM);
    ``mass`` (kg) and ``inertia`` (kg m^2) the truth. ``robot_cfg`` (n, NCFG): the robots'
    configuration records (:mod:`coopmanip.robot.layout`) when the estimator is off; their
    ``m_hat``, ``J_hat``, ``S_hat``, ``z_i_hat``, ``z_C_hat`` are what the robots are given
    (the truth, or the ``controller.knowledge`` named in ``knowledge``). ``robot_cfg=None``
    (estimator on): the truth (the estimates' expected values; :class:`Sigmas` gives their
    spread).
    """
    rb = np.asarray(contacts_body, dtype=np.float64)
    g0 = rb.mean(axis=0)
    z_i = rot(theta0, rb - g0)
    z_C = rot(theta0, g0)
    m, J = float(mass), float(inertia)
    if robot_cfg is None:
        return Geometry(m, J, z_i, z_C, source="estimator (expected values: the truth)")
    from coopmanip.robot import layout as L

    cfg = robot_cfg
    given = list(knowledge)
    source = "controller.knowledge (" + ", ".join(given) + ")" if given else "exact knowledge"
    return Geometry(
        m, J, z_i, z_C,
        m_hat=float(cfg[0, L.C_M]), J_hat=float(cfg[0, L.C_J]), S_hat=float(cfg[0, L.C_S]),
        z_i_hat=rot(theta0, cfg[:, L.C_ZI : L.C_ZI + 2]),
        z_C_hat=rot(theta0, cfg[0, L.C_ZC : L.C_ZC + 2]),
        source=source,
    )  # fmt: skip
