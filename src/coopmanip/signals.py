"""Termination signals as interrupts: SIGTERM (sent by ``timeout``, SLURM, systemd) and
SIGHUP behave like Ctrl-C, so a long run saves what it computed before it exits.

:func:`interrupts_from_signals` installs handlers that raise :class:`Terminated` (a
:class:`KeyboardInterrupt`) in the main thread; :func:`last_signal_name` tells which
signal arrived last, so the caller can choose the exit status (130 for SIGINT, 143 for
SIGTERM).

An interrupt raised while Python runs a finalizer or a C callback (numba compiles through
such callbacks) cannot propagate and would be lost; while the handlers are active such a
lost interrupt is delivered again instead of printing a traceback, and :func:`pending`
stays true so long loops stop at their next check. An interrupt that arrives while a module
is being imported is held until the import has finished (at most ``_IMPORT_HOLD_MAX`` s,
and a second one is raised at once, so a hung import stays interruptible): raised inside
it, it would leave the module half initialised, and a compiled module that imports another
(numba's do) prints the interrupt as a traceback before turning it into an ``ImportError``.
:func:`deferred` holds the signals back over a section that must not be cut in half
(moving a run directory into place).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

__all__ = [
    "die_with_parent",
    "Terminated",
    "deferred",
    "interrupts_from_signals",
    "last_signal",
    "last_signal_name",
    "pending",
]

_last: int | None = None
#: a signal arrived while the handlers were active (cleared when they are removed)
_pending = False
#: how often a lost interrupt is delivered again before only :func:`pending` is left
_REDELIVER_MAX = 100
_redelivered = 0


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when SIGTERM (or SIGHUP) arrives."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


#: how often the main thread is looked at while an interrupt waits for an import, in s
_IMPORT_POLL = 0.02
#: the longest an interrupt waits for an import to finish, in s (an import that hangs
#: stays interruptible); a second interrupt during the wait is raised at once
_IMPORT_HOLD_MAX = 3.0
#: set while an interrupt is held for an import
_holding = threading.Event()


def _importing(frame) -> bool:
    """Whether ``frame`` (a thread's innermost Python frame) runs inside an import."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib._bootstrap"):
            return True
        frame = frame.f_back
    return False


def _after_import(signum: int, session: int) -> None:
    """Deliver ``signum`` again once the main thread has left every import, or after
    ``_IMPORT_HOLD_MAX`` s inside one (while the handlers of ``session`` are active)."""
    main = threading.main_thread().ident or 0
    end = time.monotonic() + _IMPORT_HOLD_MAX
    while _current(session):
        time.sleep(_IMPORT_POLL)
        done = not _importing(sys._current_frames().get(main))
        if done or time.monotonic() >= end:
            if done:
                _holding.clear()  # (else the signal finds one held: it is raised at once)
            _deliver(signum, session)
            return


def _held_for_import(signum: int, frame) -> bool:
    """If ``frame`` is inside an import and no interrupt is held already, have ``signum``
    delivered again after it and return True (the handler then returns without
    raising)."""
    if _holding.is_set() or not _importing(frame):
        return False
    _holding.set()
    try:
        args = (signum, _session[0])
        threading.Thread(target=_after_import, args=args, daemon=True).start()
    except RuntimeError:  # no thread to be had (the interpreter is shutting down): raise now
        return False
    return True


def _handler(signum: int, frame) -> None:
    global _last, _pending
    _last = signum
    _pending = True
    if _held_for_import(signum, frame):
        return
    raise Terminated(signum)


def _sigint(signum: int, frame) -> None:
    global _last, _pending
    _last = signum
    _pending = True
    if _held_for_import(signum, frame):
        return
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


#: set while :func:`interrupts_from_signals` is active (a late re-delivery checks it)
_active = threading.Event()
#: counts the entries to and exits from :func:`interrupts_from_signals`: a thread that
#: delivers a signal again does so only within the session it was started in, never into
#: a later one
_session = [0]


def _current(session: int) -> bool:
    return _active.is_set() and _session[0] == session


def _deliver(signum: int, session: int) -> None:
    """Send ``signum`` to this process again, if ``session`` is still the active one."""
    if _current(session):
        os.kill(os.getpid(), signum)


def _redeliver(signum: int, hook_left: threading.Event, session: int) -> None:
    # after the hook has returned (an interrupt raised inside it would be lost again), and a
    # moment later, so that the main thread is back in the code it interrupts
    hook_left.wait(1.0)
    time.sleep(0.01)
    _deliver(signum, session)


def _unraisable(hook):
    """A ``sys.unraisablehook`` that delivers an interrupt lost in a finalizer or a C
    callback again (at the next point the main thread can raise it), and passes anything
    else to ``hook``, except, once a signal has arrived, an error of a ``__del__``: an
    interrupt that cut a cleanup in half (e.g. llvmlite closing a handle while numba
    compiles) leaves an object whose finalizer then fails when it is collected, which is
    not a fault of the run."""

    def handle(unraisable) -> None:
        global _redelivered
        exc = unraisable.exc_value
        if isinstance(exc, KeyboardInterrupt) and _last is not None:
            if _redelivered < _REDELIVER_MAX:
                _redelivered += 1
                # from another thread, a moment later: raised here, it would be lost again
                left = threading.Event()
                try:
                    args = (_last, left, _session[0])
                    threading.Thread(target=_redeliver, args=args, daemon=True).start()
                except KeyboardInterrupt:
                    pass  # another interrupt while the thread started: the thread delivers
                finally:
                    left.set()
            return
        if _last is not None and getattr(unraisable.object, "__name__", None) == "__del__":
            return
        hook(unraisable)

    return handle


#: the signals :func:`deferred` holds back (as ints, for the C functions below)
_INTERRUPT_SIGNALS = tuple(
    int(getattr(signal, name)) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)


# The C functions behind ``signal`` (same arguments): its wrappers look every handler up
# in an enum, which for a function raises and catches a ValueError (measured: 19 us a
# call of signal.signal against 3 us).
try:
    import _signal as _csignal  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - not CPython
    _csignal = signal  # type: ignore[assignment]


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM/SIGHUP back for the duration of the block: one that arrives is
    recorded and delivered when the block ends (main thread only; elsewhere a no-op).

    The Python-level handlers are swapped, not the thread's signal mask, so a signal that
    the kernel hands to another thread is held back too. Cheap enough (about 30 us) for a
    block that a long loop enters once per chunk. Should an interrupt cut the restore of
    the handlers short, a signal that still finds the holding handler puts the previous
    one back and is delivered to it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    over = False
    old: dict[int, Any] = {}

    def hold(signum: int, _frame) -> None:
        if over:
            _csignal.signal(signum, old[signum])
            signal.raise_signal(signum)
            return
        held.append(signum)

    try:  # (an interrupt that lands while the handlers are swapped: the finally restores)
        for sig in _INTERRUPT_SIGNALS:
            fn = _csignal.getsignal(sig)
            if fn == signal.SIG_IGN or fn is None:  # ignored, or not installed from Python
                continue
            old[sig] = fn
            _csignal.signal(sig, hold)
        yield
    finally:
        over = True
        for sig, fn in old.items():
            _csignal.signal(sig, fn)
        if held:
            signal.raise_signal(held[0])


@contextlib.contextmanager
def interrupts_from_signals() -> Iterator[None]:
    """While active (main thread only; elsewhere a no-op), SIGTERM and SIGHUP raise
    :class:`Terminated` and SIGINT raises :class:`KeyboardInterrupt`, each recorded for
    :func:`last_signal`. The previous handlers are restored on exit."""
    global _last, _pending, _redelivered
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _last = None
    _pending = False
    _redelivered = 0
    wanted = {signal.SIGINT: _sigint, signal.SIGTERM: _handler}
    if hasattr(signal, "SIGHUP"):
        wanted[signal.SIGHUP] = _handler
    old: dict[signal.Signals, Any] = {}
    _holding.clear()
    _session[0] += 1
    _active.set()  # before the handlers: one that holds a signal for an import checks it
    for sig, fn in wanted.items():
        old[sig] = signal.getsignal(sig)
        if sig == signal.SIGINT and old[sig] is signal.SIG_IGN:
            continue  # started in the background with SIGINT ignored: keep it so
        signal.signal(sig, fn)
    old_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(old_hook)
    try:
        yield
    finally:
        _active.clear()
        _session[0] += 1
        sys.unraisablehook = old_hook
        for sig, fn in old.items():
            signal.signal(sig, fn)
        _pending = False


def die_with_parent(parent: int) -> bool:
    """In a child process of ``parent``: have the kernel SIGKILL it when its parent dies
    (Linux ``PR_SET_PDEATHSIG``), and leave at once if the parent died before that was
    armed. Returns whether it is armed (False where the platform has no such signal)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError, TypeError):
        armed = False
    if os.getppid() != parent:
        os._exit(1)
    return armed
