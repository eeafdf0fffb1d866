"""The scenario as typed, immutable objects (pydantic v2 models).

:class:`Scenario` is what :func:`coopmanip.scenario.loader.load_scenario` returns: every
default filled in, every value checked, nothing mutable. Its sections are frozen models;
the fields that select a kind are tagged (discriminated) unions:

- ``load`` -- :class:`RectangleLoad` | :class:`DiskLoad` | :class:`PolygonLoad` (tag ``shape``);
- ``graph`` -- one model per ``kind`` (:class:`LineGraph` ... :class:`RandomGraph`);
- ``reference`` -- :class:`ConstantRef` | :class:`SinusoidRef` | :class:`TableRef` |
  :class:`SumRef` (tag ``type``; a sum holds references).

Units are SI and stated in each field's description (``[m]``, ``[s]``, ...); planar vectors
are in the frame the description names (shape frame or world frame W).

The models describe the scenario *file*: :func:`scenario_json_schema` is their JSON Schema
(``coopmanip schema``). Parsing a raw table goes through
:func:`coopmanip.scenario.schema.validate`, which turns pydantic's errors into the one-line
:class:`~coopmanip.errors.ScenarioError` form (field path, what is allowed, what was given).
:meth:`Scenario.as_dict` is the resolved table (the input of
:func:`~coopmanip.scenario.loader.scenario_hash` and of ``coopmanip show``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    FiniteFloat,
    WithJsonSchema,
    model_validator,
)

from coopmanip.errors import ScenarioError

__all__ = [
    "Scenario",
    "Load",
    "RectangleLoad",
    "DiskLoad",
    "PolygonLoad",
    "Initial",
    "Team",
    "Grasp",
    "Graph",
    "LineGraph",
    "RingGraph",
    "StarGraph",
    "CompleteGraph",
    "GridGraph",
    "DiskGraph",
    "EdgesGraph",
    "RandomGraph",
    "Sensors",
    "Network",
    "Reference",
    "ConstantRef",
    "SinusoidRef",
    "TableRef",
    "SumRef",
    "Knowledge",
    "Controller",
    "Estimator",
    "Friction",
    "PayloadChange",
    "Mujoco",
    "Physics",
    "Log",
    "KIND_MODELS",
    "KIND_TAGS",
    "kind_fields",
]

#: largest seed (numpy's SeedSequence takes any int >= 0; 2**63 - 1 keeps it an int64)
_SEED_MAX = 2**63 - 1


# --------------------------------------------------------------------------------------
# field helpers: the constraints live in pydantic's metadata (JSON Schema and the
# messages of coopmanip.scenario.schema both read them from there)
# --------------------------------------------------------------------------------------


def _integral(v: Any) -> Any:
    """An integral float (``3.0``) is the integer it names; anything else is left as is."""
    if isinstance(v, float) and not isinstance(v, bool) and v.is_integer():
        return int(v)
    return v


def _listlike(v: Any) -> Any:
    """TOML arrays (lists) become tuples, so that the models are immutable."""
    return tuple(v) if isinstance(v, list) else v


def _desc(doc: str, unit: str) -> str:
    return f"{doc} [{unit}]" if unit else doc


def num(
    default: Any = ...,
    doc: str = "",
    unit: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """A finite float field (unit in the description and in ``x-unit``)."""
    extra: Any = {"x-unit": unit} if unit else None
    return Field(  # type: ignore[misc]  # (mypy gives up on the overloads' unions)
        default, description=_desc(doc, unit), gt=gt, ge=ge, lt=lt, le=le,
        allow_inf_nan=False, json_schema_extra=extra,
    )  # fmt: skip


def integer(
    default: Any = ..., doc: str = "", *, ge: int | None = None, le: int | None = None
) -> Any:
    """An integer field (an integral float such as ``3.0`` is accepted as ``3``)."""
    return Field(default, description=doc, ge=ge, le=le)


Int = Annotated[int, BeforeValidator(_integral)]
Vec2 = Annotated[tuple[FiniteFloat, FiniteFloat], BeforeValidator(_listlike)]
Vec3 = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat], BeforeValidator(_listlike)]
Points = Annotated[tuple[Vec2, ...], BeforeValidator(_listlike), Field(min_length=1)]
Pair = Annotated[tuple[int, int], BeforeValidator(_listlike)]
Edges = Annotated[tuple[Pair, ...], BeforeValidator(_listlike)]
Floats = Annotated[tuple[FiniteFloat, ...], BeforeValidator(_listlike)]


class _Model(BaseModel):
    """Frozen, strict (no string-to-number coercion), unknown keys refused."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)


