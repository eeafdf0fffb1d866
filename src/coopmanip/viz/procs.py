"""Processes of the figures: how many draw by default, whether this process may fork
them, and starting, watching and stopping them. Standard library only, so that
``coopmanip run`` can fork its figure process (``viz.server``) before it imports the rest.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

__all__ = [
    "can_fork_workers",
    "default_jobs",
    "flush_std",
    "stop_workers",
    "worker_dies_with_parent",
]


def stop_workers(workers: list[tuple[Any, Any]], out: Path | None, graceful: bool = False) -> None:
    """SIGKILL to each worker; ``graceful``: SIGTERM (to a ``FigureServer``, which
    then stops the workers it forked and removes their temporary files), SIGKILL after 5 s.
    ``out``: the directory whose temporary figure files to remove afterwards."""
    for proc, _recv in workers:
        with contextlib.suppress(Exception):
            proc.terminate() if graceful else proc.kill()
    for proc, _recv in workers:
        with contextlib.suppress(Exception):
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(5.0)
        # a killed worker cannot remove the temporary file of the figure it was saving
        for tmp in out.glob(f".*.{proc.pid}.tmp") if out is not None else ():
            with contextlib.suppress(OSError):
                tmp.unlink()


def default_jobs() -> int:
    """Figure processes by default: ``COOPMANIP_PLOT_JOBS``, else 2 (1 on a single CPU)."""
    return int(os.environ.get("COOPMANIP_PLOT_JOBS", "0")) or min(2, os.cpu_count() or 1)


def can_fork_workers() -> bool:
    """``fork`` is available, and this process may have children (a daemonic process, e.g.
    a Dask worker, may not: it draws its figures itself)."""
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


def flush_std() -> None:
    """Flush stdout and stderr before a fork: text still buffered would be written again by
    the child as it exits."""
    import sys

    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()


def worker_dies_with_parent(parent: int) -> None:
    """Worker initializer: the worker gets SIGKILL when its parent dies (Linux
    ``PR_SET_PDEATHSIG``; elsewhere a thread polls the parent), so no figure worker
    outlives a killed ``coopmanip``. SIGINT is left to the parent, which stops the
    workers itself."""
    import signal
    import threading
    import time

    from coopmanip.signals import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if not die_with_parent(parent):

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()
