"""Termination signals as interrupts: SIGTERM (sent by ``timeout``, SLURM, systemd) and
SIGHUP behave like Ctrl-C, so a long run saves what it computed before it exits.

:func:`interrupts_from_signals` installs handlers that raise :class:`Terminated` (a
:class:`KeyboardInterrupt`) in the main thread; :func:`last_signal_name` tells which
signal arrived last, so the caller can choose the exit status (130 for SIGINT, 143 for
SIGTERM).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = [
    "Terminated",
    "interrupts_from_signals",
    "last_signal",
    "last_signal_name",
    "pending",
]

_last: int | None = None
#: a signal arrived while the handlers were active (cleared when they are removed)
_pending = False


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when SIGTERM (or SIGHUP) arrives."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _handler(signum: int, _frame) -> None:
    global _last, _pending
    _last = signum
    _pending = True
    raise Terminated(signum)


def _sigint(signum: int, frame) -> None:
    global _last, _pending
    _last = signum
    _pending = True
    signal.default_int_handler(signum, frame)


def pending() -> bool:
    """True once a signal arrived under :func:`interrupts_from_signals` (until its handlers
    are removed). Long loops poll it, because the interrupt raised by the handler is lost
    when it lands inside a finalizer (``__del__``), e.g. while numba compiles."""
    return _pending


def last_signal() -> int | None:
    """The number of the last SIGINT/SIGTERM/SIGHUP received under the handlers, or None."""
    return _last


def last_signal_name() -> str | None:
    """``"SIGTERM"``, ``"SIGINT"``, ... for :func:`last_signal`, or None."""
    return None if _last is None else signal.Signals(_last).name


@contextlib.contextmanager
def interrupts_from_signals() -> Iterator[None]:
    """While active (main thread only; elsewhere a no-op), SIGTERM and SIGHUP raise
    :class:`Terminated` and SIGINT raises :class:`KeyboardInterrupt`, each recorded for
    :func:`last_signal`. The previous handlers are restored on exit."""
    global _last, _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _last = None
    _pending = False
    wanted = {signal.SIGINT: _sigint, signal.SIGTERM: _handler}
    if hasattr(signal, "SIGHUP"):
        wanted[signal.SIGHUP] = _handler
    old = {}
    for sig, fn in wanted.items():
        old[sig] = signal.getsignal(sig)
        if sig == signal.SIGINT and old[sig] is signal.SIG_IGN:
            continue  # started in the background with SIGINT ignored: keep it so
        signal.signal(sig, fn)
    try:
        yield
    finally:
        for sig, fn in old.items():
            signal.signal(sig, fn)
        _pending = False