def _section() -> Any:
    """A sub-table that may be absent (then all its defaults)."""
    return Field(default_factory=dict, validate_default=True)


def _with_tag(key: str, default: str) -> Any:
    """Before-validator of a tagged union whose tag may be omitted (then ``default``)."""

    def fill(v: Any) -> Any:
        if isinstance(v, dict) and key not in v:
            return {key: default, **v}
        return v

    return BeforeValidator(fill)


# --------------------------------------------------------------------------------------
# load
# --------------------------------------------------------------------------------------


class Initial(_Model):
    """Initial state of the load (world frame W)."""

    position: Vec2 = Field((0.0, 0.0), description="initial CoM position, world [m]")
    theta: float = num(0.0, "initial attitude", "rad")
    velocity: Vec2 = Field((0.0, 0.0), description="initial CoM velocity, world [m/s]")
    omega: float = num(0.0, "initial rotation rate", "rad/s")


class _LoadBase(_Model):
    mass: float = num(..., "mass m", "kg", gt=0.0)
    inertia: float | None = num(
        None, "J about the CoM (default: uniform density)", "kg m^2", gt=0.0
    )
    com: Vec2 | None = Field(None, description="CoM in the shape frame (default: centroid) [m]")
    initial: Initial = _section()


class RectangleLoad(_LoadBase):
    """A rectangle centred on the shape frame's origin, sides along its axes."""

    shape: Literal["rectangle"] = "rectangle"
    length: float = num(..., "rectangle length (body x)", "m", gt=0.0)
    width: float = num(..., "rectangle width (body y)", "m", gt=0.0)


class DiskLoad(_LoadBase):
    """A disk centred on the shape frame's origin."""

    shape: Literal["disk"] = "disk"
    radius: float = num(..., "disk radius", "m", gt=0.0)


class PolygonLoad(_LoadBase):
    """A simple polygon given by its vertices (shape frame, m)."""

    shape: Literal["polygon"] = "polygon"
    vertices: Points = Field(..., description="polygon vertices, shape frame [m]")


Load = Annotated[
    Annotated[RectangleLoad | PolygonLoad | DiskLoad, Discriminator("shape")],
    _with_tag("shape", "rectangle"),
]


class Team(_Model):
    """The robots (one contact each)."""

    n: Int = integer(..., "number of robots", ge=2)


class Grasp(_Model):
    """Where the robots hold the load."""

    placement: Literal["boundary", "explicit"] = Field("boundary", description="where contacts are")
    start: float = num(0.0, "boundary: arc-length fraction of robot 0", ge=0.0, lt=1.0)
    points: Points | None = Field(None, description="explicit: contact points, shape frame [m]")


# --------------------------------------------------------------------------------------
# graph
# --------------------------------------------------------------------------------------


class LineGraph(_Model):
    """Robots i and i+1 talk."""

    kind: Literal["line"] = "line"


class RingGraph(_Model):
    """A line closed into a ring."""

    kind: Literal["ring"] = "ring"


class StarGraph(_Model):
    """Every robot talks to the hub."""

    kind: Literal["star"] = "star"
    center: Int | None = integer(None, "star: hub robot", ge=0)


class CompleteGraph(_Model):
    """Every pair talks."""

    kind: Literal["complete"] = "complete"


