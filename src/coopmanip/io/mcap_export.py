"""Export a run as an MCAP file with ROS 2 (CDR) messages: ``coopmanip export DIR -o x.mcap``.

The file opens in Foxglove, PlotJuggler and ``ros2 bag`` (profile ``ros2``, message
encoding ``cdr``, schemas ``ros2msg`` with the full definitions, see
:mod:`coopmanip.io.ros2_msgs`), written with the ``mcap`` and ``mcap-ros2-support``
libraries. Times: the run's time ``t`` (s) is the ROS time (``header.stamp`` and the
record's log and publish times, ``round(t * 1e9)`` ns), so a run starting at ``t = 0``
starts at the epoch. Frames (REP 103: x forward, z up, SI units): ``world`` (fixed),
``load`` (at the load's CoM C, its body axes; from ``p_C`` and ``theta``) and
``robot_<i>/contact`` (each robot's contact point, fixed in ``load``). Robots are
numbered 1..n like in the paper and the figures.

Topics (one message per logged sample ``t[k]`` unless said otherwise):

=============================  =====================================  ==================
topic                          type                                   content
=============================  =====================================  ==================
``/load/pose``                 ``geometry_msgs/msg/PoseStamped``      ``p_C``, ``theta``
``/load/twist``                ``geometry_msgs/msg/TwistStamped``     ``v_C``, ``omega``
``/load/twist_reference``      ``geometry_msgs/msg/TwistStamped``     ``v_C_ref``, ...
``/tracking_error``            ``geometry_msgs/msg/TwistStamped``     ``e = x^d - x``
``/phase``                     ``std_msgs/msg/Int32``                 team phase (min)
``/tf``                        ``tf2_msgs/msg/TFMessage``             world -> load
``/tf_static``                 ``tf2_msgs/msg/TFMessage``             load -> contacts
``/markers``                   ``visualization_msgs/msg/MarkerArray`` outline, contacts,
                                                                      comm. links (once)
``/robot_<i>/wrench``          ``geometry_msgs/msg/WrenchStamped``    ``forces``, torque
``/robot_<i>/contact_velocity`` ``geometry_msgs/msg/Vector3Stamped``  ``v_meas``
``/robot_<i>/estimate``        ``coopmanip_msgs/msg/RobotEstimate``   m̂, Ĵ, ẑ_C, ẑ_i, v̂_C, ω̂
=============================  =====================================  ==================

Twists, wrenches and velocities are in ``world`` (``frame_id`` says so); planar vectors
have ``z = 0``, rotations are about z. ``/phase``, ``contact_velocity`` and ``estimate``
are written only when the run logged them. The file's metadata record ``coopmanip``
holds the provenance and the units; ``scenario.toml`` is attached when present.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import CoopmanipError
from coopmanip.io.common import atomic_output, export_target
from coopmanip.io.ros2_msgs import DEFINITIONS
from coopmanip.results import RunResult

__all__ = ["export_mcap", "WORLD_FRAME", "LOAD_FRAME", "contact_frame", "stamp_ns"]

WORLD_FRAME = "world"
LOAD_FRAME = "load"


def contact_frame(i: int) -> str:
    """tf frame of robot ``i``'s contact point (``i`` 0-based; names are 1-based)."""
    return f"robot_{i + 1}/contact"


def stamp_ns(t: np.ndarray) -> np.ndarray:
    """ROS time of run times ``t`` (s): integer nanoseconds, ``round(t * 1e9)``."""
    ns = np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)
    if ns.size and ns.min() < 0:
        raise CoopmanipError(
            f"run time starts at {float(np.min(t)):g} s: MCAP times must be >= 0 s"
        )
    return ns


