"""Zenoh key layout of a runtime session: who publishes and who subscribes what.

Every key lives under ``coopmanip/<session>/`` (``<session>`` names one run, so several
runs can share a network):

==================================  ==============  =======================================
key                                 publisher       subscribers
==================================  ==============  =======================================
``robot/<i>/sensor``                world           robot i only
``robot/<i>/msg``                   robot i         robot i's neighbours only
``robot/<i>/wrench``                robot i         world (one ``robot/*/wrench``)
``world/control``                   world           every robot
==================================  ==============  =======================================

Constraint II.1 is structural: robot i declares subscribers on exactly its own sensor key,
its neighbours' message keys and the control key (no wildcard), so a message published on
a non-neighbour's key never reaches it (the world, which hears every robot anyway,
subscribes to all wrench keys with one wildcard). The handshake packets travel on the same keys
(hello/ready on the wrench key, ack on the sensor key, probes on the message key; the
stop goes on the control key and on every sensor key), so the
handshake proves every path the run uses.
"""

from __future__ import annotations

__all__ = ["control", "msg", "prefix", "sensor", "wrench", "valid_session"]


def valid_session(session: str) -> str:
    """``session`` if it is a usable key chunk (letters, digits, ``-``, ``_``, ``.``)."""
    from coopmanip.errors import CoopmanipError

    ok = session and all(c.isalnum() or c in "-_." for c in session)
    if not ok:
        raise CoopmanipError(
            f"--session {session!r}: use letters, digits, '-', '_' or '.' (no '/', '*', '$')"
        )
    return session


def prefix(session: str) -> str:
    """``coopmanip/<session>``: the root of every key of the session."""
    return f"coopmanip/{session}"


def sensor(session: str, i: int) -> str:
    """Robot ``i``'s own sensor record (world -> robot i)."""
    return f"{prefix(session)}/robot/{int(i)}/sensor"


def msg(session: str, i: int) -> str:
    """Robot ``i``'s outgoing message (robot i -> its neighbours)."""
    return f"{prefix(session)}/robot/{int(i)}/msg"


def wrench(session: str, i: int) -> str:
    """Robot ``i``'s wrench and logged fields (robot i -> world)."""
    return f"{prefix(session)}/robot/{int(i)}/wrench"


def control(session: str) -> str:
    """The world's control channel (stop) to every robot."""
    return f"{prefix(session)}/world/control"