class GridGraph(_Model):
    """A rows x cols grid (rows * cols = team.n)."""

    kind: Literal["grid"] = "grid"
    rows: Int = integer(..., "grid: rows", ge=1)
    cols: Int = integer(..., "grid: columns", ge=1)


class DiskGraph(_Model):
    """Robots whose contacts are within radius talk."""

    kind: Literal["disk"] = "disk"
    radius: float = num(..., "disk: communication radius", "m", gt=0.0)


class EdgesGraph(_Model):
    """The listed pairs talk."""

    kind: Literal["edges"] = "edges"
    edges: Edges = Field(..., description="edges: list of [i, j] robot pairs")


class RandomGraph(_Model):
    """Each pair talks with probability p, redrawn until connected (G(n, p), seeded)."""

    kind: Literal["random"] = "random"
    p: float | None = num(None, "random: edge probability", gt=0.0, le=1.0)
    seed: Int | None = integer(None, "random: graph seed", ge=0, le=_SEED_MAX)


Graph = Annotated[
    Annotated[
        LineGraph
        | RingGraph
        | StarGraph
        | CompleteGraph
        | GridGraph
        | DiskGraph
        | EdgesGraph
        | RandomGraph,
        Discriminator("kind"),
    ],
    _with_tag("kind", "line"),
]


class Sensors(_Model):
    """Each robot's measurement of its own contact velocity (world frame)."""

    sigma: float = num(0.0, "velocity noise std per component", "m/s", ge=0.0)
    period_steps: Int = integer(1, "control steps per sensor sample", ge=1)


class Network(_Model):
    """Message delivery between neighbours (rounds, loss)."""

    latency: Int = integer(1, "rounds before a message is seen", ge=1)
    period_steps: Int = integer(1, "control steps per communication round", ge=1)
    loss: float = num(0.0, "i.i.d. packet loss probability", ge=0.0, lt=1.0)


# --------------------------------------------------------------------------------------
# reference x^d(t): resolved form (a table read from CSV is inline)
# --------------------------------------------------------------------------------------


class ConstantRef(_Model):
    """A constant twist ``[v_Cx, v_Cy, omega]`` (m/s, m/s, rad/s; world frame)."""

    type: Literal["constant"] = "constant"
    value: Vec3 = Field(..., description="[vx, vy, omega] [m/s, m/s, rad/s]")


class SinusoidRef(_Model):
    """``x_k(t) = offset_k + amplitude_k sin(2 pi frequency_hz_k t + phase_k)``."""

    type: Literal["sinusoid"] = "sinusoid"
    amplitude: Vec3 = Field(..., description="per component [m/s, m/s, rad/s]")
    frequency_hz: Vec3 = Field(..., description="per component, >= 0 [Hz]")
    phase: Vec3 = Field((0.0, 0.0, 0.0), description="per component [rad]")
    offset: Vec3 = Field((0.0, 0.0, 0.0), description="per component [m/s, m/s, rad/s]")


class TableRef(_Model):
    """Linear interpolation of a table of twists, held constant outside it. In a file:
    ``times`` and ``values`` inline, or ``csv`` (columns t, vx, vy, omega; a path relative
    to the scenario file), which is read when the scenario is loaded."""

    type: Literal["table"] = "table"
    times: Floats | None = Field(None, description="knot times, strictly increasing [s]")
    values: Annotated[tuple[Vec3, ...], BeforeValidator(_listlike)] | None = Field(
        None, description="one [vx, vy, omega] per time [m/s, m/s, rad/s]"
    )
    csv: str | None = Field(None, description="CSV file with columns t, vx, vy, omega")
    smoothing: float = num(0.0, "width of the C1 blend around each knot", "s", ge=0.0)


class SumRef(_Model):
    """The sum of references."""

    type: Literal["sum"] = "sum"
    terms: Annotated[tuple[Reference, ...], BeforeValidator(_listlike)] = Field(
        ..., description="the references to add", min_length=1
    )


