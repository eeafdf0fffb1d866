"""The next block of a run's random draws, made by a thread while the compiled loop runs
the current one.

:class:`coopmanip.sim.engine.EngineRun` makes its random draws (sensor noise, packet-loss
uniforms) in blocks of steps, in order, from two streams of the run's seed. A block costs
about as much to draw as the loop of the partial law spends on it. paper-n10 is an
example: the draws are 28 ns of its 64 ns per robot-step. The loop releases the GIL, so
where a CPU is spare a thread draws block ``b + 1`` while the loop runs block ``b``. Every
draw, and the order of the draws, is the same as without the thread, and so is every
result; only the wall time changes.

The thread is used when this process may run on 2 or more CPUs, unless
``COOPMANIP_DRAW_THREAD=0`` is set or the run is inside :func:`no_thread`. Campaign workers
run their trials inside :func:`no_thread`, because their CPUs are busy with the other
trials.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np

__all__ = ["Prefetch", "no_thread", "no_thread_open", "thread_wanted", "usable_cpus"]

#: how many :func:`no_thread` blocks are open (in any thread of this process)
_OFF = 0
_OFF_LOCK = threading.Lock()


@contextlib.contextmanager
def no_thread() -> Iterator[None]:
    """Runs started inside this block draw on their own thread (:func:`thread_wanted` is
    False)."""
    global _OFF
    with _OFF_LOCK:
        _OFF += 1
    try:
        yield
    finally:
        with _OFF_LOCK:
            _OFF -= 1


def no_thread_open() -> bool:
    """Whether a :func:`no_thread` block is open (in any thread of this process)."""
    return _OFF > 0


def usable_cpus() -> int:
    """How many CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def thread_wanted() -> bool:
    """Whether a new run should draw its next block on a thread: 2+ CPUs available to this
    process, not inside :func:`no_thread`, and ``COOPMANIP_DRAW_THREAD`` not ``0``."""
    if no_thread_open() or os.environ.get("COOPMANIP_DRAW_THREAD", "1").strip() == "0":
        return False
    return usable_cpus() >= 2


class Prefetch:
    """One block of draws at a time, made by a thread into buffers of its own.

    ``fill(noise, loss)`` makes the draws of one block into the two buffers (it is the
    run's own fill, called here on another thread). :meth:`start` hands a block to the
    thread, :meth:`take` waits for it and returns the buffers, and :meth:`close` waits for
    it and ends the thread (the block stays to be taken: a run that goes on after
    ``close`` still gets its blocks in order, from a new thread). The thread waits up to
    :attr:`IDLE_S` for the next block (a hand-over costs about 16 us here, a new thread
    about 100 us). Only one block is in flight at a time, and the run draws nothing itself
    while one is, so the streams are drawn in the same order as without the thread."""

    def __init__(self, fill: Callable[[np.ndarray, np.ndarray], None]) -> None:
        self._fill = fill
        self._cv = threading.Condition()
        self._job: tuple[np.ndarray, np.ndarray] | None = None  #: being drawn
        self._stop = False
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._buffers: tuple[np.ndarray, np.ndarray] | None = None  #: not yet taken

    @property
    def pending(self) -> bool:
        """A block was started and not yet taken."""
        return self._buffers is not None

    #: seconds the thread waits for the next block before it ends (a new one is started
    #: for a later block): a run dropped without :meth:`close` is not kept alive by it
    IDLE_S = 0.5

    def start(self, noise: np.ndarray, loss: np.ndarray) -> None:
        """Hand the next block to the thread (started if there is none): its draws go into
        ``noise`` and ``loss``."""
        if self._buffers is not None:
            raise RuntimeError("a block of draws is already being made")
        self._buffers = (noise, loss)
        with self._cv:
            self._error = None
            self._job = (noise, loss)
            self._stop = False
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._serve, name="coopmanip-draws", daemon=True
                )
                self._thread.start()
            self._cv.notify_all()

    def _serve(self) -> None:
        """The thread: draw each block handed to it, until :meth:`close` or
        :attr:`IDLE_S` without a block."""
        me = threading.current_thread()
        while True:
            with self._cv:
                deadline = time.monotonic() + self.IDLE_S
                while self._job is None and not self._stop:
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        break
                    self._cv.wait(left)
                job = self._job
                if job is None:  # closed, or idle too long
                    if self._thread is me:
                        self._thread = None
                    self._cv.notify_all()
                    return
            error = None
            try:
                self._fill(*job)
            except BaseException as exc:  # noqa: BLE001 - re-raised by take()
                error = exc
            with self._cv:
                self._error = error
                self._job = None
                self._cv.notify_all()

    def _wait(self) -> None:
        with self._cv:
            while self._job is not None:
                self._cv.wait()

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        """Wait for the block handed over by :meth:`start`; return its ``(noise, loss)``
        buffers. An error of the drawing thread is raised here."""
        if self._buffers is None:
            raise RuntimeError("no block of draws was started")
        self._wait()
        buffers, self._buffers = self._buffers, None
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        return buffers

    def close(self) -> None:
        """Wait for a block in flight (a run that stopped before it needed it) and end the
        thread: none is left. The block stays to be taken."""
        self._wait()
        with self._cv:
            thread = self._thread
            self._stop = True
            self._cv.notify_all()
        if thread is not None:
            thread.join()
