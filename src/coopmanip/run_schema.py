"""The schema of ``trajectory.npz``, written once: the array table (name, shape, dtype
kind, unit, meaning, required), the checks one array or scalar must pass, and
:data:`SCHEMA_DOC`, the table as markdown; :func:`to_jsonable` for ``metrics.json``.
:mod:`coopmanip.results` (``RunResult``, save/load) re-exports the public names.

Shapes use the symbols K (samples), n (robots), V (outline vertices), E (graph edges);
SI units, world frame unless the name ends in ``_body``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from coopmanip.errors import InputFileError

__all__ = [
    "SCHEMA_VERSION",
    "SCHEMA_DOC",
    "TRAJECTORY_FILE",
    "SCENARIO_FILE",
    "METRICS_FILE",
    "ESTIMATOR_ARRAYS",
    "REQUIRED_ARRAYS",
    "OPTIONAL_ARRAYS",
    "META_KEYS",
    "SPECS",
    "SPEC_BY_NAME",
    "ArraySpec",
    "RunFormatError",
    "check_array",
    "check_scalar",
    "fmt_shape",
    "missing_message",
    "to_jsonable",
]

SCHEMA_VERSION = 1
TRAJECTORY_FILE = "trajectory.npz"
SCENARIO_FILE = "scenario.toml"
METRICS_FILE = "metrics.json"


class RunFormatError(InputFileError):
    """A run directory or a :class:`RunResult` does not follow the schema."""


# ----------------------------------------------------------------------------------------
# The schema, written once: it drives validation, save/load and SCHEMA_DOC.
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ArraySpec:
    """One array (or scalar) of the schema: shape symbols, dtype kind, unit, meaning."""

    name: str
    shape: tuple[str | int, ...]  # symbols K, n, V, E or fixed sizes; () = scalar
    kind: str  # "float" | "int" | "bool"
    unit: str
    meaning: str
    required: bool
    nan_ok: bool = False  # NaN allowed ("not available yet"); +-inf never


SPECS: tuple[ArraySpec, ...] = (
    # --- required: trajectory ----------------------------------------------------------
    ArraySpec("t", ("K",), "float", "s", "sample times, strictly increasing", True),
    ArraySpec("p_C", ("K", 2), "float", "m", "position of the load's CoM C", True),
    ArraySpec("theta", ("K",), "float", "rad", "load orientation (body frame = W at 0)", True),
    ArraySpec("v_C", ("K", 2), "float", "m/s", "velocity of C", True),
    ArraySpec("omega", ("K",), "float", "rad/s", "load rotation rate", True),
    ArraySpec(
        "contacts", ("K", "n", 2), "float", "m", "world positions of the contact points", True
    ),
    ArraySpec(
        "forces",
        ("K", "n", 2),
        "float",
        "N",
        "force of robot i, applied from t[k] to the next step",
        True,
    ),
    ArraySpec(
        "torques",
        ("K", "n"),
        "float",
        "N m",
        "torque of robot i, applied from t[k] to the next step",
        True,
    ),
    ArraySpec("v_C_ref", ("K", 2), "float", "m/s", "reference v_C^d", True),
    ArraySpec("omega_ref", ("K",), "float", "rad/s", "reference omega^d", True),
    ArraySpec("mass", (), "float", "kg", "true load mass m", True),
    ArraySpec("inertia", (), "float", "kg m^2", "true moment of inertia J about C", True),
    # --- required: geometry (for plots) ------------------------------------------------
    ArraySpec(
        "outline_body",
        ("V", 2),
        "float",
        "m",
        "load outline polygon, body frame (origin at C)",
        True,
    ),
    ArraySpec("contacts_body", ("n", 2), "float", "m", "contact points, body frame", True),
    ArraySpec(
        "edges",
        ("E", 2),
        "int",
        "-",
        "communication graph, pairs of 0-based robot indices",
        True,
    ),
    # --- optional: sensing --------------------------------------------------------------
    ArraySpec(
        "v_meas",
        ("K", "n", 2),
        "float",
        "m/s",
        "measured (noisy) contact-point velocities",
        False,
        True,
    ),
    # --- optional: estimator outputs (NaN = not estimated yet) ---------------------------
    ArraySpec("m_hat", ("K", "n"), "float", "kg", "robot i's estimate of m", False, True),
    ArraySpec("J_hat", ("K", "n"), "float", "kg m^2", "robot i's estimate of J", False, True),
    ArraySpec("z_C_hat", ("K", "n", 2), "float", "m", "robot i's estimate of z_C", False, True),
    ArraySpec("z_i_hat", ("K", "n", 2), "float", "m", "robot i's estimate of its z_i", False, True),
    ArraySpec("v_C_hat", ("K", "n", 2), "float", "m/s", "robot i's estimate of v_C", False, True),
    ArraySpec(
        "omega_hat", ("K", "n"), "float", "rad/s", "robot i's estimate of omega", False, True
    ),
    ArraySpec("phase", ("K", "n"), "int", "-", "robot i's estimator/controller phase", False),
    # --- optional: truths (else computed from `contacts` and `p_C`) ---------------------
    ArraySpec("z_C", ("K", 2), "float", "m", "true z_C = p_G - p_C", False),
    ArraySpec("z_i", ("K", "n", 2), "float", "m", "true z_i = p_Ci - p_G", False),
    # --- optional: robust control extras ------------------------------------------------
    ArraySpec("G_hat", ("K", 3, 3), "float", "-", "input matrix G-hat of eq. (11)", False, True),
    ArraySpec("saturated", ("K", "n"), "bool", "-", "robot i's wrench hit its limit", False),
    ArraySpec(
        "x_hat",
        ("K", "n", 3),
        "float",
        "m/s, rad/s",
        "twist estimate robot i's controller used",
        False,
        True,
    ),
    # --- optional: scalars ----------------------------------------------------------------
    ArraySpec(
        "t_control",
        (),
        "float",
        "s",
        "time the control started (NaN: from t[0])",
        False,
        True,
    ),
    ArraySpec("dt", (), "float", "s", "simulation step", False),
    ArraySpec("log_every", (), "int", "-", "one logged sample every log_every steps", False),
    ArraySpec("seed", (), "int", "-", "random seed of the run", False),
    ArraySpec(
        "schema_version",
        (),
        "int",
        "-",
        f"schema version (= {SCHEMA_VERSION}; always written)",
        False,
    ),
)

SPEC_BY_NAME: dict[str, ArraySpec] = {s.name: s for s in SPECS}
REQUIRED_ARRAYS: tuple[str, ...] = tuple(s.name for s in SPECS if s.required)
OPTIONAL_ARRAYS: tuple[str, ...] = tuple(s.name for s in SPECS if not s.required)
#: per-robot estimator outputs (``phase`` excluded: it is a schedule, not an estimate)
ESTIMATOR_ARRAYS: tuple[str, ...] = (
    "m_hat",
    "J_hat",
    "z_C_hat",
    "z_i_hat",
    "v_C_hat",
    "omega_hat",
)
META_KEYS = ("directory", "scenario_text", "metrics", "extras")


def fmt_shape(shape: tuple[str | int, ...]) -> str:
    if not shape:
        return "()"
    if len(shape) == 1:
        return f"({shape[0]},)"
    return "(" + ", ".join(str(s) for s in shape) + ")"


def _dtype_doc(spec: ArraySpec) -> str:
    return {"float": "float", "int": "int", "bool": "bool"}[spec.kind]


def _schema_doc() -> str:
    lines = [
        "A run directory holds `trajectory.npz` (the arrays below, `numpy.savez`, no pickles),",
        "`scenario.toml` (the resolved scenario), `metrics.json` (`coopmanip.metrics`) and",
        "figures. SI units, world frame unless the name ends in `_body`; K samples, n robots,",
        "V outline vertices, E graph edges. Optional arrays may be absent; estimator outputs",
        "may hold NaN where no estimate exists yet. Arrays not listed here are kept verbatim",
        "(`RunResult.extras`).",
        "",
        "| array | shape | dtype | unit | required | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for s in SPECS:
        meaning = s.meaning + ("; NaN allowed" if s.nan_ok and s.name != "t_control" else "")
        lines.append(
            f"| `{s.name}` | {fmt_shape(s.shape)} | {_dtype_doc(s)} | {s.unit} | "
            f"{'yes' if s.required else 'no'} | {meaning} |"
        )
    return "\n".join(lines) + "\n"


#: README-ready markdown description of the ``trajectory.npz`` schema.
SCHEMA_DOC: str = _schema_doc()


# ----------------------------------------------------------------------------------------
# Checks of one array or scalar (RunResult.validate applies them to every field)
# ----------------------------------------------------------------------------------------


def missing_message(missing: list[str]) -> str:
    parts = [f"'{m}' {fmt_shape(SPEC_BY_NAME[m].shape)}" for m in missing]
    word = "array" if len(missing) == 1 else "arrays"
    return f"missing required {word} " + ", ".join(parts)


_KIND_OK = {"float": "fiu", "int": "iu", "bool": "b"}
_KIND_WORD = {"float": "a real number dtype", "int": "an integer dtype", "bool": "dtype bool"}


def check_array(spec: ArraySpec, value: Any, dims: dict[str, int], bind: str | None = None) -> None:
    name = spec.name
    expected = fmt_shape(spec.shape)
    if value is None:
        raise RunFormatError(missing_message([name]))
    if not isinstance(value, np.ndarray):
        raise RunFormatError(
            f"array '{name}' is not an array (got {type(value).__name__}), expected {expected}"
        )
    if value.ndim != len(spec.shape):
        raise RunFormatError(
            f"array '{name}' has shape {value.shape}, expected {expected} "
            f"({len(spec.shape)} dimensions)"
        )
    if bind is not None and bind not in dims:
        dims[bind] = int(value.shape[spec.shape.index(bind)])
    resolved: list[int | None] = []
    for sym in spec.shape:
        if isinstance(sym, int):
            resolved.append(sym)
        else:
            resolved.append(dims.get(sym))
    actual = tuple(int(s) for s in value.shape)
    if any(r is not None and r != a for r, a in zip(resolved, actual, strict=True)):
        concrete = tuple("?" if r is None else r for r in resolved)
        raise RunFormatError(
            f"array '{name}' has shape {actual}, expected {expected} = {fmt_shape(concrete)}"
        )
    for sym, a in zip(spec.shape, actual, strict=True):
        if isinstance(sym, str):
            dims.setdefault(sym, a)
    if value.dtype.kind not in _KIND_OK[spec.kind]:
        raise RunFormatError(
            f"array '{name}' has dtype {value.dtype}, expected {_KIND_WORD[spec.kind]}"
        )
    if spec.kind == "float" and value.dtype.kind == "f":
        if spec.nan_ok:
            if np.isinf(value).any():
                raise RunFormatError(f"array '{name}' holds infinite values")
        elif not np.isfinite(value).all():
            bad = tuple(int(b) for b in np.argwhere(~np.isfinite(value))[0])
            raise RunFormatError(f"array '{name}' holds non-finite values (first at index {bad})")


def check_scalar(spec: ArraySpec, value: Any) -> None:
    name = spec.name
    if isinstance(value, np.ndarray):  # not 0-d, or __post_init__ would have unwrapped it
        raise RunFormatError(f"scalar '{name}' has shape {value.shape}, expected () (a scalar)")
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise RunFormatError(f"scalar '{name}' must be an integer, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise RunFormatError(f"scalar '{name}' must be a real number, got {value!r}")
    v = float(value)
    if math.isinf(v) or (math.isnan(v) and not spec.nan_ok):
        raise RunFormatError(f"scalar '{name}' must be finite, got {value!r}")


# ----------------------------------------------------------------------------------------
# metrics.json: plain JSON values
# ----------------------------------------------------------------------------------------


def to_jsonable(obj: Any) -> Any:
    """Recursively convert numpy types, tuples and paths to plain JSON types; NaN/inf -> None."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"cannot convert {type(obj).__name__} to JSON")
