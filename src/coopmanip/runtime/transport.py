"""Zenoh plumbing shared by the nodes: sessions, publishers and one receive queue.

Topology: the world opens a Zenoh **router** session listening on its endpoint; robots
open **client** sessions connecting to it (a star, like robots on one access point).
Zenoh peers do not forward for one another, so with peers each robot would also need a
listening endpoint reachable by its neighbours; a router keeps the command lines to one
endpoint. Multicast scouting is off: every endpoint is explicit.

Publishers use congestion control ``BLOCK`` (a put waits rather than drop) and
``express`` (no batching). Received packets go through Python callbacks into one
:class:`queue.SimpleQueue` per node, which the node drains with a deadline.
"""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Sequence
from typing import Any

from coopmanip.errors import CoopmanipError

__all__ = ["Endpoint", "Transport", "check_endpoint", "zenoh_version"]

Endpoint = str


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
    """One Zenoh session of a node and the queue its subscribers feed.

    ``mode`` is ``"router"`` (the world) or ``"client"`` (a robot; opening waits for the
    connection, retrying for at most ``connect_timeout`` s). ``subscribe(key)``
    registers ``key`` (an exact key, never a wildcard); every sample received on any of
    them is queued as ``(key it was published on, bytes)``.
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
        self.queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.subscribed: list[str] = []
        self._subs: list[Any] = []
        self._pubs: dict[str, Any] = {}

    def subscribe(self, key: str) -> None:
        """Queue every sample published on ``key``."""
        q = self.queue

        def on_sample(sample: Any) -> None:
            q.put((str(sample.key_expr), sample.payload.to_bytes()))

        self._subs.append(self.session.declare_subscriber(key, on_sample))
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

    def get(self, deadline: float) -> tuple[str, bytes] | None:
        """The next received ``(key, bytes)``, or None once ``time.monotonic()`` passes
        ``deadline``."""
        timeout = deadline - time.monotonic()
        try:
            if timeout <= 0:
                return self.queue.get_nowait()
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None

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