def _header(ns: int, frame: str) -> dict[str, Any]:
    return {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": frame}


def _vec(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _quat_z(theta: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * theta), "w": math.cos(0.5 * theta)}


def _markers(run: RunResult, ns0: int) -> dict[str, Any]:
    ident = {"position": _vec(0.0, 0.0), "orientation": _quat_z(0.0)}
    outline = np.asarray(run.outline_body, dtype=float)
    cb = np.asarray(run.contacts_body, dtype=float)
    edges = np.asarray(run.edges, dtype=int).reshape(-1, 2)

    def marker(mid: int, ns: str, mtype: int, scale: float, color, points) -> dict[str, Any]:
        return {
            "header": _header(ns0, LOAD_FRAME),
            "ns": ns,
            "id": mid,
            "type": mtype,
            "action": 0,
            "pose": ident,
            "scale": _vec(scale, scale, scale),
            "color": dict(zip("rgba", color, strict=True)),
            "lifetime": {"sec": 0, "nanosec": 0},
            "frame_locked": True,
            "points": [_vec(float(x), float(y)) for x, y in points],
            "colors": [],
            "texture_resource": "",
            "texture": {"header": _header(0, ""), "format": "", "data": []},
            "uv_coordinates": [],
            "text": "",
            "mesh_resource": "",
            "mesh_file": {"filename": "", "data": []},
            "mesh_use_embedded_materials": False,
        }

    closed = np.vstack([outline, outline[:1]])
    markers = [
        marker(0, "load_outline", 4, 0.03, (0.1, 0.1, 0.15, 1.0), closed),  # LINE_STRIP
        marker(1, "contacts", 7, 0.12, (0.12, 0.47, 0.71, 1.0), cb),  # SPHERE_LIST
    ]
    if edges.shape[0]:
        pts = np.stack([cb[edges[:, 0]], cb[edges[:, 1]]], axis=1).reshape(-1, 2)
        markers.append(marker(2, "comm_links", 5, 0.015, (0.12, 0.47, 0.71, 0.6), pts))
    for i in range(cb.shape[0]):
        m = marker(10 + i, "robot_labels", 9, 0.25, (0.0, 0.0, 0.0, 1.0), [])
        m["pose"] = {
            "position": _vec(float(cb[i, 0]), float(cb[i, 1]), 0.2),
            "orientation": _quat_z(0.0),
        }
        m["text"] = str(i + 1)
        markers.append(m)
    return {"markers": markers}


def _metadata(run: RunResult) -> dict[str, str]:
    import json

    from coopmanip.results import SCHEMA_DOC  # noqa: F401  (units live in the schema)

    meta = {
        "time": "header.stamp = run time t (s) as ROS time; starts at the epoch",
        "units": "SI: m, rad, s, m/s, rad/s, N, N m, kg, kg m^2",
        "frames": "world (fixed), load (CoM C, body axes), robot_<i>/contact (in load)",
        "robots": "numbered 1..n as in the paper",
        "mass": repr(float(run.mass)),
        "inertia": repr(float(run.inertia)),
    }
    prov = (run.metrics or {}).get("provenance")
    if isinstance(prov, dict):
        meta["provenance"] = json.dumps(prov, sort_keys=True)
    return meta


def export_mcap(
    run_or_dir: RunResult | str | os.PathLike,
    out: str | os.PathLike,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write the MCAP file of a run (see the module docstring); return its path.

    The file is written to a temporary sibling and renamed when complete (an
    interrupted export leaves nothing behind). ``progress(done, total)`` is called every
    few hundred samples. Raises :class:`coopmanip.results.RunFormatError` for a bad run
    directory and :class:`CoopmanipError` for an output that cannot be written."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    run, path = export_target(run_or_dir, out, ".mcap", "an MCAP export")
    ns = stamp_ns(run.t)
    samples = _Samples(run)
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        sch = {name: w.register_msgdef(name, text) for name, text in DEFINITIONS.items()}
        _write_preamble(w, sch, run, int(ns[0]))
        K = run.K
        for k in range(K):
            tk = int(ns[k])
            samples.write_load(w, sch, k, tk)
            samples.write_robots(w, sch, k, tk)
            if progress is not None and (k % 500 == 0 or k == K - 1):
                progress(k + 1, K)
        w.finish()
    return path


def _write_preamble(w: Any, sch: dict[str, Any], run: RunResult, t0: int) -> None:
    """Metadata, the scenario as an attachment, the static contact frames and the
    markers, all at the first sample's time ``t0`` (ns)."""
    for key, value in _metadata(run).items():
        w.add_metadata(f"coopmanip/{key}", {"value": value})
    if run.scenario_text:
        w.add_attachment(
            0,
            t0,
            "scenario.toml",
            "application/toml",
            run.scenario_text.encode("utf-8"),
        )
    cb = np.asarray(run.contacts_body, dtype=float)
    static = {
        "transforms": [
            {
                "header": _header(t0, LOAD_FRAME),
                "child_frame_id": contact_frame(i),
                "transform": {
                    "translation": _vec(float(cb[i, 0]), float(cb[i, 1])),
                    "rotation": _quat_z(0.0),
                },
            }
            for i in range(run.n)
        ]
    }
    w.write_message("/tf_static", sch["tf2_msgs/msg/TFMessage"], static, t0, t0)
    w.write_message(
        "/markers", sch["visualization_msgs/msg/MarkerArray"], _markers(run, t0), t0, t0
    )


class _Samples:
    """The run's arrays as Python lists (fast to index per message) and the messages of
    one sample."""

    def __init__(self, run: RunResult) -> None:
        self.p_C = np.asarray(run.p_C, dtype=float).tolist()
        self.theta = np.asarray(run.theta, dtype=float).tolist()
        self.v_C = np.asarray(run.v_C, dtype=float).tolist()
        self.omega = np.asarray(run.omega, dtype=float).tolist()
        self.v_ref = np.asarray(run.v_C_ref, dtype=float).tolist()
        self.w_ref = np.asarray(run.omega_ref, dtype=float).tolist()
        self.e = run.e.tolist()
        self.forces = np.asarray(run.forces, dtype=float).tolist()
        self.torques = np.asarray(run.torques, dtype=float).tolist()
        self.v_meas = None if run.v_meas is None else np.asarray(run.v_meas, dtype=float).tolist()
        self.est = _estimates(run)
        phase = None if run.phase is None else np.asarray(run.phase)
        self.team_phase = None if phase is None else phase.min(axis=1).tolist()
        self.phase = None if phase is None else phase.tolist()
        self.robot_topics = [
            (
                f"/robot_{i + 1}/wrench",
                f"/robot_{i + 1}/contact_velocity",
                f"/robot_{i + 1}/estimate",
            )
            for i in range(run.n)
        ]

    def write_load(self, w: Any, sch: dict[str, Any], k: int, tk: int) -> None:
        """Sample ``k`` at ``tk`` ns: the load's pose and transform, twist, reference
        twist, tracking error and the team's phase."""
        hw = _header(tk, WORLD_FRAME)
        x, y = self.p_C[k]
        q = _quat_z(self.theta[k])
        w.write_message(
            "/load/pose",
            sch["geometry_msgs/msg/PoseStamped"],
            {"header": hw, "pose": {"position": _vec(x, y), "orientation": q}},
            tk,
            tk,
            k,
        )
        w.write_message(
            "/tf",
            sch["tf2_msgs/msg/TFMessage"],
            {
                "transforms": [
                    {
                        "header": hw,
                        "child_frame_id": LOAD_FRAME,
                        "transform": {"translation": _vec(x, y), "rotation": q},
                    }
                ]
            },
            tk,
            tk,
            k,
        )
        s_twist = sch["geometry_msgs/msg/TwistStamped"]
        e = self.e
        for topic, v, wz in (
            ("/load/twist", self.v_C[k], self.omega[k]),
            ("/load/twist_reference", self.v_ref[k], self.w_ref[k]),
            ("/tracking_error", e[k][:2], e[k][2]),
        ):
            msg = {
                "header": hw,
                "twist": {"linear": _vec(v[0], v[1]), "angular": _vec(0.0, 0.0, wz)},
            }
            w.write_message(topic, s_twist, msg, tk, tk, k)
        if self.team_phase is not None:
            w.write_message(
                "/phase", sch["std_msgs/msg/Int32"], {"data": int(self.team_phase[k])}, tk, tk, k
            )

    def write_robots(self, w: Any, sch: dict[str, Any], k: int, tk: int) -> None:
        """Sample ``k`` at ``tk`` ns: every robot's wrench, measured contact velocity and
        estimates (those the run logged)."""
        hw = _header(tk, WORLD_FRAME)
        s_wrench = sch["geometry_msgs/msg/WrenchStamped"]
        s_vec = sch["geometry_msgs/msg/Vector3Stamped"]
        s_est = sch["coopmanip_msgs/msg/RobotEstimate"]
        for i, (t_wrench, t_vel, t_est) in enumerate(self.robot_topics):
            f = self.forces[k][i]
            msg = {
                "header": hw,
                "wrench": {
                    "force": _vec(f[0], f[1]),
                    "torque": _vec(0.0, 0.0, self.torques[k][i]),
                },
            }
            w.write_message(t_wrench, s_wrench, msg, tk, tk, k)
            if self.v_meas is not None:
                vm = self.v_meas[k][i]
                msg = {"header": hw, "vector": _vec(vm[0], vm[1])}
                w.write_message(t_vel, s_vec, msg, tk, tk, k)
            if self.est is not None:
                est = {"header": hw, **self.est(k, i)}
                est["phase"] = -1 if self.phase is None else int(self.phase[k][i])
                w.write_message(t_est, s_est, est, tk, tk, k)


def _estimates(run: RunResult) -> Callable[[int, int], dict[str, Any]] | None:
    """Per (sample, robot) estimate fields, NaN where the run did not log one."""
    if not run.has_estimates:
        return None
    K, n = run.K, run.n
    nan1 = np.full((K, n), np.nan)
    nan2 = np.full((K, n, 2), np.nan)

    def get(name: str, fill: np.ndarray) -> list:
        v = getattr(run, name)
        return (fill if v is None else np.asarray(v, dtype=float)).tolist()

    m, J, om = get("m_hat", nan1), get("J_hat", nan1), get("omega_hat", nan1)
    zc, zi, vc = get("z_C_hat", nan2), get("z_i_hat", nan2), get("v_C_hat", nan2)

    def fields(k: int, i: int) -> dict[str, Any]:
        return {
            "mass": m[k][i],
            "inertia": J[k][i],
            "z_c": _vec(*zc[k][i]),
            "z_i": _vec(*zi[k][i]),
            "v_c": _vec(*vc[k][i]),
            "omega": om[k][i],
        }

    return fields
