"""The robots' steps of a large team on several threads at once.

Within a control step the robots are independent: robot ``i`` receives its messages and
runs ``robot_step`` from row ``i`` of the team's arrays and the outboxes of a past round
(``sim.control_step``). :class:`coopmanip.sim.engine.EngineRun` can therefore split each
step's robots into contiguous ranges, one per thread, while the sensing, the task, the
logs and the load step stay on the calling thread. The compiled parts release the GIL.
Every robot does the same arithmetic on the same inputs as in the one-thread loop, so a
run's results are bit-identical; only the wall time changes.

The per-step hand-over costs tens of microseconds, so threads pay off only when a step's
robots take far longer than that: :func:`team_threads` turns them on for teams with the
estimator of at least :data:`MIN_ROBOTS` robots. ``COOPMANIP_TEAM_THREADS`` sets the
number of threads (``1`` turns them off; the default ``auto`` is one per CPU this process
may use, less the one of the random draws' thread if the run has one, at most
:data:`MAX_AUTO`, and none below two). Runs inside ``sim.draws.no_thread`` (campaign
workers, whose CPUs run the other trials) use one thread.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from types import TracebackType

from coopmanip.sim.draws import no_thread_open, usable_cpus

__all__ = ["Crew", "MAX_AUTO", "MIN_ROBOTS", "ranges", "team_threads"]

#: the smallest team whose robots' steps go to several threads by default (a robot-step
#: of the estimator costs 150-450 ns, so a step of this team takes about 1 ms)
MIN_ROBOTS = 4096

#: at most this many threads unless ``COOPMANIP_TEAM_THREADS`` says otherwise
MAX_AUTO = 8


def team_threads(n: int, estimator: bool, draw_thread: bool = False) -> int:
    """How many threads share the robots' steps of a run of ``n`` robots (1: the compiled
    loop alone). ``estimator``: whether the robots run the estimator (without it a
    robot-step costs tens of ns and the hand-over outweighs the gain); ``draw_thread``:
    whether the run draws its random numbers on a thread of its own (``sim.draws``), which
    then keeps a CPU (every thread waits for the slowest at each step, so a thread that
    shares its CPU holds them all up).

    Raises ``ValueError`` naming ``COOPMANIP_TEAM_THREADS`` if it is set to neither
    ``auto`` nor a whole number >= 1."""
    raw = os.environ.get("COOPMANIP_TEAM_THREADS", "auto").strip().lower()
    if raw in ("", "auto"):
        if not estimator or n < MIN_ROBOTS or no_thread_open():
            return 1
        wanted = min(usable_cpus() - (1 if draw_thread else 0), MAX_AUTO)
    else:
        try:
            wanted = int(raw)
        except ValueError:
            wanted = 0
        if wanted < 1:
            raise ValueError(
                f"COOPMANIP_TEAM_THREADS={raw!r}: expected 'auto' or a whole number >= 1"
            )
        if no_thread_open():
            return 1
    return max(1, min(wanted, n))


def ranges(n: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous ranges ``(a, b)`` of robots ``0 .. n-1``, sizes differing by at
    most one."""
    q, r = divmod(n, parts)
    out, a = [], 0
    for p in range(parts):
        b = a + q + (1 if p < r else 0)
        out.append((a, b))
        a = b
    return out


class Crew:
    """Threads that each run one call per step, in step with the caller.

    ``calls[p]`` runs on thread ``p`` (named ``coopmanip-team-p``); :meth:`step` hands
    every thread the same argument, runs ``own`` on the calling thread meanwhile and
    returns when all are done (an error raised by a thread is raised there). Use it as a
    context manager: the threads end when the block does."""

    def __init__(self, calls: list[Callable[[object], None]]) -> None:
        self._cv = threading.Condition()
        self._gen = 0  #: steps handed out so far
        self._left = 0  #: threads still running the current step
        self._arg: object = None
        self._stop = False
        self._error: BaseException | None = None
        self._threads = [
            threading.Thread(target=self._serve, args=(c,), name=f"coopmanip-team-{p}", daemon=True)
            for p, c in enumerate(calls)
        ]

    def __enter__(self) -> Crew:
        for t in self._threads:
            t.start()
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        with self._cv:
            while self._left:  # (a step cut short on the calling thread)
                self._cv.wait()
            self._stop = True
            self._cv.notify_all()
        for t in self._threads:
            t.join()

    def _serve(self, call: Callable[[object], None]) -> None:
        seen = 0
        while True:
            with self._cv:
                while self._gen == seen and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                seen, arg = self._gen, self._arg
            error = None
            try:
                call(arg)
            except BaseException as exc:  # noqa: BLE001 - re-raised by step()
                error = exc
            with self._cv:
                if error is not None and self._error is None:
                    self._error = error
                self._left -= 1
                if self._left == 0:
                    self._cv.notify_all()

    def step(self, arg: object, own: Callable[[object], None]) -> None:
        """Run every thread's call on ``arg`` and ``own(arg)`` here; wait for all."""
        with self._cv:
            self._arg = arg
            self._left = len(self._threads)
            self._gen += 1
            self._cv.notify_all()
        own(arg)
        with self._cv:
            while self._left:
                self._cv.wait()
            error, self._error = self._error, None
        if error is not None:
            raise error
