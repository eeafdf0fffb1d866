"""On-disk schema of a run directory: ``trajectory.npz`` + ``scenario.toml`` + ``metrics.json``.

A run directory ``DIR`` holds

- ``DIR/trajectory.npz``: every logged array (:data:`SCHEMA_DOC` lists them), written with
  :func:`numpy.savez` (uncompressed, no pickles);
- ``DIR/scenario.toml``: the resolved scenario, as text written by the caller;
- ``DIR/metrics.json``: the output of :func:`coopmanip.metrics.compute_metrics`;
- figures (``twist.png``/``.pdf``, ...; see :mod:`coopmanip.viz`).

:func:`save_run` writes it (every file atomically: a temporary file in the same directory,
then :func:`os.replace`), :func:`load_run` reads it back into a :class:`RunResult`. Anything
wrong with a directory (missing, truncated, a missing array, a wrong shape) is reported as a
:class:`RunFormatError` whose one-line message names the path and the problem. The
array table and the per-array checks are in :mod:`coopmanip.run_schema` (re-exported here).

Conventions (``docs/architecture.md``): SI units, world frame unless the name ends in
``_body``; K samples, n robots; twist ``x = [v_Cx, v_Cy, omega]``, error ``e = x^d - x``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from coopmanip.errors import one_line
from coopmanip.model.geometry import rot
from coopmanip.run_schema import (
    ESTIMATOR_ARRAYS,
    META_KEYS,
    METRICS_FILE,
    OPTIONAL_ARRAYS,
    REQUIRED_ARRAYS,
    SCENARIO_FILE,
    SCHEMA_DOC,
    SCHEMA_VERSION,
    SPEC_BY_NAME,
    SPECS,
    TRAJECTORY_FILE,
    RunFormatError,
    check_array,
    check_scalar,
    missing_message,
    to_jsonable,
)

__all__ = [
    "SCHEMA_VERSION",
    "SCHEMA_DOC",
    "TRAJECTORY_FILE",
    "SCENARIO_FILE",
    "METRICS_FILE",
    "ESTIMATOR_ARRAYS",
    "REQUIRED_ARRAYS",
    "OPTIONAL_ARRAYS",
    "RunFormatError",
    "RunResult",
    "save_run",
    "load_run",
    "write_metrics",
    "to_jsonable",
]


@dataclass(eq=False)
class RunResult:
    """Everything logged by one run; field names and shapes follow :data:`SCHEMA_DOC`.

    Arrays given as lists are turned into numpy arrays; 0-d arrays given for scalars into
    Python numbers. Nothing is checked until :meth:`validate` (called by :func:`save_run`
    and :func:`load_run`). ``extras`` holds arrays outside the schema (e.g. extra logged
    state); they are saved and loaded verbatim.
    """

    t: np.ndarray
    p_C: np.ndarray
    theta: np.ndarray
    v_C: np.ndarray
    omega: np.ndarray
    contacts: np.ndarray
    forces: np.ndarray
    torques: np.ndarray
    v_C_ref: np.ndarray
    omega_ref: np.ndarray
    mass: float
    inertia: float
    outline_body: np.ndarray
    contacts_body: np.ndarray
    edges: np.ndarray
    v_meas: np.ndarray | None = None
    m_hat: np.ndarray | None = None
    J_hat: np.ndarray | None = None
    z_C_hat: np.ndarray | None = None
    z_i_hat: np.ndarray | None = None
    v_C_hat: np.ndarray | None = None
    omega_hat: np.ndarray | None = None
    phase: np.ndarray | None = None
    z_C: np.ndarray | None = None
    z_i: np.ndarray | None = None
    G_hat: np.ndarray | None = None
    saturated: np.ndarray | None = None
    x_hat: np.ndarray | None = None
    t_control: float | None = None
    dt: float | None = None
    log_every: int | None = None
    seed: int | None = None
    schema_version: int = SCHEMA_VERSION
    directory: Path | None = None
    scenario_text: str | None = None
    metrics: dict | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for spec in SPECS:
            value = getattr(self, spec.name)
            if value is None:
                continue
            if spec.shape:  # array field
                if not isinstance(value, np.ndarray):
                    with contextlib.suppress(ValueError, TypeError):
                        setattr(self, spec.name, np.asarray(value))
            else:  # scalar field: unwrap 0-d arrays / numpy scalars
                if isinstance(value, np.ndarray | np.generic) and np.ndim(value) == 0:
                    setattr(self, spec.name, value.item())
        if self.directory is not None:
            self.directory = Path(self.directory)
        extras = dict(self.extras or {})
        for key, value in extras.items():
            if not isinstance(value, np.ndarray):
                with contextlib.suppress(ValueError, TypeError):
                    extras[key] = np.asarray(value)
        self.extras = extras

    # -- construction / conversion ---------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, strict: bool = True) -> RunResult:
        """Build from a mapping of schema names (plus ``directory``, ``scenario_text``,
        ``metrics``, ``extras``). Keys outside the schema raise :class:`RunFormatError` if
        ``strict`` (catches typos), else go to ``extras``; missing required keys always
        raise."""
        known = set(SPEC_BY_NAME) | set(META_KEYS)
        unknown = [k for k in data if k not in known]
        if strict and unknown:
            raise RunFormatError(
                "unknown run field(s) "
                + ", ".join(repr(k) for k in sorted(unknown))
                + " (see SCHEMA_DOC; use strict=False to keep them as extras)"
            )
        missing = [k for k in REQUIRED_ARRAYS if k not in data or data[k] is None]
        if missing:
            raise RunFormatError(missing_message(missing))
        kwargs = {k: data[k] for k in known if k in data}
        extras = dict(kwargs.pop("extras", None) or {})
        extras.update({k: data[k] for k in unknown})
        return cls(**kwargs, extras=extras)

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any]) -> RunResult:
        """Build from the engine's array dict (``from_dict(arrays, strict=False)``)."""
        return cls.from_dict(arrays, strict=False)

    def arrays(self) -> dict[str, np.ndarray]:
        """The schema fields that are present, as numpy arrays (scalars as 0-d arrays)."""
        out: dict[str, np.ndarray] = {}
        for spec in SPECS:
            value = getattr(self, spec.name)
            if value is None:
                continue
            out[spec.name] = np.asarray(value)
        return out

    def equals(self, other: RunResult) -> bool:
        """Exact equality of every schema field and of ``extras`` (NaN equal to NaN, None
        only to None); ``directory``, ``scenario_text`` and ``metrics`` are not compared."""
        if set(self.extras) != set(other.extras):
            return False
        pairs = [(getattr(self, s.name), getattr(other, s.name)) for s in SPECS]
        pairs += [(self.extras[k], other.extras[k]) for k in self.extras]
        for a, b in pairs:
            if (a is None) != (b is None):
                return False
            if a is None:
                continue
            a, b = np.asarray(a), np.asarray(b)
            if a.shape != b.shape:
                return False
            if a.dtype.kind in "fc" or b.dtype.kind in "fc":
                if not np.array_equal(a, b, equal_nan=True):
                    return False
            elif not np.array_equal(a, b):
                return False
        return True

    # -- derived quantities ----------------------------------------------------------------

    @property
    def K(self) -> int:
        """Number of samples."""
        return int(np.shape(self.t)[0])

    @property
    def n(self) -> int:
        """Number of robots."""
        return int(np.shape(self.contacts_body)[0])

    @property
    def x(self) -> np.ndarray:
        """Twist ``[v_Cx, v_Cy, omega]``, shape (K, 3)."""
        return np.column_stack([self.v_C, self.omega])

    @property
    def x_ref(self) -> np.ndarray:
        """Reference twist ``x^d``, shape (K, 3)."""
        return np.column_stack([self.v_C_ref, self.omega_ref])

    @property
    def e(self) -> np.ndarray:
        """True twist error ``e = x^d - x``, shape (K, 3)."""
        return self.x_ref - self.x

    @property
    def e_norm(self) -> np.ndarray:
        """``||e||`` per sample, shape (K,)."""
        return np.linalg.norm(self.e, axis=1)

    @property
    def control_start(self) -> float | None:
        """``t_control`` if it is a finite number, else None (control from ``t[0]``)."""
        tc = self.t_control
        if tc is None:
            return None
        tc = float(tc)
        return tc if math.isfinite(tc) else None

    @property
    def has_estimates(self) -> bool:
        """True if at least one estimator output array is present."""
        return any(getattr(self, name) is not None for name in ESTIMATOR_ARRAYS)

    @property
    def p_G(self) -> np.ndarray:
        """Centroid of the contact points, shape (K, 2)."""
        return np.mean(self.contacts, axis=1)

    @property
    def z_C_true(self) -> np.ndarray:
        """True ``z_C = p_G - p_C`` (K, 2): stored ``z_C`` if present, else from contacts."""
        if self.z_C is not None:
            return np.asarray(self.z_C)
        return self.p_G - np.asarray(self.p_C)

    @property
    def z_i_true(self) -> np.ndarray:
        """True ``z_i = p_Ci - p_G`` (K, n, 2): stored ``z_i`` if present, else computed."""
        if self.z_i is not None:
            return np.asarray(self.z_i)
        contacts = np.asarray(self.contacts)
        return contacts - contacts.mean(axis=1, keepdims=True)

    def outline_world(self, k: int = 0) -> np.ndarray:
        """Load outline in the world frame at sample ``k``, shape (V, 2)."""
        theta = float(np.asarray(self.theta)[k])
        return np.asarray(self.p_C)[k] + rot(theta, np.asarray(self.outline_body))

    # -- validation --------------------------------------------------------------------------

    def validate(self) -> RunResult:
        """Check shapes, dtypes and finiteness of every field; return ``self``.

        Raises :class:`RunFormatError` naming the first offending array and the expected
        shape, e.g. ``array 'forces' has shape (10, 3, 2), expected (K, n, 2) = (10, 4, 2)``.
        """
        dims: dict[str, int] = {}
        # bind the symbols from their defining arrays first, for clear messages
        for name, symbol in (("t", "K"), ("contacts_body", "n"), ("outline_body", "V")):
            check_array(SPEC_BY_NAME[name], getattr(self, name), dims, bind=symbol)
        check_array(SPEC_BY_NAME["edges"], self.edges, dims, bind="E")
        for spec in SPECS:
            value = getattr(self, spec.name)
            if value is None:
                if spec.required:
                    raise RunFormatError(missing_message([spec.name]))
                continue
            if spec.shape:
                check_array(spec, value, dims)
            else:
                check_scalar(spec, value)
        t = np.asarray(self.t)
        if t.shape[0] < 1:
            raise RunFormatError("array 't' is empty, expected at least one sample")
        if t.shape[0] > 1 and not np.all(np.diff(t) > 0):
            k = int(np.flatnonzero(~(np.diff(t) > 0))[0])
            raise RunFormatError(
                f"array 't' must be strictly increasing (t[{k}] = {float(t[k])!r}, "
                f"t[{k + 1}] = {float(t[k + 1])!r})"
            )
        if dims["V"] < 3:
            raise RunFormatError(
                f"array 'outline_body' has {dims['V']} vertices, expected a polygon (V >= 3)"
            )
        edges = np.asarray(self.edges)
        if edges.size and (edges.min() < 0 or edges.max() >= dims["n"]):
            raise RunFormatError(
                f"array 'edges' holds robot indices outside [0, n) = [0, {dims['n']})"
            )
        if edges.size and np.any(edges[:, 0] == edges[:, 1]):
            raise RunFormatError("array 'edges' holds a self-loop (i, i)")
        for name in ("mass", "inertia"):
            if not float(getattr(self, name)) > 0:
                raise RunFormatError(f"scalar '{name}' must be > 0, got {getattr(self, name)!r}")
        if self.dt is not None and not float(self.dt) > 0:
            raise RunFormatError(f"scalar 'dt' must be > 0, got {self.dt!r}")
        if self.log_every is not None and int(self.log_every) < 1:
            raise RunFormatError(f"scalar 'log_every' must be >= 1, got {self.log_every!r}")
        for key, value in self.extras.items():
            if key in SPEC_BY_NAME or key in META_KEYS or not key.isidentifier():
                raise RunFormatError(f"extra array name {key!r} is reserved or not an identifier")
            if not isinstance(value, np.ndarray) or value.dtype.kind not in "biufc":
                raise RunFormatError(
                    f"extra array {key!r} must be a numeric or bool array, got "
                    f"{getattr(value, 'dtype', type(value).__name__)}"
                )
        if int(self.schema_version) != SCHEMA_VERSION:
            raise RunFormatError(
                f"unsupported schema_version {self.schema_version!r} "
                f"(this coopmanip reads version {SCHEMA_VERSION})"
            )
        return self


