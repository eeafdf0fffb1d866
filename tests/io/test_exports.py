"""Exports of a run: MCAP with ROS 2 messages read back with the mcap reader and the ROS 2
decoder, Parquet in long format with units; the ``export`` command and ``run --format``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from builders import run_preset
from coopmanip.cli import main
from coopmanip.results import load_run, save_run

STANDARD = {
    "/load/pose": "geometry_msgs/msg/PoseStamped",
    "/load/twist": "geometry_msgs/msg/TwistStamped",
    "/load/twist_reference": "geometry_msgs/msg/TwistStamped",
    "/tracking_error": "geometry_msgs/msg/TwistStamped",
    "/phase": "std_msgs/msg/Int32",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/markers": "visualization_msgs/msg/MarkerArray",
    "/robot_1/wrench": "geometry_msgs/msg/WrenchStamped",
    "/robot_1/contact_velocity": "geometry_msgs/msg/Vector3Stamped",
    "/robot_1/estimate": "coopmanip_msgs/msg/RobotEstimate",
}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A short paper-n10 run; its estimates (all NaN so early) replaced by random values
    with NaN holes, so that the export of every estimate field is checked on numbers."""
    d = tmp_path_factory.mktemp("exp") / "n10"
    run_preset("paper-n10", ["duration=2.0"], out=d)
    run = load_run(d)
    rng = np.random.default_rng(5)
    for name in ("m_hat", "J_hat", "z_C_hat", "z_i_hat", "v_C_hat", "omega_hat"):
        a = rng.normal(size=np.shape(getattr(run, name)))
        a[: run.K // 4] = np.nan
        setattr(run, name, a)
    save_run(d, run)
    return d


def _read_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    schemas: dict[str, tuple[str, str, str]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
            out.setdefault(channel.topic, []).append((message, msg))
    return header, schemas, out


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _same(a, b) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_mcap_reads_back_with_standard_schemas_and_equal_values(run_dir, tmp_path):
    run = load_run(run_dir)
    path = tmp_path / "run.mcap"
    assert main(["export", str(run_dir), "-o", str(path), "-q"]) == 0
    header, schemas, msgs = _read_mcap(path)
    assert header.profile == "ros2"
    for topic, name in STANDARD.items():
        assert schemas[topic] == (name, "ros2msg", "cdr"), topic
    K, n = run.K, run.n
    ns = np.round(np.asarray(run.t) * 1e9).astype(np.int64)
    assert len(msgs["/load/pose"]) == K and len(msgs[f"/robot_{n}/estimate"]) == K

    for topic in ("/load/pose", "/tf", "/load/twist", f"/robot_{n}/wrench"):
        seqs = [m.sequence for m, _ in msgs[topic]]
        assert seqs == list(range(K)), topic
    for record, msg in msgs["/load/pose"]:
        k = record.sequence
        assert record.log_time == record.publish_time == ns[k] == _stamp(msg)
        assert abs(_stamp(msg) * 1e-9 - run.t[k]) < 1e-9
        assert msg.header.frame_id == "world"
        p = msg.pose.position
        assert (p.x, p.y, p.z) == (run.p_C[k, 0], run.p_C[k, 1], 0.0)
        q = msg.pose.orientation
        assert q.x == q.y == 0.0 and abs(q.z**2 + q.w**2 - 1.0) < 1e-15
        dth = 2.0 * math.atan2(q.z, q.w) - run.theta[k]
        assert abs(math.remainder(dth, 2 * math.pi)) < 1e-12
    for record, msg in msgs["/tf"]:
        k = record.sequence
        (tr,) = msg.transforms
        assert (tr.header.frame_id, tr.child_frame_id) == ("world", "load")
        assert (tr.transform.translation.x, tr.transform.translation.y) == tuple(run.p_C[k])
        assert _stamp(tr) == ns[k]
    twists = {
        "/load/twist": run.x,
        "/load/twist_reference": run.x_ref,
        "/tracking_error": run.x_ref - run.x,
    }
    for topic, x in twists.items():
        for record, msg in msgs[topic]:
            k = record.sequence
            tw = msg.twist
            assert (tw.linear.x, tw.linear.y, tw.angular.z) == tuple(x[k]), topic
            assert _stamp(msg) == ns[k]
    phase = np.asarray(run.phase)
    assert [m.data for _, m in msgs["/phase"]] == phase.min(axis=1).tolist()

    est_arrays = {
        "mass": run.m_hat,
        "inertia": run.J_hat,
        "omega": run.omega_hat,
    }
    for i in range(n):
        for record, msg in msgs[f"/robot_{i + 1}/wrench"]:
            k = record.sequence
            f = msg.wrench.force
            assert (f.x, f.y, f.z) == (run.forces[k, i, 0], run.forces[k, i, 1], 0.0)
            assert msg.wrench.torque.z == run.torques[k, i]
            assert _stamp(msg) == ns[k] == record.log_time
        for record, msg in msgs[f"/robot_{i + 1}/contact_velocity"]:
            k = record.sequence
            assert (msg.vector.x, msg.vector.y) == tuple(run.v_meas[k, i])
        for record, msg in msgs[f"/robot_{i + 1}/estimate"]:
            k = record.sequence
            assert _stamp(msg) == ns[k]
            for field, arr in est_arrays.items():
                assert _same(getattr(msg, field), float(arr[k, i])), field
            for field, arr in (("z_c", run.z_C_hat), ("z_i", run.z_i_hat), ("v_c", run.v_C_hat)):
                v = getattr(msg, field)
                assert _same(v.x, float(arr[k, i, 0])) and _same(v.y, float(arr[k, i, 1]))
            assert msg.phase == phase[k, i]
    assert sum(not math.isnan(m.inertia) for _, m in msgs["/robot_1/estimate"]) > K // 2

    # static geometry: contacts as tf frames of the load, outline as a marker in the load
    ((_, static),) = msgs["/tf_static"]
    for i, tr in enumerate(static.transforms):
        assert (tr.header.frame_id, tr.child_frame_id) == ("load", f"robot_{i + 1}/contact")
        assert (tr.transform.translation.x, tr.transform.translation.y) == tuple(
            run.contacts_body[i]
        )
    ((_, markers),) = msgs["/markers"]
    outline = next(m for m in markers.markers if m.ns == "load_outline")
    assert outline.header.frame_id == "load" and outline.frame_locked
    pts = np.array([[p.x, p.y] for p in outline.points])
    np.testing.assert_array_equal(pts[:-1], run.outline_body)
    np.testing.assert_array_equal(pts[-1], run.outline_body[0])


def test_parquet_long_format_with_units(run_dir, tmp_path):
    import pyarrow.parquet as pq

    run = load_run(run_dir)
    path = tmp_path / "run.parquet"
    assert main(["export", str(run_dir), "-o", str(path), "-q"]) == 0
    table = pq.read_table(path)
    K, n = run.K, run.n
    assert table.num_rows == K * n
    cols = table.to_pydict()
    k = np.asarray(cols["k"])
    robot = np.asarray(cols["robot"])
    np.testing.assert_array_equal(k, np.repeat(np.arange(K), n))
    np.testing.assert_array_equal(robot, np.tile(np.arange(1, n + 1), K))
    np.testing.assert_array_equal(np.asarray(cols["t"]), np.repeat(run.t, n))
    np.testing.assert_array_equal(np.asarray(cols["force_y"]).reshape(K, n), run.forces[..., 1])
    np.testing.assert_array_equal(np.asarray(cols["contact_x"]).reshape(K, n), run.contacts[..., 0])
    np.testing.assert_array_equal(np.asarray(cols["m_hat"], dtype=float).reshape(K, n), run.m_hat)
    np.testing.assert_array_equal(np.asarray(cols["phase"]).reshape(K, n), run.phase)
    np.testing.assert_array_equal(np.asarray(cols["v_C_x"]), np.repeat(run.v_C[:, 0], n))
    # units: on every field and as one JSON map in the table metadata
    units = json.loads(table.schema.metadata[b"coopmanip.units"])
    assert set(units) == set(table.column_names)
    for name in table.column_names:
        assert table.schema.field(name).metadata[b"unit"].decode() == units[name]
    assert units["t"] == "s" and units["force_x"] == "N" and units["J_hat"] == "kg m^2"
    assert units["omega"] == "rad/s" and units["p_C_x"] == "m"
    info = json.loads(table.schema.metadata[b"coopmanip.run"])
    assert info["mass_kg"] == run.mass and info["provenance"]["seed"] == run.seed


def test_export_rejects_unknown_or_mismatched_formats(run_dir, tmp_path, capsys):
    for args in (
        ["-o", str(tmp_path / "x.bag")],
        ["-o", str(tmp_path / "x.mcap"), "--format", "parquet"],
    ):
        assert main(["export", str(run_dir), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("coopmanip: error: ")
    assert not list(tmp_path.iterdir())


def test_run_format_mcap_writes_the_bag(tmp_path):
    out = tmp_path / "r"
    code = main(
        [
            "run",
            "paper-n4",
            "--out",
            str(out),
            "--set",
            "duration=0.5",
            "--no-plots",
            "-q",
            "--format",
            "mcap",
        ]
    )
    assert code == 0
    _, schemas, msgs = _read_mcap(out / "run.mcap")
    assert len(msgs["/load/pose"]) == load_run(out).K
    assert schemas["/robot_4/wrench"][0] == "geometry_msgs/msg/WrenchStamped"
