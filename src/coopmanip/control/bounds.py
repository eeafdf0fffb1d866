"""The bound (13) on the robust gain rho, the reaching time (14) and the gain rules of
Sec. IV-C, as functions of G-hat (:mod:`coopmanip.control.ghat`) and of bounds on
``|xd_dot|`` and ``|zeta_dot|``.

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
from typing import Any

import numpy as np

from coopmanip.control.ghat import g_stats

__all__ = [
    "lyapunov_rate",
    "reaching_time",
    "rho_bound",
    "rho_bound_from_stats",
    "rho_bound_printed",
    "rho_constant",
    "rho_time_varying",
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
