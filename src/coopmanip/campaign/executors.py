"""Where trials run: one :class:`Executor` interface, three implementations.

- :class:`SerialExecutor`: in this process, one trial after the other (``--workers 1``);
- :class:`LocalExecutor`: a pool of local worker processes (``--workers N``, the default);
- :class:`DaskExecutor`: a ``dask.distributed`` cluster, either a running scheduler
  (``--scheduler tcp://host:8786``) or a ``LocalCluster`` on 127.0.0.1 (``--scheduler
  local``).

Every executor yields ``(task, outcome)`` pairs as trials finish, in any order; the
outcome is ``fn(task)``'s return value or the exception that prevented it (a worker that
died, a task that could not be sent). Closing an executor cancels what has not run and
stops every process it started.
"""

from __future__ import annotations

import os
import signal
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from coopmanip.errors import CoopmanipError

__all__ = ["DaskExecutor", "Executor", "LocalExecutor", "SerialExecutor", "make_executor"]


class Executor(ABC):
    """Runs ``fn(task)`` for many tasks; see the module docstring."""

    #: how many trials run at once
    workers: int = 1
    #: one line for progress output, e.g. "2 local processes"
    description: str = ""

    @abstractmethod
    def run(
        self, fn: Callable[[Any], Any], tasks: Iterable[Any]
    ) -> Iterator[tuple[Any, Any | BaseException]]:
        """Yield ``(task, fn(task) or the exception that stopped it)`` as tasks finish."""

    def close(self) -> None:  # noqa: B027 - nothing to stop by default
        """Cancel pending work and stop the processes this executor started."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(Executor):
    """In this process, in order. Ctrl-C interrupts the running trial."""

    def __init__(self) -> None:
        self.workers = 1
        self.description = "1 trial at a time in this process"

    def run(self, fn, tasks):
        for task in tasks:
            yield task, fn(task)


def _worker_init(parent: int) -> None:
    """Worker processes: ignore Ctrl-C (the campaign's driver handles it and stops us),
    and exit when the driver is gone (even if it was killed)."""
    from coopmanip.campaign import trial

    trial.IN_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def watch() -> None:
        import time

        while True:
            try:
                os.kill(parent, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:  # pragma: no cover - pid reused by another user
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()
    import coopmanip.runner  # noqa: F401 - import once here, not inside the first trial


class LocalExecutor(Executor):
    """A pool of ``workers`` local processes: forked from a clean server process that has
    imported coopmanip once (``forkserver``; ``spawn`` where that is not available).

    At most ``2 * workers`` trials are queued at a time, so an interrupt cancels quickly.
    A worker that dies (killed, out of memory) breaks the pool: it is restarted and the
    trials it held are run again; a trial that kills its worker twice is reported as
    failed.
    """

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise CoopmanipError(f"--workers must be >= 1, got {workers}")
        self.workers = workers
        self.description = f"{workers} local worker processes"
        self._pool = None

    def _start(self):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        if "forkserver" in mp.get_all_start_methods():
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(["coopmanip.campaign._preload"])
        else:  # pragma: no cover - Windows
            ctx = mp.get_context("spawn")
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(os.getpid(),),
        )
        return self._pool

    def run(self, fn, tasks):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        todo = list(tasks)[::-1]
        deaths: dict[int, int] = {}
        pool = self._start()
        running: dict[Any, tuple[int, Any]] = {}
        ids = iter(range(1 << 62))
        retry: list[tuple[int, Any]] = []
        while todo or running or retry:
            while (todo or retry) and len(running) < 2 * self.workers:
                key, task = retry.pop() if retry else (next(ids), todo.pop())
                running[pool.submit(fn, task)] = (key, task)
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                key, task = running.pop(fut)
                exc = fut.exception()
                if isinstance(exc, BrokenProcessPool):
                    broken = True
                    deaths[key] = deaths.get(key, 0) + 1
                    if deaths[key] >= 2:
                        yield task, RuntimeError("its worker process died twice")
                    else:
                        retry.append((key, task))
                    continue
                yield task, (exc if exc is not None else fut.result())
            if broken:  # every other queued trial is lost with the pool: run them again
                for _fut, (key, task) in running.items():
                    retry.append((key, task))
                running.clear()
                self._stop()
                pool = self._start()
        self._stop()

    def _stop(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:  # a running trial is abandoned, not waited for
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()

    def close(self) -> None:
        self._stop()


class DaskExecutor(Executor):
    """Trials on a ``dask.distributed`` cluster.

    ``address``: a running scheduler (``tcp://host:8786``; start one with ``dask
    scheduler`` and a ``dask worker tcp://host:8786 --nthreads 1`` per machine, each with
    coopmanip installed), or ``"local"``: a ``LocalCluster`` of ``workers`` single-threaded
    processes listening on 127.0.0.1 only (``processes=False``: threads of this process,
    for tests). Run directories, when a campaign keeps them, are written by the workers:
    on several machines the output directory must be on a shared file system.
    """

    def __init__(self, address: str, workers: int | None = None, *, processes: bool = True) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise CoopmanipError(
                "--scheduler needs dask.distributed: pip install 'coopmanip[dask]'"
            ) from None
        self._cluster = None
        if address == "local":
            n = workers or min(2, os.cpu_count() or 1)
            if n < 1:
                raise CoopmanipError(f"--workers must be >= 1, got {n}")
            self._cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=processes, protocol="tcp",
                host="127.0.0.1", dashboard_address=None, silence_logs=40,
            )  # fmt: skip
            self._client = Client(self._cluster)
            self.description = f"Dask LocalCluster, {n} workers on 127.0.0.1"
        else:
            try:
                self._client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise CoopmanipError(
                    f"--scheduler {address}: cannot reach a Dask scheduler ({exc})"
                ) from None
            self.description = f"Dask scheduler {address}"
        info = self._client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info["workers"].values()))
        self._futures: list[Any] = []

    def run(self, fn, tasks):
        from distributed import as_completed

        by_key = {}
        futures = []
        for task in tasks:
            key = f"coopmanip-trial-{getattr(task, 'trial_id', id(task))}-{os.getpid()}"
            fut = self._client.submit(fn, task, key=key, pure=False)
            by_key[fut.key] = task
            futures.append(fut)
        self._futures = futures
        for fut in as_completed(futures):
            task = by_key[fut.key]
            exc = fut.exception()
            yield task, (exc if exc is not None else fut.result())
            fut.release()

    def close(self) -> None:
        futures, self._futures = self._futures, []
        try:
            if futures:
                self._client.cancel(futures)
            self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()
                self._cluster = None


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """The executor the CLI options ask for (default: one local worker per CPU)."""
    if scheduler:
        return DaskExecutor(scheduler, workers)
    n = workers if workers is not None else os.cpu_count() or 1
    if n < 1:
        raise CoopmanipError(f"--workers must be >= 1, got {n}")
    return SerialExecutor() if n == 1 else LocalExecutor(n)