Reference = Annotated[ConstantRef | SinusoidRef | TableRef | SumRef, Discriminator("type")]
SumRef.model_rebuild()


def _reference_input(v: Any) -> Any:
    """The reference table checked by the scenario package's reference rules and brought to
    its resolved form (CSV read, defaults filled); see ``coopmanip.scenario.raw``."""
    from coopmanip.scenario.raw import resolve_reference

    return resolve_reference(v, prefix="reference")


# --------------------------------------------------------------------------------------
# controller, estimator, physics, log
# --------------------------------------------------------------------------------------


class Knowledge(_Model):
    """Partial law (Sec. III): what the robots believe about the load (default: the truth)."""

    mass: float | None = num(None, "partial: the m robots believe", "kg", gt=0.0)
    inertia: float | None = num(None, "partial: the J robots believe", "kg m^2", gt=0.0)
    com: Vec2 | None = Field(None, description="partial: the CoM robots believe, shape frame [m]")


class Controller(_Model):
    """The control law and its gains (Prop. III.1 partial, Prop. IV.1 robust)."""

    type: Literal["partial", "robust", "none"] = Field(
        "partial", description="control law: Prop. III.1 or Prop. IV.1"
    )
    kv: float = num(5.0, "k_v of eq. (5)", "1/s", gt=0.0)
    kw: float = num(5.0, "k_omega of eq. (6)", "1/s", gt=0.0)
    twist_source: Literal["exact", "sensors"] = Field(
        "exact", description="partial: where robots get v_C and omega"
    )
    start: float | None = num(
        None,
        "time the controller starts acting (default: 0, or estimator.t4 when the estimator runs)",
        "s",
        ge=0.0,
    )
    rho: float = num(0.5, "robust: constant part of rho (eq. 12)", "1/s^2 (x-dot units)", ge=0.0)
    rho_xd: float = num(0.0, "robust: rho(t) = rho + rho_xd |dx^d/dt|", ge=0.0)
    smoothing: Literal["none", "layer", "tanh"] = Field(
        "layer",
        description="robust: 'none' (the paper's rho e/|e|), boundary 'layer' "
        "rho e/max(|e|, delta), or 'tanh'",
    )
    delta: float = num(0.05, "robust: width of the smoothing layer (units of e)", gt=0.0)
    xhat_tau: float = num(0.05, "robust: low-pass time constant on x_hat (0: off)", "s", ge=0.0)
    force_limit: float = num(0.0, "per-robot |f_i| limit (0: none)", "N", ge=0.0)
    knowledge: Knowledge = _section()


_ENABLED_SCHEMA = {
    "anyOf": [{"type": "boolean"}, {"const": "auto"}],
    "default": "auto",
    "description": "run the decentralized estimator of Sec. IV-A first: true, false, or "
    "'auto' (on for the robust law, off for the partial law)",
}


