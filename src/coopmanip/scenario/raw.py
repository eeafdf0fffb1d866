"""The scenario's raw-table rules that the typed models delegate to, and the cross-field checks.

Only the scenario package uses this module: :func:`coopmanip.scenario.schema.validate` is
the one way from a raw table to a :class:`~coopmanip.scenario.models.Scenario`, and it
calls these rules through the models.

- :func:`reference_from_dict` / :func:`reference_to_dict`: a reference table (``[reference]``)
  to a :class:`coopmanip.sim.reference.Reference` and back (tables inline);
  :func:`read_reference_csv` reads a table from a CSV file (the ``csv`` module);
- :func:`shape_from_dict`: a load table to a :class:`coopmanip.model.shapes.Shape`;

Errors are :class:`~coopmanip.errors.ScenarioError` (through the models) or the library's
:class:`~coopmanip.sim.reference.ReferenceError` / :class:`~coopmanip.model.shapes.ShapeError`
for the direct calls; each message starts with the dotted field.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import ScenarioError
from coopmanip.model.shapes import (
    SHAPE_KINDS,
    SHAPE_REQUIRED_KEYS,
    Shape,
    ShapeError,
    disk,
    polygon,
    rectangle,
)
from coopmanip.sim.reference import (
    Constant,
    PiecewiseLinear,
    Reference,
    ReferenceError,
    Sinusoid,
    Sum,
    as_sequence,
    describe_value,
    finite_number,
    vec3,
)

__all__ = [
    "read_reference_csv",
    "reference_from_dict",
    "reference_to_dict",
    "resolve_reference",
    "shape_from_dict",
]

_TYPES = ("constant", "sinusoid", "sum", "table")
_KEYS = {
    "constant": ("type", "value"),
    "sinusoid": ("type", "amplitude", "frequency_hz", "phase", "offset"),
    "table": ("type", "times", "values", "csv", "smoothing"),
    "sum": ("type", "terms"),
}
_CSV_COLUMNS = ("t", "vx", "vy", "omega")


# --------------------------------------------------------------------------------------
# reference tables
# --------------------------------------------------------------------------------------


def read_reference_csv(path: str | Path, smoothing: float = 0.0) -> PiecewiseLinear:
    """Read a reference table from a CSV file with columns ``t, vx, vy, omega``.

    Fields are comma separated (the standard library's ``csv`` dialect, so quoted fields
    work); blank lines and lines starting with ``#`` are ignored; an optional header (a
    first line with no numeric field, e.g. ``t,vx,vy,omega``) is skipped. Units: s, m/s,
    m/s, rad/s; ``smoothing`` (s) as in :class:`~coopmanip.sim.reference.PiecewiseLinear`.

    Raises
    ------
    ReferenceError
        Naming the file, the line number and the problem (a ``CoopmanipError``).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # tolerate a BOM
    except UnicodeDecodeError as exc:
        raise ReferenceError(
            f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8"
        ) from None
    except OSError as exc:
        raise ReferenceError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    times: list[float] = []
    values: list[list[float]] = []
    lines: list[int] = []
    seen_content = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in next(csv.reader([line]))]
        where = f"{path}: line {lineno}"
        parsed = [_parse_float(f) for f in fields]
        if not seen_content and all(p is None for p in parsed):
            seen_content = True
            if len(fields) != 4:
                raise ReferenceError(
                    f"{where}: header has {len(fields)} columns, expected 4 "
                    f"({', '.join(_CSV_COLUMNS)})"
                )
            continue
        seen_content = True
        row = _csv_row(fields, parsed, where)
        if times and row[0] <= times[-1]:
            raise ReferenceError(
                f"{where}: times must be strictly increasing, got t = {row[0]!r} after "
                f"t = {times[-1]!r} (line {lines[-1]})"
            )
        times.append(row[0])
        values.append(row[1:])
        lines.append(lineno)
    if not times:
        raise ReferenceError(f"{path}: no data rows (expected columns {', '.join(_CSV_COLUMNS)})")
    try:
        return PiecewiseLinear(np.array(times), np.array(values), smoothing)
    except ReferenceError as exc:
        raise ReferenceError(f"{path}: {exc}") from None


def _parse_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _csv_row(fields: list[str], parsed: list[float | None], where: str) -> list[float]:
    if len(fields) != 4:
        raise ReferenceError(
            f"{where}: expected 4 columns ({', '.join(_CSV_COLUMNS)}), got {len(fields)}"
        )
    row: list[float] = []
    for col, (f, p) in enumerate(zip(fields, parsed, strict=True)):
        if p is None:
            raise ReferenceError(
                f"{where}: column {_CSV_COLUMNS[col]}: cannot parse {f!r} as a number"
            )
        if not math.isfinite(p):
            raise ReferenceError(
                f"{where}: column {_CSV_COLUMNS[col]}: expected a finite number, got {f!r}"
            )
        row.append(p)
    return row


