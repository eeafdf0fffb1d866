"""Zenoh plumbing shared by the nodes: sessions, publishers and receive channels.

Topology: the world opens a Zenoh **router** session listening on its endpoint; robots
open **client** sessions connecting to it (a star, like robots on one access point).
Zenoh peers do not forward for one another, so with peers each robot would also need a
listening endpoint reachable by its neighbours; a router keeps the command lines to one
endpoint. Multicast scouting is off: every endpoint is explicit.

Publishers use congestion control ``BLOCK`` (a put waits rather than drop) and
``express`` (no batching). Every subscription has its own Zenoh FIFO channel (Rust side,
no Python callback per sample); the node takes samples out with ``try_recv`` or a
blocking ``recv`` that releases the GIL. ``recv`` has no timeout, so a waiting node is
woken by a watchdog thread that publishes an empty sample, local to the session
(``Locality.SESSION_LOCAL``: it never leaves the process), on the key being waited on
once the wait's deadline has passed (checked every :data:`WATCHDOG_PERIOD` s, also
every :data:`WAKE_EVERY` s so that signal handlers run). Waits shorter than
:data:`SHORT_WAIT` s (a real-time deadline) poll ``try_recv`` with short sleeps instead.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Sequence
from typing import Any

from coopmanip.errors import CoopmanipError

__all__ = ["Endpoint", "Transport", "check_endpoint", "zenoh_version"]

Endpoint = str

#: s between the watchdog's checks of a blocked wait
WATCHDOG_PERIOD = 0.02
#: s after which a blocked wait is woken anyway (lets Python run pending signal handlers)
WAKE_EVERY = 0.1
#: waits shorter than this (s) poll instead of blocking
SHORT_WAIT = 0.03
#: s slept between polls of a short wait
POLL_SLEEP = 2e-4
#: s slept between polls of :meth:`Transport.get` over several subscriptions (hand-shakes)
GET_POLL_SLEEP = 2e-3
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


class Transport:
    """One Zenoh session of a node and the FIFO channels of its subscriptions.

    ``mode`` is ``"router"`` (the world) or ``"client"`` (a robot; opening waits for the
    connection, retrying for at most ``connect_timeout`` s). ``subscribe(key)``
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
        import zenoh

        self.zenoh = zenoh
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if connect:  # a client retries until the world is up, at most connect_timeout s
            conf.insert_json5("connect/timeout_ms", str(int(connect_timeout * 1000)))
        try:
            self.session = zenoh.open(conf)
        except Exception as exc:  # zenoh.ZError: bad endpoint, port in use, ...
            where = ", ".join([*listen, *connect])
            why = str(exc).split(" at /")[0]  # drop the Rust source location
            raise CoopmanipError(f"cannot open a Zenoh session on {where}: {why}") from exc
        self.subscribed: list[str] = []
        self._chans: dict[str, _Channel] = {}
        self._order: list[_Channel] = []
        self._next = 0  # round-robin start of get()
        self._pubs: dict[str, Any] = {}
        # the wait in progress: (channel, deadline, since) or None; read by the watchdog
        self._armed: tuple[_Channel, float, float] | None = None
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

    def recv(self, key: str, deadline: float) -> tuple[str, bytes] | None:
        """The next sample on subscription ``key``, or None once ``time.monotonic()``
        passes ``deadline``."""
        item = self.poll(key)
        if item is not None:
            return item
        ch = self._chans[key]
        now = time.monotonic()
        if deadline - now < SHORT_WAIT:
            while now < deadline:
                time.sleep(min(POLL_SLEEP, deadline - now))
                if (item := self.poll(key)) is not None:
                    return item
                now = time.monotonic()
            return None
        self._start_watchdog()
        sub = ch.sub
        while True:
            self._armed = (ch, deadline, now)
            try:
                smp = sub.recv()
            finally:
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
        """Wake a blocked :meth:`recv` past its deadline (or every WAKE_EVERY s)."""
        loc = self.zenoh.Locality.SESSION_LOCAL
        while self.session is not None:
            time.sleep(WATCHDOG_PERIOD)
            armed = self._armed
            if armed is None:
                continue
            ch, deadline, since = armed
            now = time.monotonic()
            if now >= deadline or now - since >= WAKE_EVERY:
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
        try:
            s.close()
        except Exception:  # pragma: no cover - closing a broken session
            pass
