"""Windowed average consensus inside the estimator (S, J, z_C, m agreement).

Robust to lost and delayed messages: ratio consensus by exchange of running sums
(Hadjicostis, Dominguez-Garcia, Vaidya, "Resilient average consensus in the presence of
heterogeneous packet dropping links", 2012; "Robust distributed average consensus via
exchange of running sums", IEEE TCNS 2016). Each robot holds a mass ``y_i`` (up to 4
values) and a weight ``z_i`` (starting at its value and 1). Every round it keeps the share
``1/(d_i + 1)`` of both, adds that share to running sums ``sigma_i`` it broadcasts, and adds
to its own mass the *increase* of each neighbour's running sum since the last one it
received. A lost message only delays mass: the next received running sum carries it, so
the team's total mass and weight are preserved and ``y_i / z_i`` converges to the exact
average despite losses. Windows have an id; messages from another window are ignored.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit, njit_inline
from coopmanip.estimation import layout as E
from coopmanip.robot import layout as L

__all__ = ["avg_start", "avg_step", "avg_value"]


@njit_inline
def avg_start(state: np.ndarray, win: int, v0: float, v1: float, v2: float, v3: float):
    """Open window ``win`` with this robot's initial values (up to 4 floats)."""
    state[E.S_AVGWIN] = win
    state[E.S_AVG] = v0
    state[E.S_AVG + 1] = v1
    state[E.S_AVG + 2] = v2
    state[E.S_AVG + 3] = v3
    state[E.S_AVGZ] = 1.0
    for q in range(4):
        state[E.S_SIGY + q] = 0.0
    state[E.S_SIGZ] = 0.0
    for sl in range(E.DMAX):
        b = E.S_EDGE + sl * E.EW
        for q in range(4):
            state[b + E.E_RHOY + q] = 0.0
        state[b + E.E_RHOZ] = 0.0


@njit_inline
def avg_value(state: np.ndarray, q: int) -> float:
    """Current estimate of the average of value ``q``."""
    return state[E.S_AVG + q] / state[E.S_AVGZ]


@njit
def avg_step(cfg: np.ndarray, state: np.ndarray, inbox: np.ndarray, n_in: int, nv: int):
    """One round: keep ``1/(d+1)``, publish running sums, collect neighbours' increases.

    The new running sums are written to ``state`` (S_SIGY, S_SIGZ) and go out in this
    round's message; ``nv`` values are averaged (the others are left alone).
    """
    win = state[E.S_AVGWIN]
    share = 1.0 / (cfg[E.C_DEG] + 1.0)
    # keep own share and add it to the running sums sent to every neighbour
    for q in range(nv):
        y = state[E.S_AVG + q] * share
        state[E.S_SIGY + q] += y
        state[E.S_AVG + q] = y
    zs = state[E.S_AVGZ] * share
    state[E.S_SIGZ] += zs
    state[E.S_AVGZ] = zs
    for sl in range(n_in):
        if inbox[sl, L.MSG_VALID] <= 0.0 or inbox[sl, E.MSG_AVGWIN] != win:
            continue
        b = E.S_EDGE + sl * E.EW
        for q in range(nv):
            sig = inbox[sl, E.MSG_AVG + q]
            state[E.S_AVG + q] += sig - state[b + E.E_RHOY + q]
            state[b + E.E_RHOY + q] = sig
        sig = inbox[sl, E.MSG_AVGZ]
        state[E.S_AVGZ] += sig - state[b + E.E_RHOZ]
        state[b + E.E_RHOZ] = sig
