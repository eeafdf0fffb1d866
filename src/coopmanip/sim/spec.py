"""What a run is given and what it returns: :class:`SimSpec` (plain arrays and objects,
no TOML), :class:`RunArrays` (the results-schema arrays) and :class:`Divergence` (where a
run stopped when its state stopped being finite). Used by every physics backend
(``sim.engine``, ``sim.mujoco_backend``, the networked world)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from coopmanip.model.load import LoadModel
from coopmanip.network.graph import CommGraph
from coopmanip.robot import layout as L
from coopmanip.sim.reference import Reference

__all__ = ["DIVERGED", "Divergence", "Progress", "RunArrays", "SimSpec"]

#: Called as ``progress(done_steps, total_steps)`` after every chunk.
Progress = Callable[[int, int], None]


#: a logged magnitude beyond this (SI units) counts as diverged, like inf and NaN: no
#: physical state of a run comes near it, and its squares would overflow in the metrics
DIVERGED = 1e100


@dataclass(frozen=True)
class Divergence:
    """Where a run stopped because its state stopped being finite (or exceeded
    :data:`DIVERGED`).

    ``quantities``: the logged arrays (schema names) that hold a non-finite value at the
    first bad sample (or the load state, when only the state between two samples went
    bad); ``time``: that sample's time, s; ``last_good_time``: the time of the last
    finite sample kept (NaN if none); ``growth``: ``|x|`` of the first quantity at the
    last kept samples, to show how it grew (SI units).
    """

    quantities: tuple[str, ...]
    time: float
    last_good_time: float
    growth: tuple[float, ...] = ()

    def describe(self) -> str:
        """One line: which quantity went non-finite at what time."""
        q = ", ".join(self.quantities)
        text = f"{q} became non-finite (or beyond {DIVERGED:g}) at t = {self.time:.6g} s"
        if math.isfinite(self.last_good_time):
            text += f" (saved up to t = {self.last_good_time:.6g} s"
            g = [x for x in self.growth if math.isfinite(x)]
            if len(g) >= 2 and g[0] > 0:
                text += f"; |{self.quantities[0]}| grew from {g[0]:.3g} to {g[-1]:.3g}"
            text += ")"
        return text


class RunArrays(dict):
    """The engine's output arrays (a ``dict``), with ``divergence`` set (a
    :class:`Divergence`) when the run stopped at its first non-finite state."""

    divergence: Divergence | None = None


@dataclass
class SimSpec:
    """Everything a run needs, as plain arrays and objects (no TOML involved).

    Attributes
    ----------
    load : LoadModel
        True mass properties and body-frame geometry (the physics).
    q0 : (6,) initial load state ``[p_Cx, p_Cy, theta, v_Cx, v_Cy, omega]``.
    graph : CommGraph
        Communication graph.
    cfg : (n, NCFG) per-robot configuration records.
    state0 : (n, NSTATE) per-robot initial memory.
    msg_width : width of a message record, floats.
    reference : Reference
        Desired twist ``x^d(t)``.
    dt : control (and physics) step, s.
    n_steps : number of steps; the run covers ``[t0, t0 + n_steps dt]``.
    substeps : RK4 substeps of the rotation per step.
    sigma : sensor noise standard deviation per component, m/s.
    sensor_period : control steps per sensor sample (>= 1).
    oracle : whether robots receive the load state Sec. III assumes known.
    latency, loss, comm_period : network rounds (see ``network.rounds``).
    listens : whether any robot reads its inbox (if not, rounds are skipped).
    log_every : steps between logged samples.
    seed : seed of the run.
    log_fields : per-robot state slices to log, ``name -> (start, width)``.
    t0 : start time, s.
    """

    load: LoadModel
    q0: np.ndarray
    graph: CommGraph
    cfg: np.ndarray
    state0: np.ndarray
    msg_width: int
    reference: Reference
    dt: float
    n_steps: int
    substeps: int = 1
    sigma: float = 0.0
    sensor_period: int = 1
    oracle: bool = True
    latency: int = 1
    loss: float = 0.0
    comm_period: int = 1
    log_every: int = 1
    seed: int = 0
    log_fields: dict[str, tuple[int, int]] = field(default_factory=lambda: {"x_hat": (L.S_XHAT, 3)})
    t0: float = 0.0
    t_control: float = float("nan")
    #: False when no robot reads its inbox (e.g. the partial law on exact knowledge): the
    #: engine then skips message delivery, which nobody would see
    listens: bool = True

    @property
    def n(self) -> int:
        """Team size."""
        return self.load.n

    @property
    def round_period(self) -> int:
        """Control steps per delivered round (effectively never when nobody listens)."""
        return int(self.comm_period) if self.listens else 1 << 62

    @property
    def n_log(self) -> int:
        """Number of logged samples K."""
        return self.n_steps // self.log_every + 1 + (1 if self.n_steps % self.log_every else 0)
