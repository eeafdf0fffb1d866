"""Turn a typed :class:`~coopmanip.scenario.models.Scenario` into a
:class:`~coopmanip.sim.engine.SimSpec`.

This is where the physics (the true load) and the robots' configuration are separated:
``build_load`` makes the physics; ``build_robot_cfg`` writes what each robot is given. For
the partial controller of Sec. III that includes the load parameters (from the truth, or
from ``controller.knowledge`` to study mismatch); a robot never receives anything else
about the load.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coopmanip.errors import ScenarioError
from coopmanip.estimation import layout as E
from coopmanip.estimation.robot import init_state
from coopmanip.model.load import LoadModel
from coopmanip.model.shapes import (
    Shape,
    ShapeError,
    boundary_points,
    contains,
    disk,
    mass_properties,
    polygon,
    rectangle,
    segment_distance,
)
from coopmanip.network.graph import CommGraph, GraphError, build_graph
from coopmanip.robot import layout as L
from coopmanip.scenario import models as M
from coopmanip.sim.engine import SimSpec
from coopmanip.sim.reference import Constant, PiecewiseLinear, Reference, Sinusoid, Sum

__all__ = [
    "BuiltLoad",
    "build_load",
    "build_graph_for",
    "build_reference",
    "build_robot_cfg",
    "build_shape",
    "build_spec",
]

CONTROLLER_CODES = {"none": L.CTRL_NONE, "partial": L.CTRL_PARTIAL, "robust": L.CTRL_ROBUST}
SMOOTH_CODES = {"none": L.SMOOTH_NONE, "layer": L.SMOOTH_LAYER, "tanh": L.SMOOTH_TANH}


def _shape_error(exc: ValueError) -> ScenarioError:
    field, sep, problem = str(exc).partition(": ")
    return ScenarioError(field if sep else "load", problem if sep else str(exc))


@dataclass(frozen=True)
class BuiltLoad:
    """The true load: model (body frame at the CoM) plus the shape-frame data it came from."""

    model: LoadModel
    shape: Shape
    com_shape: np.ndarray  #: CoM in the shape frame, m
    contacts_shape: np.ndarray  #: contact points in the shape frame, (n, 2) m


def build_shape(ld: M.Load) -> Shape:
    """The outline of a load section (shape frame, m); errors name ``load.*`` fields."""
    if isinstance(ld, M.RectangleLoad):
        return rectangle(ld.length, ld.width, field="load")
    if isinstance(ld, M.DiskLoad):
        return disk(ld.radius, field="load")
    return polygon(ld.vertices, field="load")


def build_reference(ref: M.Reference) -> Reference:
    """The :class:`~coopmanip.sim.reference.Reference` of a typed reference section."""
    if isinstance(ref, M.ConstantRef):
        return Constant(ref.value)
    if isinstance(ref, M.SinusoidRef):
        return Sinusoid(ref.amplitude, ref.frequency_hz, ref.phase, ref.offset)
    if isinstance(ref, M.TableRef):
        return PiecewiseLinear(np.array(ref.times), np.array(ref.values), ref.smoothing)
    return Sum(tuple(build_reference(t) for t in ref.terms))


def build_load(s: M.Scenario) -> BuiltLoad:
    """The load model of a resolved scenario; errors name the scenario field."""
    ld = s.load
    try:
        with np.errstate(all="ignore"):  # absurd sizes are refused below, not warned about
            shape = build_shape(ld)
            mp = mass_properties(shape, ld.mass, com=ld.com, inertia=ld.inertia, prefix="load")
    except ShapeError as exc:
        raise _shape_error(exc) from None
    extent = float(np.max(np.abs(shape.outline))) if np.isfinite(shape.outline).all() else np.inf
    com_ok = np.isfinite(np.asarray(mp.com, dtype=float)).all()
    if not (extent <= MAX_EXTENT and com_ok and np.isfinite(mp.inertia) and mp.inertia > 0):
        key = {"rectangle": "length", "disk": "radius", "polygon": "vertices"}[shape.kind]
        raise ScenarioError(
            f"load.{key}",
            f"the load's outline reaches {extent:.3g} m from its origin and its inertia is "
            f"{float(mp.inertia):.3g} kg m^2; sizes up to {MAX_EXTENT:g} m with a finite, "
            "positive inertia are supported",
        )
    n = s.team.n
    g = s.grasp
    if g.placement == "explicit":
        pts = np.asarray(g.points, dtype=np.float64)
        _check_on_load(shape, pts)
    else:
        pts = boundary_points(shape, n, start=g.start)
    com = np.asarray(mp.com, dtype=np.float64)
    contacts_body = pts - com
    z = contacts_body - contacts_body.mean(axis=0)
    S = float(np.sum(z**2))
    scale = max(float(np.max(np.abs(shape.outline))), 1e-300)
    if not S > 1e-18 * scale**2 * n and not s.estimator.enabled:
        raise ScenarioError(
            "grasp",
            "all contact points coincide (S = sum |z_i|^2 = 0): the control law (3) is "
            "undefined (Remark III.1); place the contacts apart",
        )
    model = LoadModel(
        mass=float(mp.mass),
        inertia=float(mp.inertia),
        contacts_body=contacts_body,
        outline_body=np.asarray(shape.outline, dtype=np.float64) - com,
    )
    return BuiltLoad(model=model, shape=shape, com_shape=com, contacts_shape=pts)


#: largest distance of the load's outline from its shape-frame origin, m
MAX_EXTENT = 1e6
#: how far outside the outline a contact may be, as a fraction of the load's diameter
CONTACT_TOLERANCE = 0.01


def _check_on_load(shape: Shape, pts: np.ndarray) -> None:
    """Explicit contacts must be on the load: inside its outline or within
    ``CONTACT_TOLERANCE`` of its diameter outside it."""
    outline = np.asarray(shape.outline, dtype=np.float64)
    diameter = float(np.max(np.linalg.norm(outline[:, None] - outline[None], axis=-1)))
    tol = CONTACT_TOLERANCE * diameter
    outside = ~contains(shape, pts)
    if not outside.any():
        return
    idx = np.flatnonzero(outside)
    dist = segment_distance(pts[idx], outline)
    if shape.kind == "disk":
        dist = np.hypot(pts[idx, 0], pts[idx, 1]) - float(shape.params["radius"])
    far = np.flatnonzero(dist > tol)
    if far.size:
        i = int(idx[far[0]])
        raise ScenarioError(
            f"grasp.points[{i}]",
            f"{pts[i].tolist()} is {float(dist[far[0]]):.3g} m outside the load's outline "
            f"(shape frame, m); a contact must be on the load (at most {tol:.3g} m outside, "
            f"{CONTACT_TOLERANCE:.0%} of its diameter)",
        )


def build_graph_for(s: M.Scenario, contacts_shape: np.ndarray) -> CommGraph:
    """The communication graph of a resolved scenario (disk graphs use contact positions)."""
    gr = s.graph
    kw: dict[str, Any] = gr.model_dump(exclude={"kind"}, exclude_none=True)
    if "edges" in kw:
        kw["edges"] = [list(e) for e in kw["edges"]]
    if isinstance(gr, M.DiskGraph):
        kw["points"] = contacts_shape
    try:
        return build_graph(gr.kind, s.team.n, **kw)
    except GraphError as exc:
        raise ScenarioError("graph", str(exc)) from None


def control_start(s: M.Scenario) -> float:
    """When the controller starts acting, s (``controller.start``, default 0 or ``t4``)."""
    if s.controller.start is not None:
        return float(s.controller.start)
    return float(s.estimator.t4) if s.estimator.enabled else 0.0


def build_robot_cfg(s: M.Scenario, built: BuiltLoad, graph: CommGraph) -> np.ndarray:
    """Each robot's configuration record ``(n, NCFG)`` (see ``robot/layout.py``).

    Without the estimator, the load parameters (true, or ``controller.knowledge``) are
    given to the robots, as Sec. III assumes. With it, nothing about the load is: only the
    schedule and gains of the estimator, the team size and the robot's own degree.
    """
    n = s.team.n
    c = s.controller
    est = s.estimator
    cfg = np.zeros((n, L.NCFG if est.enabled else L.NCFG_CORE))  # narrow: cache
    cfg[:, L.C_INDEX] = np.arange(n)
    cfg[:, L.C_N] = n
    cfg[:, L.C_CONTROLLER] = CONTROLLER_CODES[c.type]
    cfg[:, L.C_TWIST_SOURCE] = L.TWIST_SENSORS if c.twist_source == "sensors" else 0
    cfg[:, L.C_KV] = c.kv
    cfg[:, L.C_KW] = c.kw
    cfg[:, L.C_T_CONTROL] = control_start(s)
    cfg[:, L.C_DT] = s.dt
    cfg[:, L.C_RHO] = c.rho
    cfg[:, L.C_RHO_XD] = c.rho_xd
    cfg[:, L.C_SMOOTH] = SMOOTH_CODES[c.smoothing]
    cfg[:, L.C_DELTA] = c.delta
    cfg[:, L.C_FMAX] = c.force_limit
    cfg[:, L.C_XHAT_TAU] = c.xhat_tau
    if est.enabled:
        noisy = s.sensors.sigma > 0.0
        cfg[:, L.C_ESTIMATOR] = 1.0
        cfg[:, E.C_T1] = est.t1
        cfg[:, E.C_T2] = est.t2
        cfg[:, E.C_T3] = est.t3
        cfg[:, E.C_T4] = est.t4
        cfg[:, E.C_WIN] = est.window
        cfg[:, E.C_TAU0] = est.torque
        cfg[:, E.C_KZ] = est.kz
        cfg[:, E.C_JTAU] = est.j_torque
        cfg[:, E.C_NU] = est.nu
        cfg[:, E.C_FBAR] = est.fbar
        cfg[:, E.C_GMAX] = est.gain_max
        cfg[:, E.C_NUF] = est.nuf
        ft = est.filter_tau
        cfg[:, E.C_FTAU] = (0.25 if noisy else 0.0) if ft < 0 else ft
        cfg[:, E.C_K1] = est.k1
        cfg[:, E.C_COBS] = est.c_obs
        g = est.neighbour_gain
        cfg[:, E.C_PSI_GAIN] = (0.5 if noisy else 0.0) if g < 0 else g
        cfg[:, E.C_PSI_TAU] = est.attitude_tau
        cfg[:, E.C_PSI_VREF] = 2.0 * s.sensors.sigma
        cfg[:, E.C_LAT] = s.network.latency
        cfg[:, E.C_SIG] = s.sensors.sigma
        cfg[:, E.C_DEG] = graph.degrees
        return cfg
    kn = c.knowledge
    m = built.model.mass if kn.mass is None else kn.mass
    J = built.model.inertia if kn.inertia is None else kn.inertia
    com = np.asarray(built.com_shape if kn.com is None else kn.com, dtype=np.float64)
    rb = built.contacts_shape - com  # contacts as the robots believe them, body frame
    g0 = rb.mean(axis=0)
    z = rb - g0
    cfg[:, L.C_M] = m
    cfg[:, L.C_J] = J
    cfg[:, L.C_S] = float(np.sum(z**2))
    cfg[:, L.C_ZI : L.C_ZI + 2] = z
    cfg[:, L.C_ZC : L.C_ZC + 2] = g0
    return cfg


#: per-robot state logged when the estimator runs: name -> (first index, width)
ESTIMATOR_LOG_FIELDS = {
    "m_hat": (L.S_M_HAT, 1),
    "J_hat": (L.S_J_HAT, 1),
    "S_hat": (L.S_S_HAT, 1),
    "z_i_hat": (L.S_ZI_HAT, 2),
    "z_C_hat": (L.S_ZC_HAT, 2),
    "v_C_hat": (L.S_VC_HAT, 2),
    "omega_hat": (L.S_W_HAT, 1),
    "phase": (L.S_PHASE, 1),
    "est_diag": (E.S_DIAG, 1),
    "est_info": (E.S_INFO, E.NINFO),
    "est_gain": (E.S_GAINL, 1),
}


def build_spec(s: M.Scenario) -> SimSpec:
    """A ready-to-run :class:`SimSpec` from a resolved scenario."""
    built = build_load(s)
    graph = build_graph_for(s, built.contacts_shape)
    n = s.team.n
    ini = s.load.initial
    q0 = np.array([*ini.position, ini.theta, *ini.velocity, ini.omega], dtype=np.float64)
    n_steps = int(round(s.duration / s.dt))
    est = s.estimator.enabled
    if est and graph.max_degree > E.DMAX:
        raise ScenarioError(
            "graph", f"max degree {graph.max_degree} exceeds {E.DMAX}, the estimator's limit"
        )
    # a robot without the estimator uses only the core fields: a narrow record keeps a
    # large team's state in cache (measured 101 -> see benchmarks ns per robot-step)
    state0 = np.zeros((n, L.NSTATE if est else L.NSTATE_CORE))
    log_fields = {"x_hat": (L.S_XHAT, 3), "saturated": (L.S_SAT, 1)}
    if est:
        for i in range(n):
            init_state(state0[i])
        log_fields.update(ESTIMATOR_LOG_FIELDS)
    return SimSpec(
        load=built.model,
        q0=q0,
        graph=graph,
        cfg=build_robot_cfg(s, built, graph),
        state0=state0,
        msg_width=E.MSG_WIDTH_EST if est else L.MSG_WIDTH_CORE,
        reference=build_reference(s.reference),
        dt=s.dt,
        n_steps=n_steps,
        substeps=s.physics.substeps,
        sigma=s.sensors.sigma,
        sensor_period=s.sensors.period_steps,
        oracle=not est,
        latency=s.network.latency,
        loss=s.network.loss,
        comm_period=s.network.period_steps,
        log_every=s.log.every,
        seed=s.seed,
        log_fields=log_fields,
        t_control=control_start(s),
        listens=est or s.controller.twist_source == "sensors",
    )