def reference_from_dict(
    d: Mapping[str, Any], prefix: str = "reference", base_dir: str | Path | None = None
) -> Reference:
    """Build a reference from a TOML-like dictionary, validating every field.

    Accepted forms::

        {"type": "constant", "value": [vx, vy, omega]}
        {"type": "sinusoid", "amplitude": [...], "frequency_hz": [...],
         "phase": [...], "offset": [...]}              # phase, offset default to 0
        {"type": "table", "times": [...], "values": [[vx, vy, omega], ...],
         "smoothing": 0.0}                             # smoothing optional (s)
        {"type": "table", "csv": "path.csv", "smoothing": 0.0}
        {"type": "sum", "terms": [{...}, {...}]}

    Parameters
    ----------
    d : Mapping
        The description.
    prefix : str, optional
        Dotted path of ``d`` used in error messages (default ``"reference"``).
    base_dir : str or pathlib.Path, optional
        Directory against which a relative ``csv`` path is resolved (e.g. the scenario
        file's directory); default the current directory.

    Returns
    -------
    Reference

    Raises
    ------
    ReferenceError
        (a ``ValueError``) whose message starts with the dotted field, e.g.
        ``reference.terms[1].amplitude: expected 3 numbers, got 2``, and lists the allowed
        values where there is a choice.
    """
    if not isinstance(d, Mapping):
        raise ReferenceError(f"{prefix}: expected a table (dict), got {describe_value(d)}")
    allowed_types = ", ".join(repr(t) for t in _TYPES)
    if "type" not in d:
        raise ReferenceError(f"{prefix}.type: missing; allowed: {allowed_types}")
    kind = d["type"]
    if not isinstance(kind, str) or kind not in _TYPES:
        raise ReferenceError(f"{prefix}.type: unknown type {kind!r}; allowed: {allowed_types}")
    allowed = _KEYS[kind]
    for key in d:
        if key not in allowed:
            raise ReferenceError(
                f"{prefix}: unknown key {key!r} for type {kind!r}; allowed keys: "
                f"{', '.join(allowed)}"
            )

    def need(key: str) -> Any:
        if key not in d:
            raise ReferenceError(f"{prefix}.{key}: missing (required for type {kind!r})")
        return d[key]

    if kind == "constant":
        return Constant(vec3(need("value"), f"{prefix}.value"))
    if kind == "sinusoid":
        return _sinusoid_from_dict(d, prefix, need)
    if kind == "table":
        return _table_from_dict(d, prefix, base_dir, need)
    # sum
    terms_in = as_sequence(need("terms"), f"{prefix}.terms", "a list of references")
    if not terms_in:
        raise ReferenceError(f"{prefix}.terms: expected at least one reference")
    return Sum(
        tuple(
            reference_from_dict(term, f"{prefix}.terms[{k}]", base_dir)
            for k, term in enumerate(terms_in)
        )
    )


def _sinusoid_from_dict(d: Mapping[str, Any], prefix: str, need: Callable[[str], Any]) -> Reference:
    """A ``type = "sinusoid"`` reference (``phase`` and ``offset`` default to 0)."""
    need("amplitude")
    need("frequency_hz")
    params = {
        key: vec3(d[key], f"{prefix}.{key}") if key in d else (0.0, 0.0, 0.0)
        for key in ("amplitude", "frequency_hz", "phase", "offset")
    }
    for k, f in enumerate(params["frequency_hz"]):
        if f < 0.0:
            raise ReferenceError(
                f"{prefix}.frequency_hz[{k}]: expected a number >= 0 Hz, got {f!r}"
            )
    return Sinusoid(**params)


def _table_from_dict(
    d: Mapping[str, Any],
    prefix: str,
    base_dir: str | Path | None,
    need: Callable[[str], Any],
) -> Reference:
    """A ``type = "table"`` reference: inline ``times``/``values`` or a ``csv`` file
    (relative to ``base_dir``); ``need(key)`` returns a required key or raises."""
    smoothing = finite_number(d.get("smoothing", 0.0), f"{prefix}.smoothing")
    if smoothing < 0.0:
        raise ReferenceError(f"{prefix}.smoothing: expected a number >= 0 s, got {smoothing!r}")
    if "csv" in d:
        for key in ("times", "values"):
            if key in d:
                raise ReferenceError(
                    f"{prefix}.{key}: give either 'csv' or 'times' and 'values', not both"
                )
        csv = d["csv"]
        if not isinstance(csv, str | Path):
            raise ReferenceError(f"{prefix}.csv: expected a file path, got {describe_value(csv)}")
        path = Path(csv)
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        if not path.is_file():
            raise ReferenceError(f"{prefix}.csv: file not found: {path}")
        try:
            return read_reference_csv(path, smoothing)
        except ReferenceError as exc:
            raise ReferenceError(f"{prefix}.csv: {exc}") from None
    if "times" not in d and "values" not in d:
        raise ReferenceError(
            f"{prefix}: type 'table' needs either 'csv' or both 'times' and 'values'"
        )
    times_in = as_sequence(need("times"), f"{prefix}.times", "a list of numbers")
    times = [finite_number(v, f"{prefix}.times[{k}]") for k, v in enumerate(times_in)]
    if not times:
        raise ReferenceError(f"{prefix}.times: expected at least 1 time")
    values_in = as_sequence(need("values"), f"{prefix}.values", "a list of [vx, vy, omega]")
    if len(values_in) != len(times):
        raise ReferenceError(
            f"{prefix}.values: expected {len(times)} rows (one per time), got {len(values_in)}"
        )
    values = [vec3(v, f"{prefix}.values[{k}]") for k, v in enumerate(values_in)]
    try:
        return PiecewiseLinear(np.array(times), np.array(values), smoothing)
    except ReferenceError as exc:
        raise ReferenceError(f"{prefix}.{exc}") from None


