"""The estimator's schedule: which named stage (``estimation/layout.py``) a time is in.

The schedule (times ``T1 < T2 < T3 < T4`` and a consensus window ``W``, all in s) is
agreed before the start, so every stage's duration is decided from local information (the
clock) alone::

    STAGE_EDGES     [0, T1)            Step 1   torque excitation, fit z_ij per edge
    STAGE_CENTROID  [T1, T1+W)         Step 2.1 agree z_ij^B, centroid iterations -> z_i^B
    STAGE_S_AVG     [T1+W, T1+2W)      Step 2.1 average consensus -> S
    STAGE_J_FIT     [T1+2W, T2-W)      Step 2.3 spin excitation, regression -> J_i
    STAGE_J_AVG     [T2-W, T2)         Step 2.3 average consensus -> J
    STAGE_ZC_FIT    [T2, T3-W)         Step 3   spin + common force, LS warm start + observer
    STAGE_ZC_AVG    [T3-W, T3)         Step 3   average consensus -> z_C^B
    STAGE_M_FIT     [T3, T4-W)         Step 4   common force, regression sums of the robot
    STAGE_M_AVG     [T4-W, T4)         Step 4   average consensus of the sums -> m (team mean)
    STAGE_TRACK     [T4, ...)          tracking: psi, omega, v_C, z_i(t), z_C(t) keep updating

The stages are numbered 0..9 in this order; ``S_PHASE`` holds the paper's step index of the
current one (``PHASE_OF_STAGE``: 0..3, 4 = done).
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit
from coopmanip.estimation import layout as E

__all__ = ["PHASE_OF_STAGE", "stage_of", "stage_phase", "stage_start"]

#: the paper's step index (S_PHASE) of each stage
PHASE_OF_STAGE = (0, 1, 1, 1, 1, 2, 2, 3, 3, 4)


@njit
def stage_of(t: float, cfg: np.ndarray) -> int:
    """Stage of the schedule at time ``t`` (s; see the module docstring)."""
    t1 = cfg[E.C_T1]
    t2 = cfg[E.C_T2]
    t3 = cfg[E.C_T3]
    t4 = cfg[E.C_T4]
    w = cfg[E.C_WIN]
    if t < t1:
        return E.STAGE_EDGES
    if t < t1 + w:
        return E.STAGE_CENTROID
    if t < t1 + 2 * w:
        return E.STAGE_S_AVG
    if t < t2 - w:
        return E.STAGE_J_FIT
    if t < t2:
        return E.STAGE_J_AVG
    if t < t3 - w:
        return E.STAGE_ZC_FIT
    if t < t3:
        return E.STAGE_ZC_AVG
    if t < t4 - w:
        return E.STAGE_M_FIT
    if t < t4:
        return E.STAGE_M_AVG
    return E.STAGE_TRACK


@njit
def stage_phase(stage: int) -> float:
    """The paper's step index of a stage (``PHASE_OF_STAGE`` as a branch chain)."""
    if stage == E.STAGE_EDGES:
        return 0.0
    if stage <= E.STAGE_J_AVG:
        return 1.0
    if stage <= E.STAGE_ZC_AVG:
        return 2.0
    if stage <= E.STAGE_M_AVG:
        return 3.0
    return 4.0


@njit
def stage_start(stage: int, cfg: np.ndarray) -> float:
    """Start time of a stage, s."""
    t1 = cfg[E.C_T1]
    t2 = cfg[E.C_T2]
    t3 = cfg[E.C_T3]
    t4 = cfg[E.C_T4]
    w = cfg[E.C_WIN]
    if stage == E.STAGE_EDGES:
        return 0.0
    if stage <= E.STAGE_J_FIT:
        return t1 + (stage - 1) * w
    if stage == E.STAGE_J_AVG:
        return t2 - w
    if stage == E.STAGE_ZC_FIT:
        return t2
    if stage == E.STAGE_ZC_AVG:
        return t3 - w
    if stage == E.STAGE_M_FIT:
        return t3
    if stage == E.STAGE_M_AVG:
        return t4 - w
    return t4
