"""How ``coopmanip launch`` starts a node: one OS process per node, forked or executed.

On Linux the launcher imports the node code and loads its compiled kernels once, then
(unless it has opened a Zenoh session itself: :func:`fork_is_safe`) forks each node from
itself (``os.fork``), which calls the same entry point as
``coopmanip world ...`` / ``coopmanip robot ...`` with the same arguments. A forked node
starts in milliseconds instead of importing numba, the package and Zenoh and loading the
kernels again (about 1.5 s of CPU per node on a 2-core machine). Nothing of the launcher's
is shared with it but memory pages copied on write: it opens its own Zenoh session, and
it knows what the command line tells it, as an executed node does. Elsewhere (no
``os.fork``, or macOS, where forking a process that has loaded system frameworks is
unsafe) each node is executed afresh as ``python -m coopmanip.cli ...``.

Either way the node is in its own process group and, on Linux, dies with the launcher
(``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import functools
import io
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import IO

from coopmanip.signals import die_with_parent

__all__ = [
    "CAN_FORK", "Forked", "Node", "fork_is_safe", "preload", "start_node",
]  # fmt: skip

#: whether this platform can fork nodes from the launcher (Linux); elsewhere they are
#: executed afresh
CAN_FORK = sys.platform.startswith("linux") and hasattr(os, "fork")

#: the names of the Zenoh runtime's threads (``app-0``, ``net-0``, ``acc-0``, ...)
_ZENOH_THREAD = re.compile(r"(app|acc|tx|rx|net)-\d+")


def _thread_names() -> list[str]:
    """The names of this process's threads (Linux ``/proc``; empty where unreadable)."""
    names = []
    try:
        for task in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{task}/comm") as f:
                names.append(f.read().strip())
    except OSError:
        pass
    return names


def fork_is_safe() -> bool:
    """Whether nodes can be forked from this process: on Linux, and only as long as it has
    not opened a Zenoh session. A session's runtime lives in threads of its own, which a
    fork does not copy, and a forked node's session then waits for them forever
    (measured: a launch after a session was opened and closed hung until killed). A
    session opened through :class:`~coopmanip.runtime.transport.Transport` is recorded;
    one opened through ``zenoh`` directly is recognised by its runtime's thread names."""
    if not CAN_FORK:
        return False
    transport = sys.modules.get("coopmanip.runtime.transport")
    if transport is not None and getattr(transport, "SESSION_OPENED", False):
        return False
    return not any(_ZENOH_THREAD.fullmatch(name) for name in _thread_names())


def _own_group_dying_with(parent: int) -> None:  # pragma: no cover - runs in the child
    """A node's first step: a process group of its own, and SIGKILL when the launcher
    ``parent`` dies (``signals.die_with_parent``; imported with this module, since an
    import between fork and exec could wait on a lock another thread held)."""
    die_with_parent(parent)
    os.setpgid(0, 0)


class Forked:
    """A forked node, with the part of :class:`subprocess.Popen`'s interface the launcher
    uses (``pid``, ``stdout``, ``returncode``, ``poll``, ``wait``, ``send_signal``,
    ``terminate``, ``kill``). ``returncode`` follows Popen's convention: the exit status,
    or ``-N`` when signal ``N`` ended it."""

    def __init__(self, pid: int, stdout: IO[str] | None) -> None:
        self.pid = pid
        self.stdout = stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        """The exit status if the process has ended (it is then reaped), else None."""
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: its status is lost
                self.returncode = -1
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the process to end, at most ``timeout`` s (``TimeoutExpired`` then)."""
        end = None if timeout is None else time.monotonic() + timeout
        delay = 0.0005
        while self.poll() is None:
            if end is not None and time.monotonic() >= end:
                raise subprocess.TimeoutExpired(f"node {self.pid}", timeout or 0.0)
            time.sleep(delay)
            delay = min(2 * delay, 0.02)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, signum: int) -> None:
        """Send ``signum`` unless the process has already ended (and been reaped)."""
        if self.poll() is None:
            os.kill(self.pid, signum)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


Node = Forked | subprocess.Popen


def preload(spec) -> None:
    """Import the nodes' code and load (or compile) their kernels in this process, so that
    the nodes forked from it have them (``spec``: the run's
    :class:`~coopmanip.sim.spec.SimSpec`)."""
    import coopmanip.cli  # noqa: F401 - the entry point the forked nodes call
    import coopmanip.runtime.robot_node  # noqa: F401
    import coopmanip.runtime.world_node  # noqa: F401
    from coopmanip.runtime.common import warm_kernels

    warm_kernels(spec)


def start_node(argv: Sequence[str], *, stdout: bool, fork: bool = CAN_FORK) -> Node:
    """Start ``coopmanip ARGV...`` as a process of its own; its standard output is a pipe
    the caller reads (``stdout``) or discarded; its standard error is this process's."""
    if not fork:
        return subprocess.Popen(
            [sys.executable, "-m", "coopmanip.cli", *argv],
            stdout=subprocess.PIPE if stdout else subprocess.DEVNULL,
            text=True, bufsize=1, preexec_fn=functools.partial(_own_group_dying_with, os.getpid()),
        )  # fmt: skip
    r, w = os.pipe() if stdout else (-1, -1)
    for s in (sys.stdout, sys.stderr):  # nothing buffered here is written twice
        s.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child (coverage does not follow a fork)
        _node_main(list(argv), r, w, parent)
    if stdout:
        os.close(w)
    return Forked(pid, os.fdopen(r, "r", buffering=1) if stdout else None)


def _node_main(argv: list[str], r: int, w: int, parent: int) -> None:  # pragma: no cover
    """The forked child: the signal handling of a fresh process, standard output to the
    pipe (``w``) or to ``/dev/null``, then ``coopmanip.cli.main(argv)``; it leaves with
    ``os._exit``, running none of the launcher's exit handlers."""
    code = 70
    try:
        _own_group_dying_with(parent)
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.unraisablehook = sys.__unraisablehook__
        if w >= 0:
            os.close(r)
            os.dup2(w, 1)
            os.close(w)
        else:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.close(null)
        sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), line_buffering=True)
        sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), line_buffering=True)
        from coopmanip.cli import main

        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)
