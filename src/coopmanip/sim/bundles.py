"""The engine's working arrays, grouped by concept into typed named tuples.

The compiled control step (``sim.engine``) takes these bundles instead of ~40 positional
arrays and scalars. numba accepts a ``typing.NamedTuple`` of arrays and scalars as one
argument (its fields keep their own types, read by name in compiled code), and a bundle
passed down to an inlined kernel costs nothing at run time: numba passes it as its
fields. :class:`coopmanip.sim.engine.EngineRun` builds the bundles once per run; their
arrays are modified in place by the kernels and never rebound, so the run's attributes
of the same names (``run.state``, ``run.log_q``, ...) are the same arrays.

Shapes use ``n`` (robots), ``D`` (the graph's largest degree, at least 1), ``w`` (a
message record's width, floats), ``H`` (rounds of message history kept), ``E2`` (twice
the number of edges: the CSR neighbour entries), ``K`` (logged samples) and ``F`` (the
logged state slots). Records are float64 unless stated; layouts are in
``robot/records.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from coopmanip.model.geometry import new_anchors
from coopmanip.model.load import NQ
from coopmanip.network.rounds import history_depth
from coopmanip.robot import layout as L
from coopmanip.sim.reference_kernel import reference_anchors
from coopmanip.sim.spec import SimSpec

__all__ = [
    "Clock",
    "LogArrays",
    "NetworkArrays",
    "SensorArrays",
    "TaskArrays",
    "TeamArrays",
    "bundles",
    "log_slots",
    "state_arg",
]


class Clock(NamedTuple):
    """The run's time grid: step ``k`` is at ``t0 + k dt``; the run covers steps
    ``0 .. n_steps`` (the last only senses and logs)."""

    n_steps: int  #: number of physics steps
    t0: float  #: start time, s
    dt: float  #: control (and physics) step, s


class TeamArrays(NamedTuple):
    """The robots' records, stacked by robot (row ``i`` is robot ``i``'s own)."""

    cfg: np.ndarray  #: (n, NCFG) configuration and prior knowledge (read only)
    state: np.ndarray  #: (n, NSTATE) memory, updated in place by ``robot_step``
    meas: np.ndarray  #: (n, NMEAS) this step's own sensor records (written by the sensors)
    inbox: np.ndarray  #: (n, D, w) messages delivered from the neighbours
    n_in: np.ndarray  #: (n,) int64, valid rows of each inbox (the robot's degree)
    wrench: np.ndarray  #: (n, 3) ``(f_x, f_y, tau)`` applied over the step, world frame, N, N m
    scratch: np.ndarray  #: (n, w) outgoing messages on steps that are not a round
    hist: np.ndarray  #: (H, n, w) outgoing messages of the last H rounds (ring buffer)


class NetworkArrays(NamedTuple):
    """The communication graph and the round model (``network.rounds``)."""

    indptr: np.ndarray  #: (n + 1,) int64, CSR row pointers of the neighbour lists
    indices: np.ndarray  #: (E2,) int64, CSR neighbour indices
    latency: int  #: rounds between sending and delivery (>= 1)
    loss: float  #: drop probability per delivery, in [0, 1)
    comm_period: int  #: control steps per round (a huge value when nobody listens)


class SensorArrays(NamedTuple):
    """What the sensors need besides the load state (``sim.sensors``)."""

    contacts_body: np.ndarray  #: (n, 2) contact points in the body (CoM) frame, m
    sigma: float  #: noise standard deviation per velocity component, m/s
    sensor_period: int  #: control steps per fresh sample (>= 1)
    oracle: bool  #: whether the records carry the load state Sec. III assumes known
    anchors: np.ndarray  #: (3,) the attitude's cosine anchor (``geometry.anchored_cos_sin``)


class TaskArrays(NamedTuple):
    """The desired twist ``x^d(t)``, flattened (``Reference.to_arrays``), and its value now."""

    terms: np.ndarray  #: (T, 12) one row per elementary term of the reference
    table_t: np.ndarray  #: (P,) knot times of the piecewise-linear terms, s
    table_x: np.ndarray  #: (P, 3) knot values of the piecewise-linear terms, m/s, rad/s
    task: np.ndarray  #: (NTASK,) the task record: ``x^d(t_k)``, ``xdot^d(t_k)``
    anchors: np.ndarray  #: (9 T,) the sinusoids' cosine anchors (``eval_reference``)


class LogArrays(NamedTuple):
    """The logged samples, written every ``every`` steps and at the last step."""

    every: int  #: steps between samples (>= 1)
    pos: np.ndarray  #: (1,) int64, samples written so far
    t: np.ndarray  #: (K,) sample times, s
    q: np.ndarray  #: (K, 6) load state ``[p_Cx, p_Cy, theta, v_Cx, v_Cy, omega]``
    wrench: np.ndarray  #: (K, n, 3) the robots' wrenches, world frame, N, N m
    task: np.ndarray  #: (K, 6) ``x^d`` and ``xdot^d``
    vmeas: np.ndarray  #: (K, n, 2) measured contact-point velocities, m/s
    idx: np.ndarray  #: (F,) int64, state slots logged per robot
    state: np.ndarray  #: (K, n, F) those slots of every robot's state


def state_arg(q: np.ndarray) -> np.ndarray:
    """``q`` as the per-step entry points take it (a C-contiguous float64 vector): a
    :class:`~coopmanip._jit.FixedTypesCall` does not check its arguments' types."""
    if (
        type(q) is not np.ndarray
        or q.dtype != np.float64
        or q.ndim != 1
        or not q.flags.c_contiguous
    ):
        return np.ascontiguousarray(q, dtype=np.float64).reshape(-1)
    return q


