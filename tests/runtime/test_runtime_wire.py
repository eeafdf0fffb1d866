"""Wire format, key layout and layout hash of the networked runtime (no network)."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.robot import layout as L
from coopmanip.runtime import keys, wire


def test_packet_round_trip_keeps_header_and_float64_payload():
    x = np.array([1.5, -2.25, np.pi, np.nan, 1e-300])
    buf = wire.encode(wire.K_WRENCH, 0xDEADBEEF01234567, 42, 3, 123456789012, x, flags=1)
    assert len(buf) == wire.HEADER.size + 8 * x.size  # compact: header + raw float64
    p = wire.decode(buf)
    assert (p.kind, p.layout, p.scenario, p.robot, p.flags, p.tick) == (
        wire.K_WRENCH, 0xDEADBEEF01234567, 42, 3, 1, 123456789012,
    )  # fmt: skip
    np.testing.assert_array_equal(p.payload, x)  # bit-exact, NaN included
    assert wire.decode(wire.encode(wire.K_HELLO, 1, 2, 0, -1)).payload.size == 0


def test_decode_refuses_foreign_or_truncated_packets():
    good = wire.encode(wire.K_MSG, 1, 2, 0, 5, np.ones(3))
    with pytest.raises(wire.WireError, match="magic"):
        wire.decode(b"PKL!" + good[4:])
    bad_version = bytearray(good)
    bad_version[4:6] = (wire.FORMAT_VERSION + 1).to_bytes(2, "little")
    with pytest.raises(wire.WireError, match="version"):
        wire.decode(bytes(bad_version))
    with pytest.raises(wire.WireError, match="bytes"):
        wire.decode(good[:-8])
    with pytest.raises(wire.WireError, match="shorter"):
        wire.decode(good[:10])


def test_layout_hash_follows_every_record_table(monkeypatch):
    from coopmanip.estimation import layout as E
    from coopmanip.robot.records import Field, Record, Segment

    h = L.layout_hash()
    assert len(h) == 16 and h == L.layout_hash()
    # a width changed in a table (here the last meas field) changes the hash
    rows = (*L.MEAS_TABLE.rows[:-1], Field("M_OSIN", 2, "", "wider"))
    monkeypatch.setattr(L, "MEAS", Record("meas", L.NMEAS + 1, (Segment("meas", 0, rows),)))
    assert L.layout_hash() != h
    monkeypatch.undo()
    # so does a named code the records carry (estimator's part included)
    stage = E.CODES[0]
    more = type(stage)("stage", {**stage.values, "STAGE_X": 10})
    monkeypatch.setattr(E, "CODES", (more, *E.CODES[1:]))
    assert L.layout_hash() != h


def test_keys_are_per_robot_and_sessions_are_checked():
    assert keys.msg("s1", 3) == "coopmanip/s1/robot/3/msg"
    assert keys.sensor("s1", 3) == "coopmanip/s1/robot/3/sensor"
    assert keys.wrench("s1", 0) == "coopmanip/s1/robot/0/wrench"
    assert keys.control("s1") == "coopmanip/s1/world/control"
    for bad in ("a/b", "*", "", "x$y"):
        with pytest.raises(ValueError, match="session"):
            keys.valid_session(bad)


def test_node_commands_reject_bad_input_in_one_line_before_using_the_network(capsys):
    from coopmanip.cli import main

    base = ["robot", "--scenario", "paper-n4", "--set", "dt=0.01", "--set", "duration=0.1"]
    assert main([*base, "--id", "9", "--connect", "tcp/127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "--id 9" in err and "0..3" in err and len(err.strip().splitlines()) == 1
    assert main([*base, "--id", "0", "--connect", "127.0.0.1:7447"]) == 2
    assert "--connect" in capsys.readouterr().err