def reference_to_dict(ref: Reference) -> dict[str, Any]:
    """The dictionary form of a reference (inverse of :func:`reference_from_dict`).

    Tables are written inline (``times``/``values``, never ``csv``) so that a resolved
    scenario is self-contained. All numbers are Python floats (TOML-writable).

    Parameters
    ----------
    ref : Reference

    Returns
    -------
    dict
    """
    if isinstance(ref, Constant):
        return {"type": "constant", "value": list(ref.value)}
    if isinstance(ref, Sinusoid):
        return {
            "type": "sinusoid",
            "amplitude": list(ref.amplitude),
            "frequency_hz": list(ref.frequency_hz),
            "phase": list(ref.phase),
            "offset": list(ref.offset),
        }
    if isinstance(ref, PiecewiseLinear):
        return {
            "type": "table",
            "times": [float(v) for v in ref.times],
            "values": [[float(v) for v in row] for row in ref.values],
            "smoothing": ref.smoothing,
        }
    if isinstance(ref, Sum):
        return {"type": "sum", "terms": [reference_to_dict(term) for term in ref.terms]}
    raise TypeError(f"reference_to_dict: unsupported reference type {type(ref).__name__}")


def resolve_reference(d: Any, prefix: str = "reference") -> dict[str, Any]:
    """A reference table checked and in its resolved form (defaults filled, a CSV table
    inline); errors are :class:`ScenarioError` naming the field."""
    try:
        ref = reference_from_dict(d, prefix=prefix)
    except ReferenceError as exc:
        msg = str(exc)
        field, _, problem = msg.partition(": ")
        raise ScenarioError(field if problem else prefix, problem or msg) from None
    return reference_to_dict(ref)


# --------------------------------------------------------------------------------------
# load shape
# --------------------------------------------------------------------------------------


def shape_from_dict(d: Mapping[str, Any], prefix: str = "load") -> Shape:
    """Build a shape from a TOML-like table.

    Parameters
    ----------
    d : Mapping
        ``{"shape": "rectangle", "length": 4.0, "width": 2.2}``,
        ``{"shape": "polygon", "vertices": [[x, y], ...]}`` or
        ``{"shape": "disk", "radius": 1.0}`` (optional ``"segments"``, default 64). Reads only
        ``"shape"`` and the keys of its kind; other keys (e.g. ``mass``) are ignored here.
    prefix : str, optional
        Dotted path of the table, used in error messages (``"load.width: ..."``).

    Raises
    ------
    ShapeError
        Missing or unknown ``shape`` (the message lists the allowed kinds), a missing required
        key, or an invalid value; the message names the dotted field.
    """
    allowed = ", ".join(repr(k) for k in SHAPE_KINDS)
    where = f"{prefix}.shape" if prefix else "shape"
    if not isinstance(d, Mapping):
        raise ShapeError(f"{prefix or 'shape'}: must be a table, got {type(d).__name__}")
    if "shape" not in d:
        raise ShapeError(f"{where}: required; one of {allowed}")
    kind = d["shape"]
    if not isinstance(kind, str) or kind not in SHAPE_KINDS:
        raise ShapeError(f"{where}: unknown shape {kind!r}; allowed: {allowed}")
    for key in sorted(SHAPE_REQUIRED_KEYS[kind]):
        if key not in d:
            raise ShapeError(f"{prefix + '.' if prefix else ''}{key}: required for shape {kind!r}")
    if kind == "rectangle":
        return rectangle(d["length"], d["width"], field=prefix)
    if kind == "polygon":
        return polygon(d["vertices"], field=prefix)
    if "segments" in d:
        return disk(d["radius"], d["segments"], field=prefix)
    return disk(d["radius"], field=prefix)
