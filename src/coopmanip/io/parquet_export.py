"""Export a run as a tidy (long-format) table: ``coopmanip export DIR -o run.parquet``.

One row per logged sample ``k`` and robot ``i`` (``K * n`` rows), sorted by ``k`` then
``i``, for pandas (``pd.read_parquet``), polars (``pl.read_parquet``) or any Arrow
reader. Columns:

- ``k`` (int64, sample index), ``t`` (float64, s), ``robot`` (int32, 1..n as in the
  paper);
- the load's state and reference, repeated on the n rows of a sample: ``p_C_x``,
  ``p_C_y``, ``theta``, ``v_C_x``, ``v_C_y``, ``omega``, ``v_C_ref_x``, ``v_C_ref_y``,
  ``omega_ref``, ``e_x``, ``e_y``, ``e_omega`` (``e = x^d - x``), ``e_norm``;
- the robot's own: ``contact_x``, ``contact_y``, ``force_x``, ``force_y``, ``torque``
  and, when logged, ``v_meas_x``, ``v_meas_y``, ``m_hat``, ``J_hat``, ``z_C_hat_x``,
  ``z_C_hat_y``, ``z_i_hat_x``, ``z_i_hat_y``, ``v_C_hat_x``, ``v_C_hat_y``,
  ``omega_hat``, ``phase`` (int64), ``saturated`` (bool).

Vectors are in the world frame. The unit of every column is in the schema: each field's
metadata ``unit`` (e.g. ``b"m/s"``) and the table metadata ``coopmanip.units`` (JSON,
column -> unit); ``coopmanip.run`` holds the true mass and inertia, the frame convention
and the provenance when the run recorded it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from coopmanip.io.common import atomic_output, export_target
from coopmanip.results import RunResult

__all__ = ["export_parquet", "run_table_columns"]


def run_table_columns(run: RunResult) -> dict[str, tuple[np.ndarray, str]]:
    """The long-format columns of a run: name -> (array of length K * n, unit)."""
    K, n = run.K, run.n

    def per_sample(a) -> np.ndarray:
        return np.repeat(np.asarray(a), n, axis=0)

    def per_robot(a) -> np.ndarray:
        a = np.asarray(a)
        return a.reshape(K * n, *a.shape[2:])

    cols: dict[str, tuple[np.ndarray, str]] = {
        "k": (np.repeat(np.arange(K, dtype=np.int64), n), "-"),
        "t": (per_sample(np.asarray(run.t, dtype=float)), "s"),
        "robot": (np.tile(np.arange(1, n + 1, dtype=np.int32), K), "-"),
    }
    load = {
        "p_C": (run.p_C, "m"),
        "theta": (run.theta, "rad"),
        "v_C": (run.v_C, "m/s"),
        "omega": (run.omega, "rad/s"),
        "v_C_ref": (run.v_C_ref, "m/s"),
        "omega_ref": (run.omega_ref, "rad/s"),
    }
    for name, (a, unit) in load.items():
        a = np.asarray(a, dtype=float)
        if a.ndim == 2:
            cols[f"{name}_x"] = (per_sample(a[:, 0]), unit)
            cols[f"{name}_y"] = (per_sample(a[:, 1]), unit)
        else:
            cols[name] = (per_sample(a), unit)
    e = run.e
    cols["e_x"] = (per_sample(e[:, 0]), "m/s")
    cols["e_y"] = (per_sample(e[:, 1]), "m/s")
    cols["e_omega"] = (per_sample(e[:, 2]), "rad/s")
    cols["e_norm"] = (per_sample(run.e_norm), "SI (m/s and rad/s mixed)")
    robot = [
        ("contact", run.contacts, "m"),
        ("force", run.forces, "N"),
        ("torque", run.torques, "N m"),
        ("v_meas", run.v_meas, "m/s"),
        ("m_hat", run.m_hat, "kg"),
        ("J_hat", run.J_hat, "kg m^2"),
        ("z_C_hat", run.z_C_hat, "m"),
        ("z_i_hat", run.z_i_hat, "m"),
        ("v_C_hat", run.v_C_hat, "m/s"),
        ("omega_hat", run.omega_hat, "rad/s"),
        ("phase", run.phase, "-"),
        ("saturated", run.saturated, "-"),
    ]
    for name, arr, unit in robot:
        if arr is None:
            continue
        a = per_robot(arr)
        if a.ndim == 2:
            cols[f"{name}_x"] = (a[:, 0].astype(float), unit)
            cols[f"{name}_y"] = (a[:, 1].astype(float), unit)
        elif a.dtype.kind == "f":
            cols[name] = (a.astype(float), unit)
        else:
            cols[name] = (a, unit)
    return cols


def export_parquet(run_or_dir: RunResult | str | os.PathLike, out: str | os.PathLike) -> Path:
    """Write the long-format table of a run (see the module docstring) to ``out``
    (``.parquet``, zstd-compressed); return its path. Written to a temporary sibling and
    renamed when complete."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    run, path = export_target(run_or_dir, out, ".parquet", "a table export")
    cols = run_table_columns(run)
    fields = [
        pa.field(name, pa.from_numpy_dtype(a.dtype), metadata={"unit": unit})
        for name, (a, unit) in cols.items()
    ]
    info = {
        "mass_kg": float(run.mass),
        "inertia_kg_m2": float(run.inertia),
        "n_robots": run.n,
        "frames": "world frame; robots numbered 1..n",
        "provenance": (run.metrics or {}).get("provenance"),
    }
    meta = {
        "coopmanip.units": json.dumps({k: u for k, (_, u) in cols.items()}),
        "coopmanip.run": json.dumps(info, default=str),
    }
    schema = pa.schema(fields, metadata=meta)
    table = pa.Table.from_arrays([pa.array(a) for a, _ in cols.values()], schema=schema)
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path