def log_slots(log_fields: dict[str, tuple[int, int]]) -> tuple[np.ndarray, dict[str, slice]]:
    """The state slots to log for ``log_fields`` (``name -> (start, width)``), in order
    (int64), and each field's columns among them."""
    idx: list[int] = []
    slices: dict[str, slice] = {}
    for name, (start, width) in log_fields.items():
        slices[name] = slice(len(idx), len(idx) + width)
        idx.extend(range(start, start + width))
    return np.array(idx, dtype=np.int64), slices


def bundles(
    spec: SimSpec,
) -> tuple[Clock, TeamArrays, NetworkArrays, SensorArrays, TaskArrays, LogArrays]:
    """Fresh working arrays of a run of ``spec``: the robots' initial records, empty
    inboxes, message history and logs (``spec.n_log`` samples)."""
    n, g, w, K = spec.n, spec.graph, int(spec.msg_width), spec.n_log
    team = TeamArrays(
        cfg=np.ascontiguousarray(spec.cfg, dtype=np.float64).copy(),
        state=np.ascontiguousarray(spec.state0, dtype=np.float64).copy(),
        meas=np.zeros((n, L.NMEAS)),
        inbox=np.zeros((n, max(g.max_degree, 1), w)),
        # own writable copies: numba types a read-only array (the graph's are) apart, and
        # tools and tests call the standalone kernels with writable ones
        n_in=np.array(g.degrees, dtype=np.int64),
        wrench=np.zeros((n, 3)),
        scratch=np.zeros((n, w)),
        hist=np.zeros((history_depth(spec.latency), n, w)),
    )
    net = NetworkArrays(
        indptr=np.array(g.indptr, dtype=np.int64),
        indices=np.array(g.indices, dtype=np.int64),
        latency=int(spec.latency),
        loss=float(spec.loss),
        comm_period=int(spec.round_period),
    )
    sensors = SensorArrays(
        contacts_body=np.ascontiguousarray(spec.load.contacts_body, dtype=np.float64),
        sigma=float(spec.sigma),
        sensor_period=int(spec.sensor_period),
        oracle=bool(spec.oracle),
        anchors=new_anchors(1),
    )
    terms, table_t, table_x = spec.reference.to_arrays()
    ref = TaskArrays(terms, table_t, table_x, np.zeros(L.NTASK), reference_anchors(terms))
    idx = log_slots(spec.log_fields)[0]
    logs = LogArrays(
        every=int(spec.log_every),
        pos=np.zeros(1, dtype=np.int64),
        t=np.zeros(K),
        q=np.zeros((K, NQ)),
        wrench=np.zeros((K, n, 3)),
        task=np.zeros((K, 6)),
        vmeas=np.zeros((K, n, 2)),
        idx=idx,
        state=np.zeros((K, n, len(idx))),
    )
    clock = Clock(int(spec.n_steps), float(spec.t0), float(spec.dt))
    return clock, team, net, sensors, ref, logs
