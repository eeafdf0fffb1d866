"""Provenance of a run: which code, which libraries, which command, which scenario, when.

:func:`provenance` returns the record stored under ``"provenance"`` in every
``metrics.json`` (:func:`coopmanip.runner.run_scenario`), and :func:`format_provenance`
prints it (``coopmanip show DIR`` for a run directory). Fields (:data:`FIELDS`):

``package_version``
    the installed version of ``coopmanip`` (:func:`importlib.metadata.version`).
``source_hash``
    16 hex digits of SHA-256 over the package's own source files (``*.py`` and the preset
    ``*.toml`` under ``src/coopmanip``, with their relative paths), so two runs with the
    same version but edited sources are told apart.
``python``, ``numpy``, ``numba``, ``mujoco``
    versions (``mujoco``: ``None`` when it is not installed).
``command``
    the command line (``sys.argv``, joined with shell quoting) that made the run.
``scenario_hash``
    :func:`coopmanip.scenario.loader.scenario_hash` of the resolved scenario and seed.
``seed``
    the scenario's seed.
``start_time``
    UTC start of the run, ISO 8601 (``2026-01-31T12:00:00.123456+00:00``).
``wall_time``
    seconds from the start to the moment the record was made (simulation and metrics;
    figures drawn afterwards are not included).
"""

from __future__ import annotations

import datetime
import hashlib
import shlex
import sys
from collections.abc import Mapping, Sequence
from functools import cache, lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from coopmanip.scenario.models import Scenario

__all__ = ["FIELDS", "source_hash", "library_versions", "provenance", "format_provenance"]

#: every key of a provenance record, in the order they are printed
FIELDS: tuple[str, ...] = (
    "package_version",
    "source_hash",
    "python",
    "numpy",
    "numba",
    "mujoco",
    "command",
    "scenario_hash",
    "seed",
    "start_time",
    "wall_time",
)

_PACKAGE_ROOT = Path(__file__).resolve().parent


def source_hash(root: str | Path | None = None) -> str:
    """16 hex digits of SHA-256 over the sources under ``root`` (default: this package):
    every ``*.py`` and ``*.toml`` file, sorted by relative path, path and bytes hashed."""
    base = _PACKAGE_ROOT if root is None else Path(root)
    h = hashlib.sha256()
    files = sorted(
        p for p in base.rglob("*") if p.suffix in (".py", ".toml") and "__pycache__" not in p.parts
    )
    for p in files:
        h.update(p.relative_to(base).as_posix().encode("utf-8"))
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def _package_source_hash() -> str:
    return source_hash()


@cache
def _dist_version(name: str) -> str | None:
    # read once per process: parsing a distribution's metadata costs about 6 ms, and a
    # campaign worker asks for the same versions at every trial
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def package_version() -> str:
    """The installed coopmanip's version (``"unknown"`` if it is not installed)."""
    return _dist_version("coopmanip") or "unknown"


def library_versions() -> dict[str, str | None]:
    """Versions of coopmanip, Python, numpy, numba and mujoco (``None``: not installed)."""
    import numba
    import numpy

    return {
        "package_version": package_version(),
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "mujoco": _dist_version("mujoco"),
    }


def provenance(
    scenario: Scenario | Mapping[str, Any],
    *,
    start: datetime.datetime,
    wall_time: float,
    argv: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The provenance record (keys :data:`FIELDS`) of a run of the resolved ``scenario``
    started at ``start`` (aware UTC datetime) and lasting ``wall_time`` seconds;
    ``argv`` defaults to ``sys.argv``."""
    from coopmanip.scenario.loader import scenario_hash
    from coopmanip.scenario.models import Scenario

    table = scenario.as_dict() if isinstance(scenario, Scenario) else dict(scenario)
    seed = table.get("seed")
    seed = None if seed is None else int(seed)
    args = list(sys.argv if argv is None else argv)
    if args:
        args[0] = Path(args[0]).name
    record: dict[str, Any] = {
        **library_versions(),
        "source_hash": _package_source_hash(),
        "command": shlex.join(args),
        "scenario_hash": scenario_hash(table, seed),
        "seed": seed,
        "start_time": start.astimezone(datetime.UTC).isoformat(),
        "wall_time": float(wall_time),
    }
    return {k: record[k] for k in FIELDS}


def format_provenance(record: Mapping[str, Any]) -> str:
    """``key: value`` lines, one per field of :data:`FIELDS` (missing ones shown as
    ``(missing)``), for ``coopmanip show DIR``."""
    width = max(len(k) for k in FIELDS)
    lines = []
    for k in FIELDS:
        value = record.get(k, "(missing)")
        if k == "wall_time" and isinstance(value, int | float):
            value = f"{value:.3f} s"
        lines.append(f"{k:<{width}}  {'-' if value is None else value}")
    return "\n".join(lines) + "\n"


def describe_run_dir(directory: str | Path) -> str:
    """Text printed by ``coopmanip show DIR`` for a run directory: the provenance of
    ``DIR/metrics.json`` as ``# key: value`` comment lines, then ``DIR/scenario.toml``.

    Raises :class:`coopmanip.errors.CoopmanipError` if ``DIR`` has no ``metrics.json``
    or it is not valid JSON."""
    import json

    from coopmanip.errors import CoopmanipError
    from coopmanip.results import METRICS_FILE, SCENARIO_FILE

    d = Path(directory)
    path = d / METRICS_FILE
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CoopmanipError(
            f"{path}: missing (show DIR needs a run directory written by 'run')"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CoopmanipError(f"{path}: invalid JSON ({exc})") from None
    record = metrics.get("provenance") if isinstance(metrics, dict) else None
    if not isinstance(record, dict):
        head = f"# provenance: none recorded in {path}\n"
    else:
        head = "# provenance\n" + "".join(
            f"# {line}\n" for line in format_provenance(record).splitlines()
        )
    scenario = d / SCENARIO_FILE
    body = scenario.read_text(encoding="utf-8") if scenario.is_file() else ""
    return head + ("\n" + body if body else "")
