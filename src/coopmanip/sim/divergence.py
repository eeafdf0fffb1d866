"""Where a run's state became non-finite: the engine checks its logs after every chunk.

The checked quantities (:data:`CHECKS`) are the load state, every robot's wrench and the
task's twist, against ``+-DIVERGED`` (NaN and inf included). The robots' logged memory
(estimates, diagnostics) is not checked: an estimator may legitimately hold NaN or inf
(no estimate, no signal) while the load is fine.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit
from coopmanip.sim.bundles import LogArrays
from coopmanip.sim.spec import Divergence

__all__ = ["CHECKS", "bad_quantities", "divergence_before", "first_bad_row"]

#: logged quantities (schema names) -> (field of :class:`LogArrays`, columns)
CHECKS = (
    ("v_C", "q", slice(3, 5)),
    ("omega", "q", slice(5, 6)),
    ("p_C", "q", slice(0, 2)),
    ("theta", "q", slice(2, 3)),
    ("forces", "wrench", (slice(None), slice(0, 2))),
    ("torques", "wrench", (slice(None), slice(2, 3))),
    ("v_C_ref", "task", slice(0, 2)),
    ("omega_ref", "task", slice(2, 3)),
)


@njit
def first_bad_row(j0, j1, q, wrench, task, limit):
    """The first logged sample in ``j0 .. j1 - 1`` with a value of :data:`CHECKS` (the
    load state ``q`` (K, 6), every wrench ``wrench`` (K, n, 3), the task's twist
    ``task[:, 0:3]``) not within ``+-limit`` (NaN included), or -1."""
    for j in range(j0, j1):
        for a in range(q.shape[1]):
            if not abs(q[j, a]) <= limit:
                return j
        for i in range(wrench.shape[1]):
            for a in range(3):
                if not abs(wrench[j, i, a]) <= limit:
                    return j
        for a in range(3):
            if not abs(task[j, a]) <= limit:
                return j
    return -1


def _columns(logs: LogArrays, field: str, cols: slice | tuple, rows: slice | int) -> np.ndarray:
    a = getattr(logs, field)[rows]
    if isinstance(rows, int):
        return np.asarray(a[cols])
    return a[(slice(None), *cols)] if isinstance(cols, tuple) else a[:, cols]


def bad_quantities(logs: LogArrays, j: int, limit: float) -> tuple[str, ...]:
    """The names of :data:`CHECKS` with a value beyond ``+-limit`` at sample ``j``."""
    return tuple(
        name
        for name, field, cols in CHECKS
        if not (np.abs(_columns(logs, field, cols, j)) <= limit).all()
    )


def divergence_before(logs: LogArrays, names: tuple[str, ...], t_bad: float, j: int) -> Divergence:
    """The :class:`Divergence` of a run whose samples from ``j`` on are dropped: ``names``
    the quantities gone bad at ``t_bad`` (s), the last good sample's time, and the largest
    magnitude of the first of them over the (up to) 5 samples before."""
    last = float(logs.t[j - 1]) if j > 0 else float("nan")
    growth: tuple[float, ...] = ()
    for name, field, cols in CHECKS:
        if name == names[0] and j > 0:
            a = _columns(logs, field, cols, slice(max(0, j - 5), j))
            growth = tuple(float(x) for x in np.abs(a.reshape(a.shape[0], -1)).max(axis=1))
    return Divergence(names, t_bad, last, growth)
