"""Real-time scheduling of a node process (``--rt-priority P``; Linux ``SCHED_FIFO``).

Under the default scheduler a node waits for the cores like any other process: on a
machine busy with other work, a robot woken by its sensor packet may start its step
milliseconds later, and a real-time tick misses its deadline. With ``SCHED_FIFO`` at
priority ``P`` (1-99) a node that becomes runnable preempts every ordinary process at
once and runs until it blocks again; the nodes block between ticks, so the rest of the
machine keeps the cycles they leave, and the kernel's real-time throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, 95 % of each second by default) keeps a share
for it even then.

The policy is set on every thread of the process (the Zenoh runtime's threads receive the
packets); threads started later inherit it from the thread that starts them. It needs
root, ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO`` of at least ``P`` (``ulimit -r``,
``/etc/security/limits.conf``); where it is refused, :func:`check_realtime` says so
before anything starts. Lowering a policy back to the default is always allowed.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

from coopmanip.errors import CoopmanipError

__all__ = [
    "PRIORITY_RANGE",
    "check_realtime",
    "enter_realtime",
    "leave_realtime",
    "policy_name",
    "realtime",
]

#: the priorities ``SCHED_FIFO`` accepts on Linux
PRIORITY_RANGE = (1, 99)


def _threads() -> list[int]:
    """Thread ids of this process (Linux ``/proc``; elsewhere only the calling one, 0)."""
    try:
        return [int(t) for t in os.listdir(f"/proc/{os.getpid()}/task")]
    except OSError:
        return [0]


def _refused(priority: int, option: str, exc: BaseException) -> CoopmanipError:
    if isinstance(exc, AttributeError):
        why = "this platform has no SCHED_FIFO scheduling (Linux only)"
    else:
        why = (
            "the system refused SCHED_FIFO scheduling for this user "
            f"({os.strerror(exc.errno) if isinstance(exc, OSError) and exc.errno else exc}); "
            f"run as root, or allow it: an rtprio limit of at least {priority} (ulimit -r, "
            "/etc/security/limits.conf) or the CAP_SYS_NICE capability"
        )
    return CoopmanipError(f"{option} {priority}: {why}")


def check_realtime(priority: int | None, option: str = "--rt-priority") -> None:
    """Raise :class:`CoopmanipError` (naming ``option``) unless this process may run under
    ``SCHED_FIFO`` at ``priority``; tried on the calling thread and undone at once. None:
    nothing asked, nothing to check."""
    if priority is None:
        return
    lo, hi = PRIORITY_RANGE
    if not lo <= priority <= hi:
        raise CoopmanipError(f"{option} {priority}: must be in {lo}..{hi}")
    try:
        before = os.sched_getscheduler(0)
        param = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        raise _refused(priority, option, exc) from None
    os.sched_setscheduler(0, before, param)


def enter_realtime(priority: int, option: str = "--rt-priority") -> None:
    """Put every thread of this process under ``SCHED_FIFO`` at ``priority``.

    Raises :class:`CoopmanipError` (naming ``option``) if that is refused, with every
    thread back under the default policy; a thread that ends meanwhile is skipped."""
    check_realtime(priority, option)
    param = os.sched_param(priority)
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:  # the thread ended
            continue
        except OSError as exc:
            leave_realtime()
            raise _refused(priority, option, exc) from None


def leave_realtime() -> None:
    """Every thread of this process back to the default policy (``SCHED_OTHER``)."""
    if not hasattr(os, "sched_setscheduler"):
        return
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:  # the thread ended
            continue


def policy_name(tid: int = 0) -> str:
    """``"SCHED_FIFO 10"``, ``"SCHED_OTHER"``, ... of thread ``tid`` (0: the calling one)."""
    if not hasattr(os, "sched_getscheduler"):
        return "unknown"
    pol = os.sched_getscheduler(tid)
    known = ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
    names = {getattr(os, n): n for n in known if hasattr(os, n)}
    name = names.get(pol, str(pol))
    prio = os.sched_getparam(tid).sched_priority
    return f"{name} {prio}" if prio else name


@contextlib.contextmanager
def realtime(priority: int | None, option: str = "--rt-priority") -> Iterator[str]:
    """Every thread under ``SCHED_FIFO`` at ``priority`` for the block (None: unchanged),
    back to the default policy after it; yields :func:`policy_name` inside the block."""
    if priority is None:
        yield policy_name()
        return
    enter_realtime(priority, option)
    try:
        yield policy_name()
    finally:
        leave_realtime()