# ----------------------------------------------------------------------------------------
# save / load
# ----------------------------------------------------------------------------------------


def _atomic_write(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` through a temporary sibling file and :func:`os.replace`."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "xb") as fh:  # 'x': honours the umask, never clobbers
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _arrays_for_disk(run: RunResult) -> dict[str, np.ndarray]:
    out = {}
    for name, arr in run.arrays().items():
        spec = SPEC_BY_NAME[name]
        if spec.kind == "float" and arr.dtype.kind != "f":
            arr = arr.astype(np.float64)
        elif spec.kind == "int" and name == "edges":
            arr = arr.astype(np.int64)
        out[name] = arr
    out["schema_version"] = np.asarray(SCHEMA_VERSION, dtype=np.int64)
    return out


def write_metrics(directory: str | os.PathLike, metrics: Mapping[str, Any]) -> Path:
    """Write ``DIR/metrics.json`` atomically (NaN -> null); return its path."""
    path = Path(directory) / METRICS_FILE
    text = json.dumps(to_jsonable(metrics), indent=2, allow_nan=False) + "\n"
    _atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
    return path


def save_run(
    directory: str | os.PathLike,
    result: RunResult | Mapping[str, Any],
    scenario_text: str | None = None,
    metrics: Mapping[str, Any] | None = None,
) -> Path:
    """Validate ``result`` and write it to ``directory`` (created if needed); return the path.

    ``scenario_text`` / ``metrics`` default to ``result.scenario_text`` / ``result.metrics``;
    when neither is given the corresponding file is not written (an existing one is left
    untouched). A dict ``result`` is read with :meth:`RunResult.from_arrays` (arrays outside
    the schema are kept as ``extras``). Every file is written atomically.
    """
    run = result if isinstance(result, RunResult) else RunResult.from_arrays(result)
    run.validate()
    if scenario_text is None:
        scenario_text = run.scenario_text
    if metrics is None:
        metrics = run.metrics
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {**run.extras, **_arrays_for_disk(run)}
    _atomic_write(directory / TRAJECTORY_FILE, lambda fh: np.savez(fh, **arrays))  # type: ignore[arg-type]
    if scenario_text is not None:
        data = scenario_text.encode("utf-8")
        _atomic_write(directory / SCENARIO_FILE, lambda fh: fh.write(data))
    if metrics is not None:
        write_metrics(directory, metrics)
    return directory


def load_run(directory: str | os.PathLike) -> RunResult:
    """Read a run directory written by :func:`save_run`.

    Raises :class:`RunFormatError` (one line, naming the path) if the directory or
    ``trajectory.npz`` is missing, the archive is unreadable, a required array is missing or
    an array has the wrong shape/dtype; also for an unreadable ``metrics.json`` or
    ``scenario.toml``. Arrays not in the schema go to ``extras``.
    """
    directory = Path(directory)
    if not directory.exists():
        raise RunFormatError(f"{directory}: run directory does not exist")
    if not directory.is_dir():
        raise RunFormatError(f"{directory}: not a directory (expected a run directory)")
    path = directory / TRAJECTORY_FILE
    if not path.is_file():
        raise RunFormatError(f"{path}: missing (a run directory must contain {TRAJECTORY_FILE})")
    try:
        loaded = np.load(path, allow_pickle=False)
    except Exception as exc:  # BadZipFile, OSError, ValueError, EOFError, ...
        raise RunFormatError(f"{path}: not a readable .npz archive ({one_line(exc)})") from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise RunFormatError(f"{path}: is a single .npy array, expected an .npz archive")
    raw: dict[str, np.ndarray] = {}
    key = "?"
    try:
        with loaded:
            for key in loaded.files:
                raw[key] = loaded[key]
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise RunFormatError(
                f"{path}: array '{key}' is a pickled Python object, which is refused (a "
                "pickle can run code when loaded); a coopmanip trajectory holds none"
            ) from None
        raise RunFormatError(
            f"{path}: corrupt .npz archive, cannot read array '{key}' ({one_line(exc)})"
        ) from None
    except Exception as exc:  # truncated member, CRC error, ...
        raise RunFormatError(
            f"{path}: corrupt .npz archive, cannot read array '{key}' ({one_line(exc)})"
        ) from None

    version = raw.get("schema_version")
    if version is not None and (version.shape != () or int(version) != SCHEMA_VERSION):
        raise RunFormatError(
            f"{path}: unsupported schema_version {version.tolist()!r} "
            f"(this coopmanip reads version {SCHEMA_VERSION})"
        )
    try:
        raw = {k: v for k, v in raw.items() if k not in META_KEYS}
        run = RunResult.from_dict(raw, strict=False)
        run.validate()
    except RunFormatError as exc:
        raise RunFormatError(f"{path}: {exc}") from None

    run.directory = directory
    scenario_path = directory / SCENARIO_FILE
    if scenario_path.is_file():
        try:
            run.scenario_text = scenario_path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise RunFormatError(f"{scenario_path}: unreadable ({one_line(exc)})") from None
    metrics_path = directory / METRICS_FILE
    if metrics_path.is_file():
        try:
            metrics = json.loads(metrics_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise RunFormatError(f"{metrics_path}: invalid JSON ({one_line(exc)})") from None
        if not isinstance(metrics, dict):
            raise RunFormatError(
                f"{metrics_path}: expected a JSON object of metrics, got a JSON "
                f"{type(metrics).__name__}"
            )
        run.metrics = metrics
    return run
