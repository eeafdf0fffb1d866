"""Zenoh plumbing shared by the nodes: sessions, publishers and receive channels.

Topology: the world opens a Zenoh **router** session listening on its endpoint. A robot
opens a **peer** session that listens on an endpoint of its own and connects to the world
and to its neighbours' endpoints (``coopmanip robot --listen ... --neighbour ...``; the
launcher passes them): messages then go straight from a robot to its neighbours, and the
world carries only sensor records and wrenches. A robot given no endpoint of its own
opens a **client** session to the world instead (a star: the world's router forwards its
messages). Multicast scouting and gossip are off: every link is one given on a command
line, and a robot is linked to nothing but the world and its neighbours.

Sessions use Zenoh's low-latency transport (``transport/unicast/lowlatency``: a put is
written to the socket by the calling thread, no batching pipeline, no QoS priorities;
every node of a session must use it, and does, through this class), and Zenoh's async
runtimes share one worker thread per process (:data:`ZENOH_RUNTIME`) unless the
environment sets ``ZENOH_RUNTIME``: eleven processes on two cores otherwise run about
six Zenoh threads each, and every sample crosses two of them.

Publishers use congestion control ``BLOCK`` (a put waits rather than drop) and
``express`` (no batching). Every subscription has its own Zenoh FIFO channel (Rust side,
no Python callback per sample); the node takes samples out with ``try_recv`` or a
blocking ``recv`` that releases the GIL. ``recv`` has no timeout, so a waiting node is
woken by a watchdog thread that publishes an empty sample, local to the session
(``Locality.SESSION_LOCAL``: it never leaves the process), on the key being waited on
when the wait's deadline comes (the watchdog sleeps until then on a condition variable,
so a real-time deadline costs one wake-up, not a polling loop), and every
:data:`WAKE_EVERY` s of a long wait so that signal handlers run.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Sequence
from typing import Any

from coopmanip.errors import CoopmanipError

__all__ = ["Endpoint", "Transport", "check_endpoint", "zenoh_version"]

Endpoint = str

#: s after which a blocked wait is woken anyway (lets Python run pending signal handlers)
WAKE_EVERY = 0.1
#: s slept between polls of :meth:`Transport.get` over several subscriptions (hand-shakes)
GET_POLL_SLEEP = 2e-3
#: Zenoh's async runtimes (``ZENOH_RUNTIME``, RON): every one handed over to a single
#: worker thread, unless the environment already sets it
ZENOH_RUNTIME = (
    "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app), "
    "app: (worker_threads: 1))"
)
#: receive buffers (of one 64 KiB batch each) Zenoh keeps per link
RX_BUFFERS = 8
#: ms between the first attempts of a peer to open a link that is not up yet
RETRY_MS = 100
#: samples a subscription's FIFO holds before Zenoh's receive thread waits for the node
CHANNEL_CAPACITY = 4096


class _Channel:
    """One subscription: its key, its FIFO channel and (lazily) its local wake publisher."""

    __slots__ = ("key", "sub", "wake_key", "wake_pub")

    def __init__(self, key: str, sub: Any) -> None:
        self.key = key
        self.sub = sub
        self.wake_key = key.replace("*", "_wake")
        self.wake_pub: Any = None


def zenoh_version() -> str:
    """Installed ``eclipse-zenoh`` version (from package metadata)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eclipse-zenoh")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def check_endpoint(ep: str, option: str) -> str:
    """``ep`` if it looks like a Zenoh endpoint ``proto/address:port``."""
    proto, _, rest = ep.partition("/")
    if proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws") or not rest:
        raise CoopmanipError(
            f"{option} {ep!r}: expected a Zenoh endpoint such as tcp/127.0.0.1:7447 or "
            "tcp/192.168.1.10:7447"
        )
    return ep


#: whether this process has opened a Zenoh session: its runtime's threads exist from then
#: on, and a process forked from this one cannot open a session (``runtime.spawn``)
SESSION_OPENED = False


