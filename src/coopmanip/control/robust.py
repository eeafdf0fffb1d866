"""Fully decentralized robust control, Prop. IV.1: eqs. (9)-(10) with the input (12).

Each robot applies the partial law (3) on its *own estimates* (eq. 9, ``tau_i = 0``) with
the robustified input ``u_hat = dx^d/dt + rho e_hat/|e_hat|`` (eq. 12), where
``e_hat = x^d - x_hat`` uses the robot's estimated twist. The paper's law is discontinuous
at ``e_hat = 0`` and chatters in a sampled loop; two smoothed variants are offered:

- ``SMOOTH_LAYER``: ``rho e_hat / max(|e_hat|, delta)`` (boundary layer of width delta:
  linear with gain rho/delta inside, the paper's law outside);
- ``SMOOTH_TANH``: ``rho tanh(|e_hat|/delta) e_hat/|e_hat|``.

``rho(t) = rho_0 + rho_xd |dx^d/dt(t)|`` covers both tuning rules of Sec. IV-C (constant,
and time-varying from a bound on the reference's derivative).

Units: ``e`` mixes m/s and rad/s as in the paper (``x = [v_C, omega]``); rho is in units
of ``dx/dt`` (m/s^2 and rad/s^2), delta in units of ``e``.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit_inline
from coopmanip.robot import layout as L

__all__ = ["robust_input", "saturate_force"]


@njit_inline
def robust_input(
    task: np.ndarray,
    vx: float,
    vy: float,
    w: float,
    rho0: float,
    rho_xd: float,
    smooth: float,
    delta: float,
    u: np.ndarray,
    o: int = 0,
) -> None:
    """Eq. (12) into ``u[o:o+3]``: ``u = dx^d/dt + rho(t) s(e_hat)``, ``e_hat = x^d - x_hat``.

    ``task`` holds ``x^d`` and ``dx^d/dt``; ``(vx, vy, w)`` is the robot's ``x_hat``.
    """
    e0 = task[0] - vx
    e1 = task[1] - vy
    e2 = task[2] - w
    ne = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    nxd = np.sqrt(task[3] * task[3] + task[4] * task[4] + task[5] * task[5])
    rho = rho0 + rho_xd * nxd
    if smooth == L.SMOOTH_LAYER:
        k = rho / max(ne, delta)
    elif smooth == L.SMOOTH_TANH:
        k = rho * np.tanh(ne / delta) / ne if ne > 0.0 else rho / delta
    else:
        k = rho / ne if ne > 0.0 else 0.0
    u[o] = task[3] + k * e0
    u[o + 1] = task[4] + k * e1
    u[o + 2] = task[5] + k * e2


@njit_inline
def saturate_force(wrench: np.ndarray, fmax: float) -> float:
    """Scale ``wrench[0:2]`` down to norm ``fmax`` (N) if larger; return 1.0 if it was."""
    if fmax <= 0.0:
        return 0.0
    nf = np.sqrt(wrench[0] * wrench[0] + wrench[1] * wrench[1])
    if nf > fmax:
        wrench[0] *= fmax / nf
        wrench[1] *= fmax / nf
        return 1.0
    return 0.0