class Estimator(_Model):
    """The decentralized estimator of Sec. IV-A (schedule and gains)."""

    enabled: Annotated[bool, WithJsonSchema(_ENABLED_SCHEMA)] = Field(
        False, description="resolved: 'auto' is on for the robust law"
    )
    t1: float = num(40.0, "end of Step 1 (z_ij)", "s", gt=0.0)
    t2: float = num(80.0, "end of Step 2 (z_i, S, J)", "s", gt=0.0)
    t3: float = num(115.0, "end of Step 3 (z_C)", "s", gt=0.0)
    t4: float = num(145.0, "end of Step 4 (v_C, m): estimation done", "s", gt=0.0)
    window: float = num(5.0, "duration of each consensus window", "s", gt=0.0)
    torque: float = num(0.2, "Step 1 excitation torque amplitude per robot", "N m", ge=0.0)
    kz: float = num(0.3, "Steps 2-3 excitation gain k_z", "N/m", ge=0.0)
    j_torque: float = num(
        1.0,
        "Step 2.3 local torque amplitude per robot (0: the paper's forces k_z z_i^perp)",
        "N m",
        ge=0.0,
    )
    nu: float = num(0.3141592653589793, "Steps 2-3 excitation frequency", "rad/s", gt=0.0)
    fbar: float = num(2.0, "Steps 3-4 common force per robot", "N", ge=0.0)
    gain_max: float = num(
        100.0,
        "largest factor by which the team may scale its excitation when the Step 1 probe sees "
        "too little rotation (1: no adaptation; forces also stay within controller.force_limit)",
        ge=1.0,
        le=1e6,
    )
    nuf: float = num(0.6283185307179586, "rotation rate of the common force", "rad/s", gt=0.0)
    filter_tau: float = num(
        -1.0, "Step 1 low-pass time constant (-1: 0.25 s with noise, 0 without)", "s", ge=-1.0
    )
    k1: float = num(2.0, "Step 3 observer gain k_1", "1/s", gt=0.0)
    c_obs: float = num(0.01, "Step 3 observer gain c", gt=0.0)
    attitude_tau: float = num(
        2.0,
        "time constant of the attitude correction from the edges' velocity directions (0: off)",
        "s",
        ge=0.0,
    )
    neighbour_gain: float = num(
        -1.0,
        "averaging of omega/v_C/psi with neighbours (-1: 0.5 with noise, 0 without)",
        ge=-1.0,
        le=1.0,
    )


class Friction(_Model):
    """Floor friction of the MuJoCo backend."""

    model: Literal["joint"] = Field("joint", description="floor friction model")
    coulomb: float = num(0.0, "Coulomb floor friction per axis", "N", ge=0.0)
    coulomb_rot: float = num(0.0, "Coulomb floor friction torque", "N m", ge=0.0)
    viscous: float = num(0.0, "viscous floor friction", "N s/m", ge=0.0)
    viscous_rot: float = num(0.0, "viscous floor friction torque", "N m s", ge=0.0)


class PayloadChange(_Model):
    """A step change of the load's mass and/or inertia at ``time`` (MuJoCo backend)."""

    time: float | None = num(None, "time of the step", "s", ge=0.0)
    mass: float | None = num(None, "mass after it", "kg", gt=0.0)
    inertia: float | None = num(None, "J after it", "kg m^2", gt=0.0)


Lag = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class Mujoco(_Model):
    """Options of the MuJoCo backend; only with ``physics.engine = "mujoco"``."""

    integrator: Literal["RK4", "Euler", "implicitfast"] = Field(
        "RK4", description="MuJoCo integrator"
    )
    apply: Literal["xfrc", "actuators"] = Field(
        "xfrc",
        description="robot wrenches as one xfrc_applied about the CoM, or actuators at the "
        "contacts",
    )
    friction: Friction = _section()
    actuator_lag: Lag | Annotated[tuple[Lag, ...], BeforeValidator(_listlike)] = Field(
        0.0,
        description="first-order actuator time constant, one, or one per robot [s]",
        union_mode="left_to_right",
        json_schema_extra={"x-unit": "s"},
    )
    payload_change: PayloadChange = _section()


class Physics(_Model):
    """The physics backend."""

    engine: Literal["builtin", "mujoco"] = Field("builtin", description="physics backend")
    substeps: Int = integer(
        1, "RK4 substeps of the rotation (mujoco: mj_steps) per step", ge=1, le=1000
    )
    mujoco: Mujoco = _section()


class Log(_Model):
    """What the run keeps."""

    every: Int = integer(10, "steps between logged samples", ge=1)


# --------------------------------------------------------------------------------------
# the scenario
# --------------------------------------------------------------------------------------


