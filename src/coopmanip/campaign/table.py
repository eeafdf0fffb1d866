"""The campaign's results table: one Parquet file, one row per trial.

``DIR/results.parquet`` is the table. It is only ever replaced whole (written beside it,
then renamed over it), so pandas (``pd.read_parquet``) and polars (``pl.read_parquet``)
can read it at any moment and see a complete table. Each finished trial is first written
as its own fragment, ``DIR/fragments/<trial_id>.json`` (the row as one JSON object, also
written then renamed), so a killed campaign loses no finished trial;
:meth:`ResultsTable.compact` folds the fragments into the table (during a sweep every few
seconds, and at its end). A fragment is JSON rather than a one-row Parquet file because
it is written and read once per trial by the process that runs the campaign: about 0.3 ms
each way against 7-8 ms for Parquet, time the trials' workers would otherwise lose on
two cores. JSON keeps what a row holds (text, integers, floats, booleans, null); the
table's column types are decided when fragments are folded in. Fragments written as
Parquet (``*.parquet``) are read as well.
:func:`read_table` returns the table with any fragments not yet folded in.

Columns: ``campaign``, ``trial_id`` (``scenario_hash(resolved, seed)``), ``point``,
``label``, ``seed_index``, ``seed``, ``status`` (ok / failed / diverged /
estimation-failed), ``error``, ``wall_time_s``, ``version`` (coopmanip), ``host``,
``finished_at`` (UTC), ``run_dir`` (relative to DIR, "" if none); then ``param.<dotted
key>`` for each varied parameter, ``metric.<dotted key>`` for each collected metric,
``provenance.<key>`` when runs carry provenance, and ``metrics_json`` (the whole
``metrics.json`` of the trial as text).

Rows of trials the campaign no longer contains (its base or parameters changed) are moved
to ``DIR/superseded.parquet`` rather than deleted.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

__all__ = ["FIXED_COLUMNS", "ResultsTable", "read_table"]

FIXED_COLUMNS: tuple[str, ...] = (
    "campaign", "trial_id", "point", "label", "seed_index", "seed", "status", "error",
    "wall_time_s", "version", "host", "finished_at", "run_dir",
)  # fmt: skip
_STRING = {"campaign", "trial_id", "label", "status", "error", "version", "host",
           "finished_at", "run_dir", "metrics_json"}  # fmt: skip
_INT = {"point", "seed_index", "seed"}

TABLE = "results.parquet"
SUPERSEDED = "superseded.parquet"
FRAGMENTS = "fragments"


def _column_order(names: Iterable[str]) -> list[str]:
    names = list(dict.fromkeys(names))
    rest = [c for c in names if c not in FIXED_COLUMNS and c != "metrics_json"]

    def group(c: str) -> int:
        for i, p in enumerate(("param.", "metric.", "provenance.")):
            if c.startswith(p):
                return i
        return 3

    params = [c for c in rest if group(c) == 0]  # keep the campaign's order
    others = sorted((c for c in rest if group(c) > 0), key=lambda c: (group(c), c))
    tail = ["metrics_json"] if "metrics_json" in names else []
    return [*FIXED_COLUMNS, *params, *others, *tail]


def _array(name: str, values: list[Any]):
    import pyarrow as pa

    if name in _STRING:
        return pa.array([None if v is None else str(v) for v in values], pa.string())
    if name in _INT:
        return pa.array(values, pa.int64())
    kinds = {type(v) for v in values if v is not None}
    if not kinds:
        return pa.array(values, pa.float64())
    if kinds <= {bool}:
        return pa.array(values, pa.bool_())
    if kinds <= {int}:
        return pa.array(values, pa.int64())
    if kinds <= {int, float}:
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    return pa.array([None if v is None else str(v) for v in values], pa.string())


def rows_to_table(rows: list[dict[str, Any]]):
    """A pyarrow Table of ``rows`` (dicts), columns in the documented order; a value
    missing from a row is null; a column mixing numbers and text is stored as text."""
    import pyarrow as pa

    names = _column_order([k for r in rows for k in r] or FIXED_COLUMNS)
    return pa.table({n: _array(n, [r.get(n) for r in rows]) for n in names})


def _replace_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` a file beside ``path``, then rename it over ``path``: readers see
    the old file or the new one, never part of one (``sweep_temporaries`` removes what a
    killed writer left)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_atomic(table, path: Path) -> None:
    import pyarrow.parquet as pq

    _replace_atomically(path, lambda tmp: pq.write_table(table, tmp))


def _read_rows(path: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def _plain(v: Any) -> Any:
    """A value JSON has no type for: a numpy scalar as its Python value, else its text."""
    item = getattr(v, "item", None)
    return item() if callable(item) else str(v)


def _write_fragment(row: dict[str, Any], path: Path) -> None:
    text = json.dumps(row, default=_plain)
    _replace_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _read_fragment(path: Path) -> list[dict[str, Any]]:
    if path.suffix == ".parquet":  # written by an earlier version
        return _read_rows(path)
    row = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(row, dict) or "trial_id" not in row:
        raise ValueError(f"{path}: not a fragment of a results table")
    return [row]


class ResultsTable:
    """The table of the campaign directory ``out`` (see the module docstring).

    One writer at a time (a sweep holds ``DIR/.lock``); any number of readers.
    """

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.path = self.out / TABLE
        self.fragments = self.out / FRAGMENTS

    def sweep_temporaries(self) -> None:
        """Remove temporary files a killed writer left behind."""
        for d in (self.out, self.fragments):
            if d.is_dir():
                for p in d.glob(".*.tmp"):
                    p.unlink(missing_ok=True)

    def append(self, row: dict[str, Any]) -> None:
        """Record one finished trial (atomically, as its own fragment)."""
        self.fragments.mkdir(parents=True, exist_ok=True)
        _write_fragment(row, self.fragments / f"{row['trial_id']}.json")

    def _fragment_rows(self, writer: bool = False) -> tuple[list[dict[str, Any]], list[Path]]:
        if not self.fragments.is_dir():
            return [], []
        stamped = []
        for p in (*self.fragments.glob("*.json"), *self.fragments.glob("*.parquet")):
            try:
                stamped.append((p.stat().st_mtime_ns, p))
            except FileNotFoundError:  # folded into the table meanwhile
                pass
        rows, read = [], []
        for _, p in sorted(stamped):
            try:
                rows.extend(_read_fragment(p))
                read.append(p)
            except FileNotFoundError:
                pass
            except (OSError, ValueError):  # unreadable: not a fragment this table wrote
                if writer:
                    p.unlink(missing_ok=True)
        return rows, read

    def rows(self) -> dict[str, dict[str, Any]]:
        """Every recorded trial, trial id -> row (a later record of a trial wins).

        Safe while a sweep writes: the fragments are read before the table, so a
        compaction in between can only make a trial appear twice (merged), never vanish.
        """
        frag_rows = self._fragment_rows()[0]
        out: dict[str, dict[str, Any]] = {}
        if self.path.is_file():
            for r in _read_rows(self.path):
                out[r["trial_id"]] = r
        for r in frag_rows:
            out[r["trial_id"]] = r
        return out

    def compact(
        self, keep: Iterable[str] | None = None, order: dict[str, tuple] | None = None
    ) -> int:
        """Fold the fragments into ``results.parquet`` (atomically), then delete them.

        ``keep``: the trial ids of the campaign; other rows go to ``superseded.parquet``.
        ``order``: trial id -> sort key of its row. Returns the number of rows.
        """
        self.out.mkdir(parents=True, exist_ok=True)
        rows: dict[str, dict[str, Any]] = {}
        if self.path.is_file():
            for r in _read_rows(self.path):
                rows[r["trial_id"]] = r
        frag_rows, frag_paths = self._fragment_rows(writer=True)
        for r in frag_rows:
            rows[r["trial_id"]] = r
        if keep is not None:
            keep = set(keep)
            old = [r for k, r in rows.items() if k not in keep]
            if old:
                sup = self.out / SUPERSEDED
                prev = _read_rows(sup) if sup.is_file() else []
                ids = {r["trial_id"] for r in old}
                merged = [r for r in prev if r["trial_id"] not in ids] + old
                _write_atomic(rows_to_table(merged), sup)
                rows = {k: r for k, r in rows.items() if k in keep}
        values = list(rows.values())
        if order is not None:
            last = (float("inf"),)
            values.sort(key=lambda r: order.get(r["trial_id"], last))
        _write_atomic(rows_to_table(values), self.path)
        for p in frag_paths:
            p.unlink(missing_ok=True)
        return len(values)


def read_table(out: str | Path, *, superseded: bool = False):
    """The campaign table of ``out`` as a pandas DataFrame, including trials finished
    since the last compaction (``superseded=True``: the superseded rows instead)."""
    import pandas as pd

    t = ResultsTable(out)
    if superseded:
        p = t.out / SUPERSEDED
        return pd.read_parquet(p) if p.is_file() else rows_to_table([]).to_pandas()
    if not (t.path.is_file() or t.fragments.is_dir()):
        from coopmanip.errors import CoopmanipError

        raise CoopmanipError(f"{out}: no campaign table here ({TABLE}); run 'coopmanip sweep'")
    rows = list(t.rows().values())
    table = rows_to_table(rows)
    return table.to_pandas()
