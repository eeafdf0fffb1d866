"""The scenario file: one TOML document that describes a run, validated field by field.

``validate(raw) -> dict`` returns the *resolved* scenario: every default filled in, every
value checked. Errors are :class:`coopmanip.errors.ScenarioError` naming the dotted field,
the value and what is allowed. Unknown keys are errors (a typo must not be ignored).

The schema is data (``SCHEMA``) so that ``docs``, ``coopmanip show`` and the validator all
read the same table.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from coopmanip.errors import ScenarioError

__all__ = ["SCHEMA", "Field", "validate", "REQUIRED"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
_ABSENT: Any = object()


@dataclass(frozen=True)
class Field:
    """One scalar/vector/list field of the scenario.

    ``kind`` is one of ``float, int, str, bool, vec2, vec3, points, edges, any``;
    ``lo``/``hi`` bound numbers (``lo_open``/``hi_open`` for strict bounds), ``choices``
    restricts strings, ``unit`` and ``doc`` are for messages and documentation.
    """

    kind: str
    default: Any = REQUIRED
    doc: str = ""
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False  # may be absent (resolved as absent, not as a default)


def _num_text(x: float, kind: str) -> str:
    return str(int(x)) if kind == "int" else f"{x:g}"


def _range_text(f: Field) -> str:
    parts = []
    lo = None if f.lo is None else _num_text(f.lo, f.kind)
    hi = None if f.hi is None else _num_text(f.hi, f.kind)
    if lo is not None and hi is not None:
        lb = "(" if f.lo_open else "["
        rb = ")" if f.hi_open else "]"
        parts.append(f"in {lb}{lo}, {hi}{rb}")
    elif lo is not None:
        parts.append(f"{'>' if f.lo_open else '>='} {lo}")
    elif hi is not None:
        parts.append(f"{'<' if f.hi_open else '<='} {hi}")
    unit = f" {f.unit}" if f.unit else ""
    return (" ".join(parts) + unit).strip()


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_number(path: str, v: Any, f: Field, integer: bool) -> float | int:
    what = "an integer" if integer else "a finite number"
    rng = _range_text(f)
    allowed = f"{what}{' ' + rng if rng else ''}"
    if integer:
        if isinstance(v, bool) or not (
            isinstance(v, int) or (isinstance(v, float) and v.is_integer())
        ):
            raise ScenarioError(path, f"must be {allowed}, got {v!r}")
        v = int(v)
    else:
        if not _is_number(v) or not math.isfinite(float(v)):
            raise ScenarioError(path, f"must be {allowed}, got {v!r}")
        v = float(v)
    if f.lo is not None and (v < f.lo or (f.lo_open and v == f.lo)):
        raise ScenarioError(path, f"must be {allowed}, got {v!r}")
    if f.hi is not None and (v > f.hi or (f.hi_open and v == f.hi)):
        raise ScenarioError(path, f"must be {allowed}, got {v!r}")
    return v


def _check_vec(path: str, v: Any, dim: int) -> list[float]:
    if not isinstance(v, list | tuple) or len(v) != dim or not all(_is_number(x) for x in v):
        raise ScenarioError(path, f"must be a list of {dim} numbers, got {v!r}")
    out = [float(x) for x in v]
    if not all(math.isfinite(x) for x in out):
        raise ScenarioError(path, f"must contain finite numbers, got {v!r}")
    return out


def check_field(path: str, v: Any, f: Field) -> Any:
    """Validate one value against its :class:`Field`; return the normalised value."""
    k = f.kind
    if k == "float":
        return _check_number(path, v, f, integer=False)
    if k == "int":
        return _check_number(path, v, f, integer=True)
    if k == "bool":
        if not isinstance(v, bool):
            raise ScenarioError(path, f"must be true or false, got {v!r}")
        return v
    if k == "str":
        if not isinstance(v, str):
            raise ScenarioError(path, f"must be a string, got {v!r}")
        if f.choices and v not in f.choices:
            allowed = ", ".join(repr(c) for c in f.choices)
            raise ScenarioError(path, f"must be one of {allowed}, got {v!r}")
        return v
    if k == "vec2":
        return _check_vec(path, v, 2)
    if k == "vec3":
        return _check_vec(path, v, 3)
    if k == "points":
        if not isinstance(v, list) or not v:
            raise ScenarioError(path, f"must be a non-empty list of [x, y] points, got {v!r}")
        return [_check_vec(f"{path}[{i}]", p, 2) for i, p in enumerate(v)]
    if k == "edges":
        if not isinstance(v, list):
            raise ScenarioError(path, f"must be a list of [i, j] index pairs, got {v!r}")
        out = []
        for i, e in enumerate(v):
            if (
                not isinstance(e, list | tuple)
                or len(e) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in e)
            ):
                raise ScenarioError(f"{path}[{i}]", f"must be a pair of integers, got {e!r}")
            out.append([int(e[0]), int(e[1])])
        return out
    if k == "any":
        return v
    raise AssertionError(f"unknown field kind {k}")  # pragma: no cover


# A section is a dict of name -> Field | dict (sub-section). Free-form sections are
# validated by their own module (reference, load shape keys).
_NUM = dict(kind="float")

SCHEMA: dict[str, Any] = {
    "name": Field("str", "", "scenario name"),
    "description": Field("str", "", "one-line description"),
    "base": Field("str", optional=True, doc="preset or file this scenario extends"),
    "duration": Field("float", REQUIRED, "simulated time", "s", lo=0.0, lo_open=True),
    "dt": Field("float", 0.001, "control and physics step", "s", lo=0.0, hi=1.0, lo_open=True),
    "seed": Field("int", 0, "seed of sensor noise and packet loss", lo=0, hi=2**63 - 1),
    "load": {
        "shape": Field("str", "rectangle", "outline", choices=("rectangle", "polygon", "disk")),
        "length": Field(
            "float", optional=True, doc="rectangle length (body x)", unit="m", lo=0.0, lo_open=True
        ),
        "width": Field(
            "float", optional=True, doc="rectangle width (body y)", unit="m", lo=0.0, lo_open=True
        ),
        "radius": Field("float", optional=True, doc="disk radius", unit="m", lo=0.0, lo_open=True),
        "vertices": Field("points", optional=True, doc="polygon vertices, shape frame, m"),
        "mass": Field("float", REQUIRED, "mass m", "kg", lo=0.0, lo_open=True),
        "inertia": Field(
            "float",
            optional=True,
            doc="J about the CoM (default: uniform density)",
            unit="kg m^2",
            lo=0.0,
            lo_open=True,
        ),
        "com": Field(
            "vec2", optional=True, doc="CoM in the shape frame (default: centroid)", unit="m"
        ),
        "initial": {
            "position": Field("vec2", [0.0, 0.0], "initial CoM position, world", "m"),
            "theta": Field("float", 0.0, "initial attitude", "rad"),
            "velocity": Field("vec2", [0.0, 0.0], "initial CoM velocity, world", "m/s"),
            "omega": Field("float", 0.0, "initial rotation rate", "rad/s"),
        },
    },
    "team": {
        "n": Field("int", REQUIRED, "number of robots", lo=2),
    },
    "grasp": {
        "placement": Field(
            "str", "boundary", "where contacts are", choices=("boundary", "explicit")
        ),
        "start": Field(
            "float", 0.0, "boundary: arc-length fraction of robot 0", lo=0.0, hi=1.0, hi_open=True
        ),
        "points": Field("points", optional=True, doc="explicit: contact points, shape frame, m"),
    },
    "graph": {
        "kind": Field(
            "str",
            "line",
            "communication graph",
            choices=("line", "ring", "star", "complete", "grid", "disk", "edges", "random"),
        ),
        "radius": Field(
            "float", optional=True, doc="disk: communication radius", unit="m", lo=0.0, lo_open=True
        ),
        "edges": Field("edges", optional=True, doc="edges: list of [i, j] robot pairs"),
        "rows": Field("int", optional=True, doc="grid: rows", lo=1),
        "cols": Field("int", optional=True, doc="grid: columns", lo=1),
        "center": Field("int", optional=True, doc="star: hub robot", lo=0),
        "p": Field(
            "float", optional=True, doc="random: edge probability", lo=0.0, hi=1.0, lo_open=True
        ),
        "seed": Field("int", optional=True, doc="random: graph seed", lo=0, hi=2**63 - 1),
    },
    "sensors": {
        "sigma": Field("float", 0.0, "velocity noise std per component", "m/s", lo=0.0),
        "period_steps": Field("int", 1, "control steps per sensor sample", lo=1),
    },
    "network": {
        "latency": Field("int", 1, "rounds before a message is seen", lo=1),
        "period_steps": Field("int", 1, "control steps per communication round", lo=1),
        "loss": Field("float", 0.0, "i.i.d. packet loss probability", lo=0.0, hi=1.0, hi_open=True),
    },
    "reference": Field(
        "any",
        {"type": "constant", "value": [0.0, 0.0, 0.0]},
        "desired twist x^d(t) (see coopmanip.sim.reference)",
    ),
    "controller": {
        "type": Field(
            "str",
            "partial",
            "control law: Prop. III.1 or Prop. IV.1",
            choices=("partial", "robust", "none"),
        ),
        "kv": Field("float", 5.0, "k_v of eq. (5)", "1/s", lo=0.0, lo_open=True),
        "kw": Field("float", 5.0, "k_omega of eq. (6)", "1/s", lo=0.0, lo_open=True),
        "twist_source": Field(
            "str", "exact", "partial: where robots get v_C and omega", choices=("exact", "sensors")
        ),
        "start": Field(
            "float",
            optional=True,
            doc="time the controller starts acting "
            "(default: 0, or estimator.t4 when the estimator runs)",
            unit="s",
            lo=0.0,
        ),
        "rho": Field(
            "float", 0.5, "robust: constant part of rho (eq. 12)", "1/s^2 (x-dot units)", lo=0.0
        ),
        "rho_xd": Field("float", 0.0, "robust: rho(t) = rho + rho_xd |dx^d/dt|", lo=0.0),
        "smoothing": Field(
            "str",
            "layer",
            "robust: 'none' (the paper's rho e/|e|), boundary "
            "'layer' rho e/max(|e|, delta), or 'tanh'",
            choices=("none", "layer", "tanh"),
        ),
        "delta": Field(
            "float", 0.05, "robust: width of the smoothing layer (units of e)", lo=0.0, lo_open=True
        ),
        "xhat_tau": Field(
            "float", 0.05, "robust: low-pass time constant on x_hat (0: off)", "s", lo=0.0
        ),
        "force_limit": Field("float", 0.0, "per-robot |f_i| limit (0: none)", "N", lo=0.0),
        "knowledge": {
            "mass": Field(
                "float",
                optional=True,
                doc="partial: the m robots believe",
                unit="kg",
                lo=0.0,
                lo_open=True,
            ),
            "inertia": Field(
                "float",
                optional=True,
                doc="partial: the J robots believe",
                unit="kg m^2",
                lo=0.0,
                lo_open=True,
            ),
            "com": Field(
                "vec2", optional=True, doc="partial: the CoM robots believe, shape frame", unit="m"
            ),
        },
    },
    "estimator": {
        "enabled": Field(
            "any",
            "auto",
            "run the decentralized estimator of Sec. IV-A first: "
            "true, false, or 'auto' (on for the robust law, off for the partial "
            "law of Sec. III, whose robots are given the load)",
        ),
        "t1": Field("float", 40.0, "end of Step 1 (z_ij)", "s", lo=0.0, lo_open=True),
        "t2": Field("float", 80.0, "end of Step 2 (z_i, S, J)", "s", lo=0.0, lo_open=True),
        "t3": Field("float", 115.0, "end of Step 3 (z_C)", "s", lo=0.0, lo_open=True),
        "t4": Field(
            "float", 145.0, "end of Step 4 (v_C, m): estimation done", "s", lo=0.0, lo_open=True
        ),
        "window": Field(
            "float", 5.0, "duration of each consensus window", "s", lo=0.0, lo_open=True
        ),
        "torque": Field(
            "float", 0.2, "Step 1 excitation torque amplitude per robot", "N m", lo=0.0
        ),
        "kz": Field("float", 0.3, "Steps 2-3 excitation gain k_z", "N/m", lo=0.0),
        "j_torque": Field(
            "float",
            1.0,
            "Step 2.3 local torque amplitude per robot (0: the paper's forces k_z z_i^perp)",
            "N m",
            lo=0.0,
        ),
        "nu": Field(
            "float",
            0.3141592653589793,
            "Steps 2-3 excitation frequency",
            "rad/s",
            lo=0.0,
            lo_open=True,
        ),
        "fbar": Field("float", 2.0, "Steps 3-4 common force per robot", "N", lo=0.0),
        "gain_max": Field(
            "float",
            100.0,
            "largest factor by which the team may scale its excitation when the Step 1 probe "
            "sees too little rotation (1: no adaptation; forces also stay within "
            "controller.force_limit)",
            lo=1.0,
            hi=1e6,
        ),
        "nuf": Field(
            "float",
            0.6283185307179586,
            "rotation rate of the common force",
            "rad/s",
            lo=0.0,
            lo_open=True,
        ),
        "filter_tau": Field(
            "float",
            -1.0,
            "Step 1 low-pass time constant (-1: 0.25 s with noise, 0 without)",
            "s",
            lo=-1.0,
        ),
        "k1": Field("float", 2.0, "Step 3 observer gain k_1", "1/s", lo=0.0, lo_open=True),
        "c_obs": Field("float", 0.01, "Step 3 observer gain c", lo=0.0, lo_open=True),
        "attitude_tau": Field(
            "float",
            2.0,
            "time constant of the attitude correction from the edges' velocity directions (0: off)",
            "s",
            lo=0.0,
        ),
        "neighbour_gain": Field(
            "float",
            -1.0,
            "averaging of omega/v_C/psi with neighbours (-1: 0.5 with noise, 0 without)",
            lo=-1.0,
            hi=1.0,
        ),
    },
    "physics": {
        "engine": Field("str", "builtin", "physics backend", choices=("builtin", "mujoco")),
        "substeps": Field(
            "int", 1, "RK4 substeps of the rotation (mujoco: mj_steps) per step", lo=1, hi=1000
        ),
        # MuJoCo backend (coopmanip.sim.mujoco_backend); only with engine = "mujoco".
        "mujoco": {
            "integrator": Field(
                "str", "RK4", "MuJoCo integrator", choices=("RK4", "Euler", "implicitfast")
            ),
            "apply": Field(
                "str",
                "xfrc",
                "robot wrenches as one xfrc_applied about the CoM, or actuators at the contacts",
                choices=("xfrc", "actuators"),
            ),
            "friction": {
                "model": Field("str", "joint", "floor friction model", choices=("joint",)),
                "coulomb": Field("float", 0.0, "Coulomb floor friction per axis", "N", lo=0.0),
                "coulomb_rot": Field("float", 0.0, "Coulomb floor friction torque", "N m", lo=0.0),
                "viscous": Field("float", 0.0, "viscous floor friction", "N s/m", lo=0.0),
                "viscous_rot": Field(
                    "float", 0.0, "viscous floor friction torque", "N m s", lo=0.0
                ),
            },
            "actuator_lag": Field(
                "any", 0.0, "first-order actuator time constant, s (one, or one per robot)"
            ),
            "payload_change": {
                "time": Field("float", optional=True, doc="time of the step", unit="s", lo=0.0),
                "mass": Field(
                    "float", optional=True, doc="mass after it", unit="kg", lo=0.0, lo_open=True
                ),
                "inertia": Field(
                    "float",
                    optional=True,
                    doc="J after it",
                    unit="kg m^2",
                    lo=0.0,
                    lo_open=True,
                ),
            },
        },
    },
    "log": {
        "every": Field("int", 10, "steps between logged samples", lo=1),
    },
}


def _validate_section(raw: Any, schema: dict[str, Any], prefix: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ScenarioError(prefix or "<root>", f"must be a table, got {raw!r}")
    unknown = [k for k in raw if k not in schema]
    if unknown:
        allowed = ", ".join(sorted(schema))
        path = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ScenarioError(path, f"unknown key (allowed here: {allowed})")
    out: dict[str, Any] = {}
    for key, spec in schema.items():
        path = f"{prefix}.{key}" if prefix else key
        v = raw.get(key, _ABSENT)
        if isinstance(spec, dict):
            out[key] = _validate_section({} if v is _ABSENT else v, spec, path)
            continue
        if v is _ABSENT:
            if spec.optional:
                continue
            if spec.default is REQUIRED:
                raise ScenarioError(path, "is required")
            out[key] = _copy(spec.default)
            continue
        out[key] = check_field(path, v, spec)
    return out


def _copy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


def validate(raw: dict[str, Any], extra: dict[str, Callable[[dict], None]] | None = None) -> dict:
    """Validate a raw scenario (after ``base`` merging) and return it resolved.

    Cross-field rules (shape parameters, grasp points, graph parameters, reference) are
    checked here as well, so that a resolved scenario always builds.
    """
    out = _validate_section(raw, SCHEMA, "")
    out.pop("base", None)
    _check_cross(out)
    return out


_SHAPE_KEYS = {"rectangle": ("length", "width"), "disk": ("radius",), "polygon": ("vertices",)}
_GRAPH_KEYS = {
    "line": (), "ring": (), "star": ("center",), "complete": (), "grid": ("rows", "cols"),
    "disk": ("radius",), "edges": ("edges",), "random": ("p", "seed"),
}  # fmt: skip


def _check_cross(s: dict[str, Any]) -> None:
    from coopmanip.sim.reference import ReferenceError, reference_from_dict, reference_to_dict

    load = s["load"]
    need = _SHAPE_KEYS[load["shape"]]
    for k in need:
        if k not in load:
            raise ScenarioError(f"load.{k}", f"is required for shape '{load['shape']}'")
    for k in ("length", "width", "radius", "vertices"):
        if k in load and k not in need:
            raise ScenarioError(f"load.{k}", f"does not apply to shape '{load['shape']}'")
    n = s["team"]["n"]
    g = s["grasp"]
    if g["placement"] == "explicit":
        if "points" not in g:
            raise ScenarioError("grasp.points", "is required when grasp.placement = 'explicit'")
        if len(g["points"]) != n:
            raise ScenarioError("grasp.points", f"has {len(g['points'])} points but team.n = {n}")
    elif "points" in g:
        raise ScenarioError("grasp.points", "only applies when grasp.placement = 'explicit'")
    gr = s["graph"]
    gneed = _GRAPH_KEYS[gr["kind"]]
    for k in ("radius", "edges", "rows", "cols"):
        if k in gneed and k not in gr:
            raise ScenarioError(f"graph.{k}", f"is required for graph kind '{gr['kind']}'")
    for k in ("radius", "edges", "rows", "cols", "center", "p", "seed"):
        if k in gr and k not in gneed:
            raise ScenarioError(f"graph.{k}", f"does not apply to graph kind '{gr['kind']}'")
    if gr["kind"] == "grid" and gr["rows"] * gr["cols"] != n:
        raise ScenarioError(
            "graph.rows", f"rows * cols = {gr['rows'] * gr['cols']} must equal team.n = {n}"
        )
    if "center" in gr and gr["center"] >= n:
        raise ScenarioError("graph.center", f"must be a robot index in [0, {n - 1}]")
    for i, (a, b) in enumerate(gr.get("edges", [])):
        if not (0 <= a < n and 0 <= b < n):
            raise ScenarioError(f"graph.edges[{i}]", f"indices must be in [0, {n - 1}]")
    if s["dt"] > s["duration"]:
        raise ScenarioError("dt", f"must not exceed duration = {s['duration']:g} s")
    steps = s["duration"] / s["dt"]
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError(
            "duration", f"must be a whole number of steps dt = {s['dt']:g} s (got {steps:g})"
        )
    try:
        ref = reference_from_dict(s["reference"], prefix="reference")
    except ReferenceError as exc:
        msg = str(exc)
        field, _, problem = msg.partition(": ")
        raise ScenarioError(field if problem else "reference", problem or msg) from None
    s["reference"] = reference_to_dict(ref)
    _check_mujoco(s)
    _check_estimator(s)


def _check_estimator(s: dict[str, Any]) -> None:
    """Estimator schedule must be increasing and leave room for each consensus window."""
    e = s["estimator"]
    if e["enabled"] == "auto":
        e["enabled"] = s["controller"]["type"] == "robust"
    elif not isinstance(e["enabled"], bool):
        raise ScenarioError(
            "estimator.enabled", f"must be true, false or 'auto', got {e['enabled']!r}"
        )
    if not e["enabled"]:
        return
    w = e["window"]
    if not e["t1"] + 3 * w < e["t2"]:
        raise ScenarioError("estimator.t2", f"must exceed t1 + 3 window = {e['t1'] + 3 * w:g} s")
    if not e["t2"] + 2 * w < e["t3"]:
        raise ScenarioError("estimator.t3", f"must exceed t2 + 2 window = {e['t2'] + 2 * w:g} s")
    if not e["t3"] + 2 * w < e["t4"]:
        raise ScenarioError("estimator.t4", f"must exceed t3 + 2 window = {e['t3'] + 2 * w:g} s")
    if s["network"]["latency"] > 7:
        raise ScenarioError("network.latency", "must be <= 7 rounds with the estimator on")
    if s["network"]["period_steps"] != 1:
        raise ScenarioError("network.period_steps", "must be 1 with the estimator on")
    if s["controller"]["type"] == "partial" and s["controller"].get("twist_source") == "sensors":
        raise ScenarioError(
            "controller.twist_source",
            "does not apply with the estimator (robots use their estimates)",
        )


def _check_mujoco(s: dict[str, Any]) -> None:
    """``physics.mujoco``: only with engine = "mujoco"; lag and payload change consistent."""
    mj = s["physics"]["mujoco"]
    defaults = _validate_section({}, SCHEMA["physics"]["mujoco"], "physics.mujoco")
    if s["physics"]["engine"] != "mujoco":
        for path, v, d in _diff(mj, defaults, "physics.mujoco"):
            raise ScenarioError(
                path,
                f"only applies when physics.engine = 'mujoco' (got {v!r}, default {d!r}); "
                'set physics.engine = "mujoco" or remove it',
            )
    lag = mj["actuator_lag"]
    n = s["team"]["n"]
    f = Field("float", lo=0.0, unit="s")
    if isinstance(lag, list):
        if len(lag) != n:
            raise ScenarioError(
                "physics.mujoco.actuator_lag", f"has {len(lag)} values but team.n = {n}"
            )
        mj["actuator_lag"] = [
            check_field(f"physics.mujoco.actuator_lag[{i}]", x, f) for i, x in enumerate(lag)
        ]
    else:
        mj["actuator_lag"] = check_field("physics.mujoco.actuator_lag", lag, f)
    pc = mj["payload_change"]
    if pc:
        if "time" not in pc:
            raise ScenarioError("physics.mujoco.payload_change.time", "is required")
        if "mass" not in pc and "inertia" not in pc:
            raise ScenarioError("physics.mujoco.payload_change", "needs a new mass and/or inertia")
        if pc["time"] >= s["duration"]:
            raise ScenarioError(
                "physics.mujoco.payload_change.time",
                f"must be before the end of the run (duration = {s['duration']:g} s)",
            )


def _diff(a: Any, b: Any, path: str):
    """``(path, a_value, b_value)`` for every leaf where two resolved tables differ."""
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, _ABSENT), b.get(k, _ABSENT)
        if isinstance(va, dict) and isinstance(vb, dict):
            yield from _diff(va, vb, f"{path}.{k}")
        elif va != vb:
            yield f"{path}.{k}", va, (None if vb is _ABSENT else vb)
