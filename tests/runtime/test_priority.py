"""Real-time scheduling of a node process (``runtime.priority``), in a child process so
that the test worker's own scheduling is never changed."""

from __future__ import annotations

import errno
import os
import subprocess
import sys

import pytest

from coopmanip.errors import CoopmanipError
from coopmanip.runtime import priority

_CHILD = """
import os, threading
from coopmanip.runtime import priority

def policies():
    return sorted({(os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
                   for t in os.listdir(f"/proc/{os.getpid()}/task")})

stop = threading.Event()
early = threading.Thread(target=stop.wait)  # started before: must be switched too
early.start()
priority.enter_realtime(3)
inside = policies()
late_policy = []
late = threading.Thread(target=lambda: late_policy.append(priority.policy_name()))
late.start(); late.join()
name = priority.policy_name()
priority.leave_realtime()
after = policies()
stop.set(); early.join()
print(inside, late_policy[0], name, after, sep="|")
"""


def _allowed() -> bool:
    try:
        priority.check_realtime(1)
    except CoopmanipError:
        return False
    return True


@pytest.mark.skipif(not _allowed(), reason="this user may not use SCHED_FIFO")
def test_every_thread_enters_sched_fifo_and_leaves_it():
    r = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    inside, late, name, after = r.stdout.strip().split("|")
    assert inside == str([(os.SCHED_FIFO, 3)])  # every thread, the early one included
    assert late == "SCHED_FIFO 3"  # a thread started later inherits it
    assert name == "SCHED_FIFO 3"
    assert after == str([(os.SCHED_OTHER, 0)])


def test_a_refusal_names_the_option_and_what_to_do(monkeypatch):
    def refuse(*_a):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(CoopmanipError) as exc:
        priority.check_realtime(7, "--rt-priority")
    msg = str(exc.value)
    assert msg.startswith("--rt-priority 7: the system refused SCHED_FIFO")
    assert "Operation not permitted" in msg and "ulimit -r" in msg and "CAP_SYS_NICE" in msg
    with pytest.raises(CoopmanipError, match=r"--rt-priority 0: must be in 1\.\.99"):
        priority.check_realtime(0)


def test_a_platform_without_sched_fifo_is_named(monkeypatch):
    monkeypatch.delattr(os, "sched_setscheduler")
    with pytest.raises(CoopmanipError, match="no SCHED_FIFO scheduling"):
        priority.check_realtime(5)
    priority.leave_realtime()  # lowering is a no-op there, not an error


def test_a_refusal_part_way_leaves_every_thread_at_the_default(monkeypatch):
    calls: list[tuple[int, int]] = []

    def fake(tid, policy, _param):  # the probe (tid 0) passes, a thread of its own fails
        calls.append((tid, policy))
        if tid != 0 and policy == os.SCHED_FIFO:
            raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", fake)
    monkeypatch.setattr(os, "sched_getscheduler", lambda _tid: os.SCHED_OTHER)
    monkeypatch.setattr(os, "sched_getparam", lambda _tid: os.sched_param(0))
    with pytest.raises(CoopmanipError, match="--rt-priority 5: the system refused"):
        priority.enter_realtime(5)
    tids = {t for t, _p in calls if t != 0}
    assert tids and all((t, os.SCHED_OTHER) in calls for t in tids)