class Transport:
    """One Zenoh session of a node and the FIFO channels of its subscriptions.

    ``mode`` is ``"router"`` (the world), ``"peer"`` (a robot with its own ``listen``
    endpoint, connecting to the world and its neighbours; links come up in the
    background, retried every :data:`RETRY_MS` ms at first) or ``"client"`` (a robot
    without one; opening waits for the connection, retrying for at most
    ``connect_timeout`` s). ``subscribe(key)``
    registers ``key`` (robots: exact keys only; the world: one ``*`` chunk for every
    robot's wrench); received samples are returned as ``(key it was published on,
    bytes)`` by :meth:`recv` (one subscription) or :meth:`get` (any of them).
    """

    def __init__(
        self,
        mode: str,
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        connect_timeout: float = 60.0,
    ) -> None:
        global SESSION_OPENED
        os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
        import zenoh

        SESSION_OPENED = True  # (runtime.spawn: no node is forked from this process now)

        self.zenoh = zenoh
        conf = zenoh.Config()
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")
        # room for RX_BUFFERS receive buffers per link: with the default (one), every read
        # while the last sample is still queued allocates and zeroes a fresh 64 KiB buffer
        conf.insert_json5("transport/link/rx/buffer_size", str(RX_BUFFERS * 65535))
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if connect and mode == "client":  # retries until the world is up, at most that long
            conf.insert_json5("connect/timeout_ms", str(int(connect_timeout * 1000)))
        if connect:  # a neighbour (or the world) not up yet: try again soon
            retry = {"period_init_ms": RETRY_MS, "period_max_ms": 4 * RETRY_MS,
                     "period_increase_factor": 2}  # fmt: skip
            conf.insert_json5("connect/retry", json.dumps(retry))
        try:
            self.session: Any = zenoh.open(conf)
        except Exception as exc:  # zenoh.ZError: bad endpoint, port in use, ...
            where = ", ".join([*listen, *connect])
            why = str(exc).split(" at /")[0]  # drop the Rust source location
            raise CoopmanipError(f"cannot open a Zenoh session on {where}: {why}") from exc
        self.subscribed: list[str] = []
        self._chans: dict[str, _Channel] = {}
        self._order: list[_Channel] = []
        self._next = 0  # round-robin start of get()
        self._pubs: dict[str, Any] = {}
        # the wait in progress: (channel, deadline, since) or None; guarded by _cv
        self._armed: tuple[_Channel, float, float] | None = None
        self._cv = threading.Condition()
        self._wd_until = 0.0  # monotonic time the watchdog sleeps until
        self._watchdog: threading.Thread | None = None

    def subscribe(self, key: str) -> None:
        """Keep every sample published on ``key`` in a FIFO channel of its own."""
        sub = self.session.declare_subscriber(
            key, self.zenoh.handlers.FifoChannel(CHANNEL_CAPACITY)
        )
        ch = _Channel(key, sub)
        self._chans[key] = ch
        self._order.append(ch)
        self.subscribed.append(key)

    def publisher(self, key: str) -> Any:
        """A reliable, blocking, express publisher on ``key`` (declared once)."""
        pub = self._pubs.get(key)
        if pub is None:
            z = self.zenoh
            pub = self.session.declare_publisher(
                key,
                congestion_control=z.CongestionControl.BLOCK,
                express=True,
                reliability=z.Reliability.RELIABLE,
            )
            self._pubs[key] = pub
        return pub

    def put(self, key: str, data: bytes) -> None:
        """Publish ``data`` on ``key``."""
        self.publisher(key).put(data)

    def poll(self, key: str) -> tuple[str, bytes] | None:
        """A sample already received on subscription ``key``, or None (never waits)."""
        sub = self._chans[key].sub
        while (smp := sub.try_recv()) is not None:
            data = smp.payload.to_bytes()
            if data:  # an empty sample is a (stale) wake-up
                return str(smp.key_expr), data
        return None

    def poll_bytes(self, key: str) -> bytes | None:
        """:meth:`poll` without the key: the payload only (robots' exact-key channels)."""
        try_recv = self._chans[key].sub.try_recv
        while (smp := try_recv()) is not None:
            data = smp.payload.to_bytes()
            if data:
                return data
        return None

    def recv_bytes(self, key: str, deadline: float) -> bytes | None:
        """:meth:`recv` without the key: the payload only, or None past ``deadline``."""
        data = self.poll_bytes(key)
        if data is not None:
            return data
        item = self.recv(key, deadline)
        return None if item is None else item[1]

    def recv(self, key: str, deadline: float) -> tuple[str, bytes] | None:
        """The next sample on subscription ``key``, or None once ``time.monotonic()``
        passes ``deadline``."""
        item = self.poll(key)
        if item is not None:
            return item
        ch = self._chans[key]
        now = time.monotonic()
        if now >= deadline:
            return None
        self._start_watchdog()
        sub = ch.sub
        cv = self._cv
        while True:
            with cv:
                self._armed = (ch, deadline, now)
                if min(deadline, now + WAKE_EVERY) < self._wd_until:
                    cv.notify()  # the watchdog sleeps past this wait's wake-up time
            try:
                smp = sub.recv()
            finally:
                with cv:
                    self._armed = None
            data = smp.payload.to_bytes()
            if data:
                return str(smp.key_expr), data
            now = time.monotonic()  # woken: pending signal handlers have run by now
            if now >= deadline:
                return None

    def get(self, deadline: float) -> tuple[str, bytes] | None:
        """The next sample on any subscription, or None once ``time.monotonic()``
        passes ``deadline`` (one subscription: :meth:`recv`; several: polled in turn)."""
        if len(self._order) == 1:
            return self.recv(self._order[0].key, deadline)
        while True:
            m = len(self._order)
            for j in range(m):
                ch = self._order[(self._next + j) % m]
                if (item := self.poll(ch.key)) is not None:
                    self._next = (self._next + j + 1) % m
                    return item
            now = time.monotonic()
            if now >= deadline:
                return None
            time.sleep(min(GET_POLL_SLEEP, deadline - now))

    def _start_watchdog(self) -> None:
        if self._watchdog is None:
            self._watchdog = threading.Thread(
                target=self._watch, name="coopmanip-transport-watchdog", daemon=True
            )
            self._watchdog.start()

    def _watch(self) -> None:
        """Wake a blocked :meth:`recv` at its deadline (or every WAKE_EVERY s)."""
        loc = self.zenoh.Locality.SESSION_LOCAL
        cv = self._cv
        fired = None  # the wait last woken (not woken twice)
        with cv:
            while self.session is not None:
                armed = self._armed
                now = time.monotonic()
                if armed is None or armed is fired:
                    self._wd_until = now + WAKE_EVERY
                    cv.wait(WAKE_EVERY)
                    continue
                ch, deadline, since = armed
                wake_at = min(deadline, since + WAKE_EVERY)
                if now < wake_at:
                    self._wd_until = wake_at
                    cv.wait(wake_at - now)  # or until woken for an earlier wait
                    continue
                fired = armed
                try:
                    if ch.wake_pub is None:
                        ch.wake_pub = self.session.declare_publisher(
                            ch.wake_key, allowed_destination=loc
                        )
                    ch.wake_pub.put(b"")
                except Exception:  # pragma: no cover - the session is closing
                    return

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        s = getattr(self, "session", None)
        if s is None:
            return
        self.session = None
        with self._cv:
            self._cv.notify()
        try:
            s.close()
        except Exception:  # pragma: no cover - closing a broken session
            pass
