"""Partially decentralized control, Prop. III.1, eqs. (3)-(6).

Each robot computes its own force from its own copy of the seven quantities of Sec. III
(m, J, z_C(t), z_i(t), S, v_C(t), omega(t)) and applies no torque (eq. 4). With exact
knowledge the closed loop is exactly ``dv_C/dt = u_C``, ``domega/dt = u_omega``
(docs/paper-notes.md, "Prop. III.1").
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit_inline

__all__ = ["partial_force", "tracking_input"]


# Kernel convention: compiled helpers write into caller-provided arrays instead of
# returning tuples (numba compiles tuple returns inside branches into slow code), at an
# offset ``o`` into the array: the per-robot step passes its whole state record rather than
# a slice of it (building and passing a compiled view costs more than these formulas).


@njit_inline
def tracking_input(
    task: np.ndarray,
    vx: float,
    vy: float,
    w: float,
    kv: float,
    kw: float,
    u: np.ndarray,
    o: int = 0,
) -> None:
    """Eqs. (5)-(6) into ``u[o:o+3]``: ``u_C = dv^d/dt + k_v (v^d - v_C)``,
    ``u_w = dw^d/dt + k_w (w^d - w)``; m/s^2 and rad/s^2, world frame.

    ``task`` holds ``x^d`` (``task[0:3]``) and ``dx^d/dt`` (``task[3:6]``).
    """
    u[o] = task[3] + kv * (task[0] - vx)
    u[o + 1] = task[4] + kv * (task[1] - vy)
    u[o + 2] = task[5] + kw * (task[2] - w)


@njit_inline
def partial_force(
    n: float,
    m: float,
    J: float,
    S: float,
    zix: float,
    ziy: float,
    zcx: float,
    zcy: float,
    u: np.ndarray,
    wrench: np.ndarray,
    o: int = 0,
) -> None:
    """Eq. (3): the force of one robot into ``wrench[0:2]``, world frame, N.

    ``f_i = (m/n) u_C + ((J u_w - m z_C^perp.u_C) / S) z_i^perp`` with ``z_i``, ``z_C``
    world-frame (m), ``S = sum |z_i|^2`` (m^2), ``u[o:o+3] = [u_Cx, u_Cy, u_w]`` (m/s^2, rad/s^2).
    """
    # z_C^perp . u_C = -zcy*ucx + zcx*ucy
    coef = (J * u[o + 2] - m * (-zcy * u[o] + zcx * u[o + 1])) / S
    wrench[0] = m / n * u[o] - coef * ziy
    wrench[1] = m / n * u[o + 1] + coef * zix
