"""What the estimator does when a step fails: flag it, record its signal, publish nothing.

A step that ends without enough signal sets its ``DIAG_*`` bit (``estimation/layout.py``)
and records (signal, needed) in ``S_INFO``; only the first failure is flagged (what follows
is its consequence). The flags are OR-flooded through the messages (``flood_diagnosis``),
and a team with any flag publishes no estimate (NaN, ``void_estimates``) and never sets
``S_EST_OK``, so no controller starts.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit, njit_inline
from coopmanip.estimation import layout as E
from coopmanip.robot import layout as L

__all__ = ["flag_failure", "flood_diagnosis", "record_info", "void_estimates"]


@njit
def flag_failure(state: np.ndarray, bit: int) -> None:
    """Record a failed step, unless an earlier failure (own or team) is already known:
    the first failure is the cause, what follows it is its consequence."""
    if int(state[E.S_DIAGT]) == 0 and int(state[E.S_DIAG]) == 0:
        state[E.S_DIAG] = bit
        state[E.S_DIAGT] = bit


@njit_inline
def record_info(state: np.ndarray, step: int, signal: float, needed: float) -> None:
    """Record how much signal step ``step`` (1..4) saw and how much it needed."""
    state[E.S_INFO + 2 * (step - 1)] = signal
    state[E.S_INFO + 2 * (step - 1) + 1] = needed


@njit
def void_estimates(state: np.ndarray) -> None:
    """A failed estimation publishes no estimate: NaN, so no controller can use one."""
    state[L.S_EST_OK] = 0.0
    for f in (L.S_M_HAT, L.S_J_HAT, L.S_S_HAT):
        state[f] = np.nan
    for f in (E.S_ZIB, E.S_ZCB, L.S_ZI_HAT, L.S_ZC_HAT, L.S_VC_HAT):
        state[f : f + 2] = np.nan


@njit_inline
def flood_diagnosis(state: np.ndarray, inbox: np.ndarray, n_in: int, stage: int) -> None:
    """The team's diagnosis: OR the neighbours' flags into ``S_DIAGT``, so every robot
    learns of a failure within a few rounds; a failure learnt after the estimates were
    published (stage ``STAGE_TRACK``) still voids them and stops the controller."""
    dt_ = int(state[E.S_DIAGT]) | int(state[E.S_DIAG])
    for sl in range(n_in):
        if inbox[sl, L.MSG_VALID] > 0.0:
            dt_ |= int(inbox[sl, E.MSG_DIAG])
    state[E.S_DIAGT] = dt_
    if dt_ != 0 and stage == E.STAGE_TRACK and state[L.S_EST_OK] > 0.0:
        void_estimates(state)
