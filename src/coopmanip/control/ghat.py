"""The input matrix G-hat of eq. (11): the force matrices of eq. (9), G-hat in general
and closed form, for one configuration, K samples or a logged run, and its norms
(:func:`g_stats`). The bounds on rho built on it are in :mod:`coopmanip.control.tuning`.

The closed loop of Prop. IV.1
-----------------------------
Robot ``i`` applies eq. (9) with *its own* estimates ``m_i, J_i, S_i, z_i, z_C`` (hats
dropped; ``a^perp = [-a_y, a_x]``). Its force is linear in ``u = [u_C, u_w]``::

    f_i = A_i u,   A_i = [ (m_i/n) I_2 - (m_i/S_i) z_i^perp z_C,i^perp^T ,  (J_i/S_i) z_i^perp ]

(2 x 3). Eq. (2) with the *true* geometry (``p_Ci - p_C = z_i + z_C``, ``tau_i = 0``) gives
``x_dot = G u`` with::

    G = [ (1/m) sum_i A_i ;  (1/J) sum_i (z_i + z_C)^perp^T A_i ]          (general form)

:func:`g_hat` / :func:`g_hat_batch` compute this (each robot may hold different estimates).

Eq. (11) as printed, and what is right
--------------------------------------
For common estimates (one ``m^, J^, z_C^, S^``; ``z_i^`` per robot; ``^`` marks an
estimate) write ``Z = sum_i z_i^^perp`` and ``P = sum_i (z_i + z_C)^perp^T z_i^^perp``. The
general form then reduces to::

    G11 = (m^/m) (I_2 - Z z_C^^perp^T / S^)
    g12 = (J^/m) Z / S^
    g21 = (m^/J) (z_C^perp - z_C^^perp P / S^)
    g22 = (J^/J) P / S^

while eq. (11) prints::

    G11 = (m^/m) (1 - z_C^^perp^T Z / S^) I_2
    g12 = (J^/m) Z / S^                                                  (correct)
    g21 = (m^/J) (z_C^perp - z_C^^perp (sum_i z_i^perp^T z_i^^perp) / S^
                  + z_C^perp (z_C^^perp^T Z) / S^)
    g22 = (J^/J) (1 + z_C^perp^T Z / S^)

so the printed eq. (11) has three errors, all of which vanish when ``Z = 0`` and
``z_i^ = z_i``: (a) ``G11`` is an outer product, not a multiple of ``I_2``; (b) the last
term of ``g21`` has the wrong sign and swapped true/estimated ``z_C`` (it is
``-(z_C^perp^T Z / S^) z_C^^perp``); (c) ``g22`` replaces ``sum_i z_i^perp^T z_i^^perp / S^``
by 1 (the same factor it keeps in ``g21``), which is exact only for ``z_i^ = z_i`` (for
centred estimates, ``Z = 0``, (c) is the only error left). The general form is checked
against eq. (1) evaluated on the forces of the robots' own kernel
(``tests/control/test_robust.py``); :func:`g_hat_eq11` gives both closed forms.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from coopmanip.results import RunResult

__all__ = [
    "force_matrices",
    "g_hat",
    "g_hat_batch",
    "g_hat_eq11",
    "g_hat_from_run",
    "g_stats",
]


def _perp(a: np.ndarray) -> np.ndarray:
    out = np.empty(np.shape(a))
    out[..., 0] = -a[..., 1]
    out[..., 1] = a[..., 0]
    return out


# ----------------------------------------------------------------------------------------
# G-hat, eq. (11)
# ----------------------------------------------------------------------------------------


def _scalar_kn(x: Any, name: str, n: int) -> np.ndarray:
    """() -> (1, 1); (K,) common per sample -> (K, 1); (K, n) -> (K, n)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        return a.reshape(1, 1)
    if a.ndim == 1:
        return a[:, None]
    if a.ndim == 2 and a.shape[1] == n:
        return a
    raise ValueError(f"{name}: expected shape (), (K,) or (K, n={n}), got {a.shape}")


