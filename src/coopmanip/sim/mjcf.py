"""The load as a MuJoCo model (MJCF): generation, compilation and ``coopmanip export-mjcf``.

The generated model (``load_mjcf``) is exactly what the MuJoCo backend
(:mod:`coopmanip.sim.mujoco_backend`) simulates, and what ``coopmanip export-mjcf SCENARIO
-o load.xml`` writes for users to drop into their own scenes:

- a floor plane (``geom "floor"``, z = 0) and a light;
- ``body "load"`` whose origin is the load's centre of mass C, with three joints declared in
  this order: ``slide "load_x"`` (world x), ``slide "load_y"`` (world y), ``hinge
  "load_theta"`` (world z). Declaring the slides first keeps their axes world-fixed, so
  ``qpos = [p_Cx, p_Cy, theta]`` and ``qvel = [v_Cx, v_Cy, omega]`` exactly (the CoM is at
  the joint anchor and at the body origin);
- an explicit ``<inertial>`` at the body origin: the scenario's mass m and
  ``diaginertia = "J/2 J/2 J"`` (MuJoCo requires A + B >= C of a principal inertia; only the
  z entry, J, acts on these three joints);
- the outline as a prism of thickness ``0.05 x`` the load's size, bottom 1 mm above the
  floor (the load rides on its planar joints, never on contacts): a ``box`` for a rectangle,
  a ``cylinder`` for a disk, convex ``mesh`` prisms for a polygon (a non-convex outline is
  split into triangles by ear clipping, because MuJoCo collides with a mesh's convex hull);
- one ``site "contact_i"`` per robot at its contact point C_i (body frame ``r_i``);
- floor friction as joint friction (``friction.model = "joint"``): ``damping`` (viscous,
  N s/m on the slides, N m s on the hinge) and ``frictionloss`` (Coulomb, N and N m). A
  3-DOF planar body has no normal direction, so MuJoCo contacts could not produce it;
- with ``apply = "actuators"``: three actuators per robot, ``robot{i}_fx``, ``robot{i}_fy``
  (site transmission at ``contact_i`` with ``refsite="world"``: a world-frame force at the
  contact point) and ``robot{i}_tau`` (torque about world z), ``ctrl`` = the robot's
  ``[f_x, f_y, tau]``; with ``actuator_lag > 0`` they are first-order filters
  (``dynprm`` = the time constant; ``dyntype="filter"`` with RK4, whose stages then
  integrate the activation, ``"filterexact"`` with the Euler-type integrators);
- a keyframe ``"initial"`` with the scenario's initial state.

Generating XML needs no MuJoCo; :func:`compile_model` (and the backend) import ``mujoco``
lazily and raise a :class:`~coopmanip.errors.ScenarioError` if it is missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

import numpy as np

from coopmanip.errors import ScenarioError
from coopmanip.model.load import LoadModel

if TYPE_CHECKING:
    from coopmanip.scenario.models import Scenario

__all__ = [
    "INTEGRATORS",
    "MujocoOptions",
    "compile_model",
    "export_mjcf",
    "load_mjcf",
    "options_from_scenario",
    "require_mujoco",
    "scenario_mjcf",
]

#: Scenario names of MuJoCo's integrators (``physics.mujoco.integrator``) -> MJCF names.
INTEGRATORS = {"RK4": "RK4", "Euler": "Euler", "implicitfast": "implicitfast"}

#: Body, joint and site names in the generated model.
BODY = "load"
JOINTS = ("load_x", "load_y", "load_theta")


@dataclass(frozen=True)
class MujocoOptions:
    """Options of the MuJoCo backend (``[physics.mujoco]`` of a scenario).

    Attributes
    ----------
    integrator : MuJoCo integrator, one of :data:`INTEGRATORS`.
    apply : how the robots' wrenches reach MuJoCo: ``"xfrc"`` (their sum as one
        ``xfrc_applied`` force and torque about the CoM, recomputed every physics substep)
        or ``"actuators"`` (3 actuators per robot at its contact site).
    coulomb, coulomb_rot : floor Coulomb friction (joint ``frictionloss``), N and N m.
    viscous, viscous_rot : floor viscous friction (joint ``damping``), N s/m and N m s.
    friction_model : ``"joint"`` (the only model: damping/frictionloss on the 3 joints).
    actuator_lag : first-order time constant of each robot's actuators, s, ``(n,)``
        (0 = no lag). Physics side only: robots do not know it.
    payload_time, payload_mass, payload_inertia : payload change (step in m and/or J) at
        ``payload_time`` s; ``None`` = no change. Physics side only.
    torque_rule : ``"xfrc"`` only: the attitude at which a substep's torque about the CoM
        is evaluated, ``"midpoint"`` (``theta + omega h / 2``, second order in h) or
        ``"start"`` (``theta`` at the substep's start, first order).
    """

    integrator: str = "RK4"
    apply: str = "xfrc"
    coulomb: float = 0.0
    coulomb_rot: float = 0.0
    viscous: float = 0.0
    viscous_rot: float = 0.0
    friction_model: str = "joint"
    actuator_lag: tuple[float, ...] | float = 0.0
    payload_time: float | None = None
    payload_mass: float | None = None
    payload_inertia: float | None = None
    torque_rule: str = "midpoint"

    def lag(self, n: int) -> np.ndarray:
        """Per-robot actuator time constants, ``(n,)`` s."""
        lag = np.asarray(self.actuator_lag, dtype=np.float64)
        return np.full(n, float(lag)) if lag.ndim == 0 else lag.copy()

    @property
    def has_payload_change(self) -> bool:
        return self.payload_time is not None


def options_from_scenario(s: Scenario) -> MujocoOptions:
    """The :class:`MujocoOptions` of a resolved scenario (``physics.mujoco``)."""
    mj = s.physics.mujoco
    fr = mj.friction
    pc = mj.payload_change
    lag = mj.actuator_lag
    return MujocoOptions(
        integrator=mj.integrator,
        apply=mj.apply,
        coulomb=fr.coulomb,
        coulomb_rot=fr.coulomb_rot,
        viscous=fr.viscous,
        viscous_rot=fr.viscous_rot,
        friction_model=fr.model,
        actuator_lag=tuple(lag) if isinstance(lag, tuple) else float(lag),
        payload_time=pc.time,
        payload_mass=pc.mass,
        payload_inertia=pc.inertia,
    )


def require_mujoco():
    """Import and return the ``mujoco`` module, or raise a one-line user error."""
    try:
        import mujoco
    except ImportError:
        raise ScenarioError(
            "physics.engine",
            "'mujoco' needs the mujoco package: pip install 'coopmanip[mujoco]'",
        ) from None
    return mujoco


# ----------------------------------------------------------------------------------------
# geometry
# ----------------------------------------------------------------------------------------


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _is_convex(poly: np.ndarray) -> bool:
    V = poly.shape[0]
    return all(_cross(poly[i], poly[(i + 1) % V], poly[(i + 2) % V]) >= -1e-12 for i in range(V))


def _ear_clip(poly: np.ndarray) -> list[np.ndarray]:
    """Triangles (3, 2) of a simple counter-clockwise polygon, by ear clipping."""
    idx = list(range(poly.shape[0]))
    tris: list[np.ndarray] = []
    guard = 0
    while len(idx) > 3 and guard < 10 * poly.shape[0] ** 2:
        guard += 1
        m = len(idx)
        for j in range(m):
            i0, i1, i2 = idx[(j - 1) % m], idx[j], idx[(j + 1) % m]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if _cross(a, b, c) <= 1e-15:
                continue  # reflex (or degenerate) vertex: not an ear
            inside = False
            for k in idx:
                if k in (i0, i1, i2):
                    continue
                p = poly[k]
                if _cross(a, b, p) >= 0 and _cross(b, c, p) >= 0 and _cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append(np.array([a, b, c]))
                del idx[j]
                break
        else:  # pragma: no cover - only for degenerate input
            break
    tris.append(poly[idx[:3]])
    return tris


def _is_box(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``(centre, half_sizes)`` if ``poly`` is an axis-aligned rectangle."""
    if poly.shape[0] != 4:
        return None
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    scale = float(np.max(hi - lo))
    for p in poly:
        on_x = min(abs(p[0] - lo[0]), abs(p[0] - hi[0])) <= 1e-12 * scale
        on_y = min(abs(p[1] - lo[1]), abs(p[1] - hi[1])) <= 1e-12 * scale
        if not (on_x and on_y):
            return None
    return (lo + hi) / 2, (hi - lo) / 2


def _f(x: float) -> str:
    return repr(float(x))


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def _geoms(outline: np.ndarray, disk: tuple[np.ndarray, float] | None, half_t: float):
    """(asset lines, geom lines) of the load's outline, body frame, thickness 2 half_t."""
    style = 'rgba="0.55 0.6 0.7 1"'
    if disk is not None:
        c, r = disk
        return [], [
            f'<geom name="load_shape" type="cylinder" pos="{_vec([*c, 0.0])}" '
            f'size="{_f(r)} {_f(half_t)}" {style}/>'
        ]
    box = _is_box(outline)
    if box is not None:
        c, h = box
        return [], [
            f'<geom name="load_shape" type="box" pos="{_vec([*c, 0.0])}" '
            f'size="{_vec([*h, half_t])}" {style}/>'
        ]
    parts = [outline] if _is_convex(outline) else _ear_clip(outline)
    assets, geoms = [], []
    for j, part in enumerate(parts):
        verts = [[x, y, z] for z in (-half_t, half_t) for x, y in part]
        name = "load_shape" if len(parts) == 1 else f"load_shape_{j}"
        assets.append(f'<mesh name="{name}" vertex="{_vec(np.ravel(verts))}"/>')
        geoms.append(f'<geom name="{name}" type="mesh" mesh="{name}" {style}/>')
    return assets, geoms


# ----------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------


def load_mjcf(
    load: LoadModel,
    q0: np.ndarray,
    dt: float,
    options: MujocoOptions | None = None,
    *,
    substeps: int = 1,
    disk: tuple[np.ndarray, float] | None = None,
    name: str = "coopmanip_load",
) -> str:
    """The MJCF text of the load (see the module docstring for its contents).

    Parameters
    ----------
    load : the true load (mass, inertia, body-frame contacts and outline).
    q0 : (6,) initial state ``[p_Cx, p_Cy, theta, v_Cx, v_Cy, omega]`` (keyframe "initial").
    dt : control step, s; the model's timestep is ``dt / substeps``.
    options : :class:`MujocoOptions` (integrator, friction, lag, how wrenches are applied).
    disk : ``(centre_body, radius)`` to draw a disk as a cylinder instead of its polygon.
    name : model name.
    """
    opt = options or MujocoOptions()
    if opt.integrator not in INTEGRATORS:
        raise ScenarioError("physics.mujoco.integrator", f"unknown integrator {opt.integrator!r}")
    m, J = float(load.mass), float(load.inertia)
    rb = np.asarray(load.contacts_body, dtype=np.float64)
    outline = np.asarray(load.outline_body, dtype=np.float64)
    size = float(np.max(np.ptp(np.vstack([outline, rb]), axis=0)))
    half_t = max(0.025 * size, 5e-4)
    z0 = half_t + 1e-3
    q0 = np.asarray(q0, dtype=np.float64)
    assets, geoms = _geoms(outline, disk, half_t)
    fr = [
        (opt.viscous, opt.coulomb),
        (opt.viscous, opt.coulomb),
        (opt.viscous_rot, opt.coulomb_rot),
    ]
    joints = []
    for jn, kind, axis, (damp, floss) in zip(
        JOINTS, ("slide", "slide", "hinge"), ("1 0 0", "0 1 0", "0 0 1"), fr, strict=True
    ):
        extra = ""
        if damp > 0:
            extra += f' damping="{_f(damp)}"'
        if floss > 0:
            extra += f' frictionloss="{_f(floss)}"'
        joints.append(f'<joint name="{jn}" type="{kind}" axis="{axis}" pos="0 0 0"{extra}/>')
    sites = [
        f'<site name="contact_{i}" pos="{_vec([x, y, half_t])}" size="{_f(0.01 * size)}" '
        f'rgba="0.85 0.2 0.2 1"/>'
        for i, (x, y) in enumerate(rb)
    ]
    actuators: list[str] = []
    if opt.apply == "actuators":
        lag = opt.lag(load.n)
        # Measured (mujoco 4.0.1): with RK4, "filterexact" activations are updated outside
        # the RK4 stages (first order in h); "filter" is integrated by RK4 (4th order).
        dyntype = "filter" if opt.integrator == "RK4" else "filterexact"
        for i in range(load.n):
            dyn = f' dyntype="{dyntype}" dynprm="{_f(lag[i])}"' if lag[i] > 0 else ""
            for comp, gear in (("fx", "1 0 0 0 0 0"), ("fy", "0 1 0 0 0 0")):
                actuators.append(
                    f'<general name="robot{i}_{comp}" site="contact_{i}" refsite="world" '
                    f'gear="{gear}"{dyn}/>'
                )
            actuators.append(f'<general name="robot{i}_tau" joint="load_theta" gear="1"{dyn}/>')
    notes = [
        f"generated by coopmanip: load mass {m:g} kg, inertia {J:g} kg m^2 about its CoM",
        "qpos = [p_Cx, p_Cy, theta], qvel = [v_Cx, v_Cy, omega] (CoM at the body origin)",
    ]
    if opt.has_payload_change:
        notes.append(
            f"payload change at t = {opt.payload_time:g} s (applied by coopmanip at run "
            f"time): mass {opt.payload_mass if opt.payload_mass is not None else m:g} kg, "
            f"inertia {opt.payload_inertia if opt.payload_inertia is not None else J:g}"
        )
    ind = "\n      "
    lines = [
        f"<mujoco model={quoteattr(name)}>",
        *[f"  <!-- {t.replace('--', '- -')} -->" for t in notes],
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{_f(dt / substeps)}" integrator="{INTEGRATORS[opt.integrator]}"/>',
        "  <asset>",
        *[f"    {a}" for a in assets],
        "  </asset>",
        "  <worldbody>",
        f'    <light name="sun" pos="0 0 {_f(4 * size)}" dir="0 0 -1" directional="true"/>',
        f'    <geom name="floor" type="plane" size="{_vec([10 * size, 10 * size, 0.1])}" '
        'rgba="0.8 0.8 0.8 1"/>',
        '    <site name="world" pos="0 0 0" size="0.001"/>',
        f'    <body name="{BODY}" pos="0 0 {_f(z0)}">',
        "      " + ind.join(joints),
        f'      <inertial pos="0 0 0" mass="{_f(m)}" diaginertia="{_vec([J / 2, J / 2, J])}"/>',
        "      " + ind.join(geoms),
        "      " + ind.join(sites),
        "    </body>",
        "  </worldbody>",
    ]
    if actuators:
        lines += ["  <actuator>", *[f"    {a}" for a in actuators], "  </actuator>"]
    lines += [
        "  <keyframe>",
        f'    <key name="initial" qpos="{_vec(q0[:3])}" qvel="{_vec(q0[3:6])}"/>',
        "  </keyframe>",
        "</mujoco>",
    ]
    if not assets:
        lines = [x for x in lines if x not in ("  <asset>", "  </asset>")]
    return "\n".join(lines) + "\n"


def scenario_mjcf(s: Scenario, options: MujocoOptions | None = None) -> str:
    """The MJCF text of a resolved scenario's load (with its ``physics.mujoco`` options)."""
    from coopmanip.scenario.build import build_load

    built = build_load(s)
    ini = s.load.initial
    q0 = np.array([*ini.position, ini.theta, *ini.velocity, ini.omega])
    disk = None
    if built.shape.kind == "disk":
        disk = (-np.asarray(built.com_shape, dtype=np.float64), float(built.shape.radius))
    return load_mjcf(
        built.model,
        q0,
        s.dt,
        options or options_from_scenario(s),
        substeps=s.physics.substeps,
        disk=disk,
        name=s.name or "coopmanip_load",
    )


def compile_model(xml: str):
    """``mujoco.MjModel`` from MJCF text (imports mujoco)."""
    mujoco = require_mujoco()
    return mujoco.MjModel.from_xml_string(xml)


def export_mjcf(s: Scenario, path: str | Path, *, check: bool = True) -> Path:
    """Write the scenario's MJCF to ``path``; if ``check`` and mujoco is installed, load it
    back with ``mujoco.MjModel.from_xml_path`` to make sure it compiles."""
    p = Path(path)
    xml = scenario_mjcf(s)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(xml, encoding="utf-8")
    if check:
        try:
            import mujoco
        except ImportError:
            return p
        mujoco.MjModel.from_xml_path(str(p))
    return p
