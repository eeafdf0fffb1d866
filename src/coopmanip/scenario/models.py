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
    BeforeValidator,
    Discriminator,
    Field,
    model_validator,
)

from coopmanip.errors import ScenarioError
from coopmanip.scenario.fields import (
    Edges,
    Floats,
    FrozenModel,
    Int,
    Points,
    Vec2,
    Vec3,
    integer,
    listlike,
    num,
    section,
    with_tag,
)
from coopmanip.scenario.sections import (
    Controller,
    Estimator,
    Friction,
    Knowledge,
    Log,
    Mujoco,
    PayloadChange,
    Physics,
)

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
# load
# --------------------------------------------------------------------------------------


class Initial(FrozenModel):
    """Initial state of the load (world frame W)."""

    position: Vec2 = Field((0.0, 0.0), description="initial CoM position, world [m]")
    theta: float = num(0.0, "initial attitude", "rad")
    velocity: Vec2 = Field((0.0, 0.0), description="initial CoM velocity, world [m/s]")
    omega: float = num(0.0, "initial rotation rate", "rad/s")


class _LoadBase(FrozenModel):
    mass: float = num(..., "mass m", "kg", gt=0.0)
    inertia: float | None = num(
        None, "J about the CoM (default: uniform density)", "kg m^2", gt=0.0
    )
    com: Vec2 | None = Field(None, description="CoM in the shape frame (default: centroid) [m]")
    initial: Initial = section()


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
    with_tag("shape", "rectangle"),
]


class Team(FrozenModel):
    """The robots (one contact each)."""

    n: Int = integer(..., "number of robots", ge=2)


class Grasp(FrozenModel):
    """Where the robots hold the load."""

    placement: Literal["boundary", "explicit"] = Field("boundary", description="where contacts are")
    start: float = num(0.0, "boundary: arc-length fraction of robot 0", ge=0.0, lt=1.0)
    points: Points | None = Field(None, description="explicit: contact points, shape frame [m]")


# --------------------------------------------------------------------------------------
# graph
# --------------------------------------------------------------------------------------


class LineGraph(FrozenModel):
    """Robots i and i+1 talk."""

    kind: Literal["line"] = "line"


class RingGraph(FrozenModel):
    """A line closed into a ring."""

    kind: Literal["ring"] = "ring"


class StarGraph(FrozenModel):
    """Every robot talks to the hub."""

    kind: Literal["star"] = "star"
    center: Int | None = integer(None, "star: hub robot", ge=0)


class CompleteGraph(FrozenModel):
    """Every pair talks."""

    kind: Literal["complete"] = "complete"


class GridGraph(FrozenModel):
    """A rows x cols grid (rows * cols = team.n)."""

    kind: Literal["grid"] = "grid"
    rows: Int = integer(..., "grid: rows", ge=1)
    cols: Int = integer(..., "grid: columns", ge=1)


class DiskGraph(FrozenModel):
    """Robots whose contacts are within radius talk."""

    kind: Literal["disk"] = "disk"
    radius: float = num(..., "disk: communication radius", "m", gt=0.0)


class EdgesGraph(FrozenModel):
    """The listed pairs talk."""

    kind: Literal["edges"] = "edges"
    edges: Edges = Field(..., description="edges: list of [i, j] robot pairs")


class RandomGraph(FrozenModel):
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
    with_tag("kind", "line"),
]


class Sensors(FrozenModel):
    """Each robot's measurement of its own contact velocity (world frame)."""

    sigma: float = num(0.0, "velocity noise std per component", "m/s", ge=0.0)
    period_steps: Int = integer(1, "control steps per sensor sample", ge=1)


class Network(FrozenModel):
    """Message delivery between neighbours (rounds, loss)."""

    latency: Int = integer(1, "rounds before a message is seen", ge=1)
    period_steps: Int = integer(1, "control steps per communication round", ge=1)
    loss: float = num(0.0, "i.i.d. packet loss probability", ge=0.0, lt=1.0)


# --------------------------------------------------------------------------------------
# reference x^d(t): resolved form (a table read from CSV is inline)
# --------------------------------------------------------------------------------------


class ConstantRef(FrozenModel):
    """A constant twist ``[v_Cx, v_Cy, omega]`` (m/s, m/s, rad/s; world frame)."""

    type: Literal["constant"] = "constant"
    value: Vec3 = Field(..., description="[vx, vy, omega] [m/s, m/s, rad/s]")


class SinusoidRef(FrozenModel):
    """``x_k(t) = offset_k + amplitude_k sin(2 pi frequency_hz_k t + phase_k)``."""

    type: Literal["sinusoid"] = "sinusoid"
    amplitude: Vec3 = Field(..., description="per component [m/s, m/s, rad/s]")
    frequency_hz: Vec3 = Field(..., description="per component, >= 0 [Hz]")
    phase: Vec3 = Field((0.0, 0.0, 0.0), description="per component [rad]")
    offset: Vec3 = Field((0.0, 0.0, 0.0), description="per component [m/s, m/s, rad/s]")


class TableRef(FrozenModel):
    """Linear interpolation of a table of twists, held constant outside it. In a file:
    ``times`` and ``values`` inline, or ``csv`` (columns t, vx, vy, omega; a path relative
    to the scenario file), which is read when the scenario is loaded."""

    type: Literal["table"] = "table"
    times: Floats | None = Field(None, description="knot times, strictly increasing [s]")
    values: Annotated[tuple[Vec3, ...], BeforeValidator(listlike)] | None = Field(
        None, description="one [vx, vy, omega] per time [m/s, m/s, rad/s]"
    )
    csv: str | None = Field(None, description="CSV file with columns t, vx, vy, omega")
    smoothing: float = num(0.0, "width of the C1 blend around each knot", "s", ge=0.0)


class SumRef(FrozenModel):
    """The sum of references."""

    type: Literal["sum"] = "sum"
    terms: Annotated[tuple[Reference, ...], BeforeValidator(listlike)] = Field(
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
# the scenario
# --------------------------------------------------------------------------------------


class Scenario(FrozenModel):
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
    grasp: Grasp = section()
    graph: Graph = Field(default_factory=dict, validate_default=True)
    sensors: Sensors = section()
    network: Network = section()
    reference: Annotated[Reference, BeforeValidator(_reference_input)] = Field(
        default_factory=lambda: {"type": "constant", "value": [0.0, 0.0, 0.0]},
        validate_default=True,
        description="desired twist x^d(t)",
    )
    controller: Controller = section()
    estimator: Estimator = section()
    physics: Physics = section()
    log: Log = section()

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
KIND_MODELS: dict[tuple[str, str], tuple[type[FrozenModel], ...]] = {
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
