"""Every figure of a run at once (:func:`plot_run`), drawn by forked worker processes when
there are several; what ``coopmanip run`` draws (:data:`FIRST_LOOK`) and ``coopmanip plot``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path

from coopmanip.results import RunResult
from coopmanip.viz.plots import plot_estimates, plot_g_hat, plot_twist, plot_whole_run
from coopmanip.viz.style import as_run, figure_stem
from coopmanip.viz.topview import plot_topview

__all__ = ["FIRST_LOOK", "plot_run", "preload"]


#: the figures ``coopmanip run`` draws (PNG only): the ones people look at first
FIRST_LOOK = ("twist", "whole_run", "topview")


def _figure_jobs(
    run: RunResult, out: Path, quick: bool = False
) -> list[tuple[Callable[..., list[Path]], tuple]]:
    paper = ("png",) if quick else ("png", "pdf")
    jobs: list[tuple[Callable[..., list[Path]], tuple]] = [
        (plot_twist, (run, out / "twist", paper)),
        (plot_topview, (run, out / "topview", paper)),
    ]
    if run.control_start is not None or run.phase is not None:
        jobs.append((plot_whole_run, (run, out / "whole_run", paper)))
    if run.has_estimates:
        jobs.append((plot_estimates, (run, out / "estimates", ("png",))))  # diagnostics: PNG
    if run.G_hat is not None:
        jobs.append((plot_g_hat, (run, out / "g_hat", ("png",))))
    if quick:
        jobs = [j for j in jobs if Path(j[1][1]).name in FIRST_LOOK]
    return jobs


def _render(jobs: list[tuple[Callable[..., list[Path]], tuple]]) -> list[Path]:
    paths: list[Path] = []
    for fn, args in jobs:
        paths += fn(*args)
    return paths


def preload() -> None:
    """Import matplotlib and its Agg canvas (about a second of CPU); ``run_scenario`` calls
    this in a thread while the (GIL-free) simulation runs, so the figures start at once."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.mathtext  # noqa: F401


def plot_run(
    run: RunResult | str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    jobs: int | None = None,
    quick: bool = False,
) -> list[Path]:
    """All relevant figures of ``run`` (a :class:`RunResult` or a run directory) into
    ``out_dir``: ``twist``, ``topview``, ``whole_run`` (if ``t_control`` is finite or
    ``phase`` is present), each as ``.png`` and ``.pdf``, and the diagnostics ``estimates``
    (if estimator outputs are present) and ``g_hat`` (if ``G_hat`` is present) as ``.png``.
    Returns the written paths. ``quick=True`` (what ``coopmanip run`` does): only the
    figures of :data:`FIRST_LOOK`, as PNG; ``coopmanip plot DIR`` draws the rest.

    With ``jobs > 1`` (default: 2 where ``fork`` is available and there are 2+ CPUs;
    ``COOPMANIP_PLOT_JOBS=1`` turns it off) the figures are drawn by forked worker
    processes, since matplotlib is single-threaded and the figures are independent.
    """
    run = as_run(run)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    work = _figure_jobs(run, out, quick)
    if jobs is None:
        jobs = int(os.environ.get("COOPMANIP_PLOT_JOBS", "0")) or min(2, os.cpu_count() or 1)
    import multiprocessing as mp

    if jobs < 2 or len(work) < 3 or "fork" not in mp.get_all_start_methods():
        return _render(work)
    preload()  # import matplotlib once, before forking: the workers inherit it

    from concurrent.futures import ProcessPoolExecutor

    # longest-first assignment by measured relative cost, so the workers finish together
    cost = {"twist": 3.0, "estimates": 2.5, "g_hat": 2.2, "whole_run": 1.0, "topview": 0.5}
    parts: list[list] = [[] for _ in range(jobs)]
    load = [0.0] * jobs
    for job in sorted(work, key=lambda j: -cost.get(Path(j[1][1]).name, 1.0)):
        w = load.index(min(load))
        parts[w].append(job)
        load[w] += cost.get(Path(job[1][1]).name, 1.0)
    pool = ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=mp.get_context("fork"),
        initializer=_die_with_parent,
        initargs=(os.getpid(),),
    )
    try:
        results = list(pool.map(_render, parts))
    except BaseException:  # interrupted or failed: stop the workers now, not after them
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.kill()
        try:
            pool.shutdown(wait=True, cancel_futures=True)
        except RuntimeError:  # interrupted after the workers forked, before the pool's
            for proc in procs:  # manager thread started: shutdown cannot join it
                with contextlib.suppress(Exception):
                    proc.join(5.0)
        # a killed worker cannot remove the temporary file of the figure it was saving
        for proc in procs:
            for tmp in out.glob(f".*.{proc.pid}.tmp"):
                with contextlib.suppress(OSError):
                    tmp.unlink()
        raise
    pool.shutdown(wait=True)
    order = {str(p): i for i, p in enumerate(_expected_paths(work))}
    return sorted((p for r in results for p in r), key=lambda p: order.get(str(p), 0))


def _die_with_parent(parent: int) -> None:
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


def _expected_paths(work: list[tuple[Callable[..., list[Path]], tuple]]) -> list[Path]:
    paths = []
    for _fn, args in work:
        formats = args[2] if len(args) > 2 else ("png", "pdf")
        paths += [Path(f"{figure_stem(args[1])}.{f}") for f in formats]
    return paths