class Scenario(_Model):
    """A resolved scenario: what a run is made of. Build one with
    :func:`coopmanip.scenario.loader.load_scenario` or
    :func:`coopmanip.scenario.schema.validate`."""

    name: str = Field("", description="scenario name")
    description: str = Field("", description="one-line description")
    duration: float = num(..., "simulated time", "s", gt=0.0)
    dt: float = num(0.001, "control and physics step", "s", gt=0.0, le=1.0)
    seed: Int = integer(0, "seed of sensor noise and packet loss", ge=0, le=_SEED_MAX)
    load: Load = Field(default_factory=dict, validate_default=True)
    team: Team = Field(default_factory=dict, validate_default=True)
    grasp: Grasp = _section()
    graph: Graph = Field(default_factory=dict, validate_default=True)
    sensors: Sensors = _section()
    network: Network = _section()
    reference: Annotated[Reference, BeforeValidator(_reference_input)] = Field(
        default_factory=lambda: {"type": "constant", "value": [0.0, 0.0, 0.0]},
        validate_default=True,
        description="desired twist x^d(t)",
    )
    controller: Controller = _section()
    estimator: Estimator = _section()
    physics: Physics = _section()
    log: Log = _section()

    @model_validator(mode="before")
    @classmethod
    def _resolve_auto(cls, data: Any) -> Any:
        """``estimator.enabled = "auto"`` (the default) is on for the robust law."""
        if not isinstance(data, dict):
            return data
        data = {k: v for k, v in data.items() if k != "base"}
        est = data.get("estimator", {})
        if not isinstance(est, dict):
            return data
        enabled = est.get("enabled", "auto")
        if enabled == "auto" and not isinstance(enabled, bool):
            ctrl = data.get("controller", {})
            kind = ctrl.get("type", "partial") if isinstance(ctrl, dict) else None
            data["estimator"] = {**est, "enabled": kind == "robust"}
        elif not isinstance(enabled, bool):
            raise ScenarioError(
                "estimator.enabled", f"must be true, false or 'auto', got {enabled!r}"
            )
        return data

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        from coopmanip.scenario.rules import check_cross

        check_cross(self)
        return self

    # -- views ---------------------------------------------------------------------------
    def as_dict(self) -> dict[str, Any]:
        """The resolved scenario as plain TOML-like data (lists, not tuples; fields that
        were not given and have no default are absent). Its canonical JSON is the input of
        :func:`~coopmanip.scenario.loader.scenario_hash`."""
        out = _plain(self.model_dump(mode="python", exclude_none=True))
        load = out["load"]  # the tag and the shape's own fields first, as written in files
        head = [k for k in ("shape", "length", "width", "radius", "vertices") if k in load]
        out["load"] = {**{k: load[k] for k in head}, **load}
        return out

    @property
    def n_steps(self) -> int:
        """Control steps of the run (``duration / dt``)."""
        return int(round(self.duration / self.dt))


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


#: tagged unions of the scenario: (section, tag field) -> one model per kind
KIND_MODELS: dict[tuple[str, str], tuple[type[_Model], ...]] = {
    ("load", "shape"): (RectangleLoad, PolygonLoad, DiskLoad),
    ("graph", "kind"): (
        LineGraph, RingGraph, StarGraph, CompleteGraph, GridGraph, DiskGraph, EdgesGraph,
        RandomGraph,
    ),
    ("reference", "type"): (ConstantRef, SinusoidRef, TableRef, SumRef),
}  # fmt: skip
#: (section, tag field) -> allowed tags, in the order messages list them
KIND_TAGS: dict[tuple[str, str], tuple[str, ...]] = {
    key: tuple(str(m.model_fields[key[1]].default) for m in models)
    for key, models in KIND_MODELS.items()
}


def kind_fields(section: str, tag: str) -> dict[str, tuple[str, ...]]:
    """Tag -> the fields that belong to that kind only (not to every kind of the union)."""
    models = KIND_MODELS[(section, tag)]
    common = set.intersection(*(set(m.model_fields) for m in models))
    return {
        str(m.model_fields[tag].default): tuple(f for f in m.model_fields if f not in common)
        for m in models
    }
