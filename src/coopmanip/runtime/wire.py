"""Wire format of the runtime: a fixed header and a float64 payload, never pickle.

Every packet is ``HEADER`` (44 bytes, little endian) followed by ``count`` float64 values:

========  ======  ============================================================
field     type    meaning
========  ======  ============================================================
magic     4s      ``b"CMNP"``
version   u16     :data:`FORMAT_VERSION` (a receiver refuses any other)
kind      u16     packet kind, ``K_*`` below
layout    u64     :func:`coopmanip.robot.layout.layout_hash` of the sender
scenario  u64     :func:`coopmanip.scenario.loader.scenario_hash` (scenario + seed)
robot     i32     robot id the packet is from or for (-1: the world)
flags     i32     kind-specific (``K_ACK``: 1 accepted, 0 refused)
tick      i64     control step ``k`` (``K_MSG``: round index ``r``; -1: none)
count     u32     number of float64 values that follow
========  ======  ============================================================

Payloads (float64, in the records' own layout, ``robot/layout.py``):

- ``K_SENSOR`` world -> robot i: ``meas`` (``NMEAS``) then one delivery flag per inbox
  slot (1.0 delivered, 0.0 dropped by the network model's loss draw of this step);
- ``K_MSG`` robot i -> its neighbours: the robot's outgoing message record;
- ``K_WRENCH`` robot i -> world: ``[f_x, f_y, tau]`` (world frame, N, N m), the age in
  rounds of the oldest message the robot used this step, then the robot's logged state
  fields (the ``log_fields`` of the run, in order);
- ``K_HELLO``, ``K_READY``, ``K_PROBE``, ``K_ACK``, ``K_STOP``: the handshake (no payload,
  except ``K_STOP``: ``[exit code]``).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from coopmanip.errors import CoopmanipError

__all__ = [
    "FORMAT_VERSION",
    "HEADER",
    "MAGIC",
    "Packet",
    "PacketBuffer",
    "WireError",
    "decode",
    "encode",
    "peek",
    "hash_to_int",
    "int_to_hash",
]

MAGIC = b"CMNP"
FORMAT_VERSION = 1
#: magic, version, kind, layout hash, scenario hash, robot id, flags, tick, count
HEADER = struct.Struct("<4sHHQQiiqI")
_unpack = HEADER.unpack_from
#: byte offset of the ``tick`` field in the header
TICK_OFFSET = 32
_TICK = struct.Struct("<q")

K_HELLO = 1  #: robot -> world: "I am robot i with these hashes" (repeated until acked)
K_ACK = 2  #: world -> robot: accepted (flags 1) or refused (flags 0); world's hashes
K_PROBE = 3  #: robot -> neighbours, before the run: proves the message path
K_READY = 4  #: robot -> world: acked and heard every neighbour's probe
K_SENSOR = 5  #: world -> robot: the sensor record of tick k
K_MSG = 6  #: robot -> neighbours: the message of round r
K_WRENCH = 7  #: robot -> world: the wrench (and logged fields) of tick k
K_STOP = 8  #: world -> every robot: the run is over (payload: exit code)

KIND_NAMES = {
    K_HELLO: "hello",
    K_ACK: "ack",
    K_PROBE: "probe",
    K_READY: "ready",
    K_SENSOR: "sensor",
    K_MSG: "msg",
    K_WRENCH: "wrench",
    K_STOP: "stop",
}


class WireError(CoopmanipError):
    """A packet that is not in this format (bad magic, version or length)."""


def hash_to_int(h: str) -> int:
    """A 16-hex-digit hash as the u64 of the header."""
    return int(h, 16)


def int_to_hash(v: int) -> str:
    """The u64 of the header as 16 hex digits."""
    return f"{v:016x}"


class Packet(NamedTuple):
    """A decoded packet; ``payload`` is a read-only float64 view of the bytes (a named
    tuple: cheap to build, once per received packet)."""

    kind: int
    layout: int
    scenario: int
    robot: int
    flags: int
    tick: int
    payload: np.ndarray


def encode(
    kind: int,
    layout: int,
    scenario: int,
    robot: int,
    tick: int,
    payload: np.ndarray | None = None,
    flags: int = 0,
) -> bytes:
    """One packet as bytes: the header, then ``payload`` as float64 (little endian)."""
    if payload is None:
        body = b""
        count = 0
    else:
        a = np.ascontiguousarray(payload, dtype="<f8")
        body = a.tobytes()
        count = a.size
    return (
        HEADER.pack(MAGIC, FORMAT_VERSION, kind, layout, scenario, robot, flags, tick, count) + body
    )


def decode(buf: bytes | bytearray | memoryview) -> Packet:
    """Parse a packet; raises :class:`WireError` if it is not one of this format."""
    if len(buf) < HEADER.size:
        raise WireError(f"packet of {len(buf)} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, kind, layout, scenario, robot, flags, tick, count = _unpack(buf)
    if magic != MAGIC:
        raise WireError(f"bad magic {magic!r} (expected {MAGIC!r}): not a coopmanip packet")
    if version != FORMAT_VERSION:
        raise WireError(f"wire format version {version}, this program speaks {FORMAT_VERSION}")
    if len(buf) != HEADER.size + 8 * count:
        raise WireError(
            f"packet of {len(buf)} bytes, header says {HEADER.size} + 8 x {count} bytes"
        )
    payload = np.frombuffer(buf, dtype="<f8", count=count, offset=HEADER.size)
    return Packet(kind, layout, scenario, robot, flags, tick, payload)


def peek(buf: bytes | bytearray | memoryview) -> tuple[int, int, int, int]:
    """``(kind, robot, flags, tick)`` of a packet, checked as by :func:`decode` but without
    building the payload view (nodes read the payload in place, see :func:`payload`)."""
    n = len(buf)
    if n < HEADER.size:
        raise WireError(f"packet of {n} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, kind, _, _, robot, flags, tick, count = _unpack(buf)
    if magic != MAGIC or version != FORMAT_VERSION or n != HEADER.size + 8 * count:
        decode(buf)  # raises the precise error
    return kind, robot, flags, tick


def payload(buf: bytes | bytearray | memoryview) -> np.ndarray:
    """The float64 values of a packet :func:`peek` accepted (a read-only view)."""
    return np.frombuffer(buf, dtype="<f8", offset=HEADER.size)


class PacketBuffer:
    """One outgoing packet kept for a whole run: the header is packed once, then per send
    only the tick (:meth:`at`) and the float64 values (written into :attr:`values`, a
    view of the buffer) change, so sending makes no new array or bytes object."""

    __slots__ = ("buf", "values")

    def __init__(
        self, kind: int, layout: int, scenario: int, robot: int, count: int, flags: int = 0
    ) -> None:
        self.buf = bytearray(HEADER.size + 8 * int(count))
        HEADER.pack_into(
            self.buf, 0, MAGIC, FORMAT_VERSION, kind, layout, scenario, robot, flags, -1,
            int(count),
        )  # fmt: skip
        self.values = np.frombuffer(self.buf, dtype="<f8", offset=HEADER.size)

    def at(self, tick: int) -> bytearray:
        """The packet with ``tick`` written into its header (the buffer itself)."""
        _TICK.pack_into(self.buf, TICK_OFFSET, tick)
        return self.buf