def _vec_kn(x: Any, name: str, n: int, per_robot_2d: bool) -> np.ndarray:
    """(2,) -> (1, 1, 2); (K, 2) -> (K, 1, 2) (or (n, 2) -> (1, n, 2) if ``per_robot_2d``);
    (K, n, 2) as is."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape[-1:] != (2,) or a.ndim > 3:
        raise ValueError(f"{name}: expected planar vectors (..., 2), got shape {a.shape}")
    if a.ndim == 1:
        return a.reshape(1, 1, 2)
    if a.ndim == 2:
        if per_robot_2d:
            if a.shape[0] != n:
                raise ValueError(f"{name}: expected shape (n={n}, 2), got {a.shape}")
            return a[None]
        return a[:, None, :]
    if a.shape[1] != n:
        raise ValueError(f"{name}: expected shape (K, n={n}, 2), got {a.shape}")
    return a


def force_matrices(
    n: int, m_hat: Any, J_hat: Any, S_hat: Any, z_i_hat: Any, z_C_hat: Any
) -> np.ndarray:
    """The matrices ``A_i`` of eq. (9), ``f_i = A_i u``: shape ``(K, n, 2, 3)``.

    Shapes as in :func:`g_hat_batch` (``z_i_hat`` (n, 2) or (K, n, 2); the others (), (K,)
    or (K, n), resp. (2,), (K, 2) or (K, n, 2)). World frame; N per (m/s^2, rad/s^2).
    """
    zi = _vec_kn(z_i_hat, "z_i_hat", n, per_robot_2d=True)
    zc = _vec_kn(z_C_hat, "z_C_hat", n, per_robot_2d=False)
    mh = _scalar_kn(m_hat, "m_hat", n)
    Jh = _scalar_kn(J_hat, "J_hat", n)
    Sh = _scalar_kn(S_hat, "S_hat", n)
    K = int(np.broadcast_shapes(zi.shape[:1], zc.shape[:1], mh.shape[:1], Jh.shape[:1],
                                Sh.shape[:1])[0])  # fmt: skip
    # p = z_i_hat^perp, q = z_C_hat^perp, component by component as (K, n) arrays:
    # A_i = [[m/n, 0], [0, m/n]] - (m/S) p q^T | (J/S) p  (one contiguous pass each; the
    # same operations, in the same order, as on the stacked (K, n, 2, 3) array)
    px, py = np.broadcast_to(-zi[..., 1], (K, n)), np.broadcast_to(zi[..., 0], (K, n))
    qx, qy = np.broadcast_to(-zc[..., 1], (K, n)), np.broadcast_to(zc[..., 0], (K, n))
    mh, Jh, Sh = (np.broadcast_to(a, (K, n)) for a in (mh, Jh, Sh))
    with np.errstate(divide="ignore", invalid="ignore"):
        mn = mh / n
        ms = mh / Sh
        js = Jh / Sh
        msx, msy = ms * px, ms * py
        A = np.empty((K, n, 2, 3))
        A[..., 0, 0] = mn - msx * qx
        A[..., 0, 1] = 0.0 - msx * qy
        A[..., 1, 0] = 0.0 - msy * qx
        A[..., 1, 1] = mn - msy * qy
        A[..., 0, 2] = js * px
        A[..., 1, 2] = js * py
    return A


def g_hat_batch(
    m: Any,
    J: Any,
    z_i: Any,
    z_C: Any,
    m_hat: Any,
    J_hat: Any,
    S_hat: Any,
    z_i_hat: Any,
    z_C_hat: Any,
) -> np.ndarray:
    """``G-hat`` of eq. (11), general form, for K samples: shape ``(K, 3, 3)``.

    Parameters (world frame, SI; K is broadcast from whichever argument has it)
    ----------
    m, J : () or (K,)
        True mass (kg) and moment of inertia about C (kg m^2).
    z_i : (n, 2) or (K, n, 2)
        True ``z_i = p_Ci - p_G`` (m); sets n.
    z_C : (2,) or (K, 2)
        True ``z_C = p_G - p_C`` (m).
    m_hat, J_hat, S_hat : (), (K,) common to all robots, or (K, n) per robot
        The robots' estimates of m, J and ``S = sum |z_i|^2``. ``S_hat = None``: each
        sample's ``sum_i |z_i_hat|^2``.
    z_i_hat : (n, 2) or (K, n, 2)
        Robot i's estimate of its ``z_i``.
    z_C_hat : (2,), (K, 2) common, or (K, n, 2) per robot
        The robots' estimates of ``z_C``.

    Non-finite results (e.g. estimates not available yet: NaN) are NaN.
    """
    zi_true = np.asarray(z_i, dtype=np.float64)
    if zi_true.ndim not in (2, 3) or zi_true.shape[-1] != 2:
        raise ValueError(f"z_i: expected shape (n, 2) or (K, n, 2), got {zi_true.shape}")
    n = int(zi_true.shape[-2])
    if S_hat is None:
        zh = _vec_kn(z_i_hat, "z_i_hat", n, per_robot_2d=True)
        S_hat = np.sum(zh**2, axis=(1, 2))
    A = force_matrices(n, m_hat, J_hat, S_hat, z_i_hat, z_C_hat)  # (K, n, 2, 3)
    zi_t = _vec_kn(zi_true, "z_i", n, per_robot_2d=True)
    zc_t = np.asarray(z_C, dtype=np.float64)
    if zc_t.shape[-1:] != (2,) or zc_t.ndim > 2:
        raise ValueError(f"z_C: expected shape (2,) or (K, 2), got {zc_t.shape}")
    zc_t = zc_t.reshape(-1, 1, 2)
    m_a = np.asarray(m, dtype=np.float64).reshape(-1)
    J_a = np.asarray(J, dtype=np.float64).reshape(-1)
    K = int(np.broadcast_shapes(A.shape[:1], zi_t.shape[:1], zc_t.shape[:1], m_a.shape,
                                J_a.shape)[0])  # fmt: skip
    A = np.broadcast_to(A, (K, n, 2, 3))
    r_perp = _perp(np.broadcast_to(zi_t + zc_t, (K, n, 2)))  # (z_i + z_C)^perp
    G = np.empty((K, 3, 3))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        G[:, 0:2, :] = A.sum(axis=1) / np.broadcast_to(m_a, (K,))[:, None, None]
        G[:, 2, :] = np.einsum("kia,kiab->kb", r_perp, A) / np.broadcast_to(J_a, (K,))[:, None]
    G[~np.isfinite(G)] = np.nan
    return G


def g_hat(
    m: float,
    J: float,
    z_i: Any,
    z_C: Any,
    m_hat: Any,
    J_hat: Any,
    S_hat: Any,
    z_i_hat: Any,
    z_C_hat: Any,
) -> np.ndarray:
    """``G-hat`` of eq. (11), general form (module docstring), one configuration: (3, 3).

    ``m, J`` true mass and inertia; ``z_i`` (n, 2) and ``z_C`` (2,) the true geometry (world
    frame, m). Estimates: ``m_hat, J_hat, S_hat`` scalars (common) or (n,) per robot
    (``S_hat = None``: ``sum_i |z_i_hat|^2``); ``z_i_hat`` (n, 2); ``z_C_hat`` (2,) common or
    (n, 2) per robot. ``x_dot = G u`` where robot i applies eq. (9) with its own estimates.
    """
    zi = np.asarray(z_i, dtype=np.float64)
    n = int(zi.shape[0])

    def one(x: Any, name: str) -> Any:
        a = np.asarray(x, dtype=np.float64)
        if a.ndim == 0:
            return a
        if a.shape == (n,):
            return a[None]
        raise ValueError(f"{name}: expected a scalar or shape (n={n},), got {a.shape}")

    zc_hat = np.asarray(z_C_hat, dtype=np.float64)
    if zc_hat.ndim == 2:
        if zc_hat.shape != (n, 2):
            raise ValueError(f"z_C_hat: expected shape (2,) or (n={n}, 2), got {zc_hat.shape}")
        zc_hat = zc_hat[None]
    G = g_hat_batch(
        m, J, zi, z_C, one(m_hat, "m_hat"), one(J_hat, "J_hat"),
        None if S_hat is None else one(S_hat, "S_hat"), z_i_hat, zc_hat,
    )  # fmt: skip
    return G[0]


def g_hat_eq11(
    m: float,
    J: float,
    z_i: Any,
    z_C: Any,
    m_hat: float,
    J_hat: float,
    S_hat: float | None,
    z_i_hat: Any,
    z_C_hat: Any,
    *,
    printed: bool = False,
) -> np.ndarray:
    """The closed form of eq. (11) for common estimates ``m_hat, J_hat, S_hat, z_C_hat``
    (scalars, (2,)) and per-robot ``z_i_hat`` (n, 2); (3, 3).

    ``printed=False`` (default): the closed form derived from eq. (9) and eq. (2), equal to
    :func:`g_hat` (module docstring). ``printed=True``: eq. (11) transcribed exactly as the
    paper prints it; it differs from the true input matrix unless ``sum_i z_i_hat = 0`` and
    ``z_i_hat = z_i`` (three errors: ``G11`` is an outer product, not a multiple of
    ``I_2``; the sign and the hats of the last term of ``g21``; ``g22`` drops the factor
    ``sum_i z_i^perp^T z_i_hat^perp / S_hat``). ``S_hat = None``: ``sum_i |z_i_hat|^2``.
    """
    zi = np.asarray(z_i, dtype=np.float64)
    zih = np.asarray(z_i_hat, dtype=np.float64)
    zc = np.asarray(z_C, dtype=np.float64)
    zch = np.asarray(z_C_hat, dtype=np.float64)
    S = float(np.sum(zih**2)) if S_hat is None else float(S_hat)
    Z = _perp(zih).sum(axis=0)  # sum_i z_i_hat^perp
    zcp, zchp = _perp(zc), _perp(zch)
    cross = float(np.sum(_perp(zi) * _perp(zih)))  # sum_i z_i^perp^T z_i_hat^perp
    G = np.zeros((3, 3))
    G[0:2, 2] = J_hat / m * Z / S
    if printed:
        G[0:2, 0:2] = m_hat / m * (1.0 - zchp @ Z / S) * np.eye(2)
        G[2, 0:2] = m_hat / J * (zcp - zchp * cross / S + zcp * (zchp @ Z) / S)
        G[2, 2] = J_hat / J * (1.0 + zcp @ Z / S)
    else:
        P = cross + float(zcp @ Z)  # sum_i (z_i + z_C)^perp^T z_i_hat^perp
        G[0:2, 0:2] = m_hat / m * (np.eye(2) - np.outer(Z, zchp) / S)
        G[2, 0:2] = m_hat / J * (zcp - zchp * P / S)
        G[2, 2] = J_hat / J * P / S
    return G


def g_hat_from_run(run: RunResult) -> np.ndarray:
    """``G-hat(t)`` (K, 3, 3) of a run from its estimator arrays and its truths.

    Uses ``m_hat``, ``J_hat``, ``z_i_hat``, ``z_C_hat`` (K, n[, 2]), ``S_hat`` from
    ``run.extras`` if logged (else ``sum_i |z_i_hat|^2`` per sample), and the truths
    ``mass``, ``inertia``, ``z_i``, ``z_C``. NaN where an estimate is NaN (not available
    yet). Raises ValueError if an estimator array is missing.
    """
    missing = [k for k in ("m_hat", "J_hat", "z_i_hat", "z_C_hat") if getattr(run, k) is None]
    if missing:
        raise ValueError("g_hat_from_run: the run has no " + ", ".join(missing))
    z_i_hat = np.asarray(run.z_i_hat, dtype=np.float64)
    S_hat = run.extras.get("S_hat")
    if S_hat is None:
        S_hat = np.sum(z_i_hat**2, axis=(1, 2))
    return g_hat_batch(
        float(run.mass), float(run.inertia), run.z_i_true, run.z_C_true,
        np.asarray(run.m_hat, dtype=np.float64), np.asarray(run.J_hat, dtype=np.float64),
        np.asarray(S_hat, dtype=np.float64), z_i_hat, np.asarray(run.z_C_hat, dtype=np.float64),
    )  # fmt: skip


# ----------------------------------------------------------------------------------------
# norms of G-hat
# ----------------------------------------------------------------------------------------


def g_stats(G: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(|G|, lambda_min(sym G), |I - G|)`` of G (3, 3) or (K, 3, 3); spectral norms.

    NaN for a matrix holding NaN. Scalars (0-d arrays) for one matrix.
    """
    G = np.asarray(G, dtype=np.float64)
    one = G.ndim == 2
    Gs = G.reshape(-1, 3, 3)
    ok = np.all(np.isfinite(Gs), axis=(1, 2))
    norm = np.full(Gs.shape[0], np.nan)
    lam = np.full(Gs.shape[0], np.nan)
    imn = np.full(Gs.shape[0], np.nan)
    if np.any(ok):
        g = Gs[ok]
        norm[ok] = np.linalg.norm(g, 2, axis=(1, 2))
        lam[ok] = np.linalg.eigvalsh(0.5 * (g + np.swapaxes(g, 1, 2)))[:, 0]
        imn[ok] = np.linalg.norm(np.eye(3) - g, 2, axis=(1, 2))
    if one:
        return norm[0], lam[0], imn[0]
    shape = G.shape[:-2]
    return norm.reshape(shape), lam.reshape(shape), imn.reshape(shape)
