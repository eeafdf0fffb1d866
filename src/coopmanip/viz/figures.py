"""Every figure of a run at once (:func:`plot_run`), drawn by forked worker processes when
there are several; what ``coopmanip run`` draws (:data:`FIRST_LOOK`) and ``coopmanip plot``.
The process that ``coopmanip run`` forks first of all, to import matplotlib while the run
is simulated and draw those figures afterwards, is :class:`coopmanip.viz.server.FigureServer`.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from coopmanip.results import RunResult
from coopmanip.viz.plots import plot_estimates, plot_g_hat, plot_twist, plot_whole_run
from coopmanip.viz.procs import (
    can_fork_workers,
    default_jobs,
    flush_std,
    stop_workers,
    worker_dies_with_parent,
)
from coopmanip.viz.style import as_run, figure_stem
from coopmanip.viz.topview import plot_topview

__all__ = [
    "FIRST_LOOK",
    "PendingFigures",
    "figure_jobs",
    "own_font_files",
    "plot_run",
    "preload",
    "start_figures",
    "start_plot_run",
]


#: the figures ``coopmanip run`` draws (PNG only): the ones people look at first
FIRST_LOOK = ("twist", "whole_run", "topview")


def figure_jobs(
    run: RunResult, out: Path, quick: bool = False
) -> list[tuple[Callable[..., list[Path]], tuple]]:
    """The figures of :func:`plot_run` for ``run`` into ``out`` as ``(plot function, its
    arguments)`` pairs (``quick``: those of :data:`FIRST_LOOK`, PNG only)."""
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


#: held while :func:`preload` imports: two threads importing matplotlib's circularly
#: dependent modules at once can each be handed the other's half-made modules
_PRELOAD_LOCK = threading.Lock()


def preload() -> None:
    """Import matplotlib and its Agg canvas (about a second of CPU); ``run_scenario`` calls
    this in a thread while the (GIL-free) simulation runs, so the figures start at once.
    A second caller meanwhile waits for the first one's import."""
    with _PRELOAD_LOCK:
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
    ``COOPMANIP_PLOT_JOBS=1`` turns it off) the figures are drawn by ``jobs`` forked
    worker processes (matplotlib is single-threaded and the figures are independent);
    see :func:`start_plot_run`.
    """
    return start_plot_run(run, out_dir, jobs=jobs, quick=quick).finish()


def start_plot_run(
    run: RunResult | str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    jobs: int | None = None,
    quick: bool = False,
) -> PendingFigures:
    """Start :func:`plot_run`: fork the worker processes, which start drawing at once, and
    return a :class:`PendingFigures` whose ``finish()`` waits for them. Between the two
    calls this process is free for other work (``coopmanip run`` saves the run
    meanwhile). With one job, ``finish()`` draws every figure in this process.

    This process draws nothing while workers draw: it waits, so that an interrupt
    (Ctrl-C, SIGTERM) stops it at once and it stops the workers. Drawing here (one job),
    an interrupt waits until the figure being saved is written
    (:func:`coopmanip.viz.style.save_figure`)."""
    run = as_run(run)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return start_figures(figure_jobs(run, out, quick), out, jobs)


def start_figures(work: list, out: Path, jobs: int | None, here: bool = False) -> PendingFigures:
    """:func:`start_plot_run` of the figure jobs ``work`` (of :func:`figure_jobs`).
    ``here``: the longest part is drawn by this process (in ``finish()``), the others by
    forked workers: what a :class:`~coopmanip.viz.server.FigureServer`, a process of its
    own, does."""
    if jobs is None:
        jobs = default_jobs()
    import multiprocessing as mp

    if jobs < 2 or not work or not can_fork_workers():
        return PendingFigures(out, work, [])
    preload()  # import matplotlib once, before forking: the workers inherit it
    flush_std()
    parts = _split(work, jobs)
    mine = parts.pop(0) if here else []
    ctx = mp.get_context("fork")
    workers: list[tuple[Any, Any]] = []
    try:
        for part in parts:
            if not part:
                continue
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_worker, args=(part, send, os.getpid()), daemon=True)
            proc.start()
            send.close()  # (the worker's end: EOF here if it dies without a word)
            workers.append((proc, recv))
            _wait_ready(recv)  # (no font is read here until it has its own font files)
    except BaseException:
        stop_workers(workers, out)
        raise
    return PendingFigures(out, work, workers, mine=mine)


#: relative drawing time of each figure (measured), for splitting them between processes
FIGURE_COST = {"twist": 3.0, "estimates": 2.5, "g_hat": 2.2, "whole_run": 1.0, "topview": 0.5}


def _split(work: list, jobs: int) -> list[list]:
    """Longest first to the least loaded of ``jobs`` parts, so that the workers finish
    together."""
    parts: list[list] = [[] for _ in range(jobs)]
    load = [0.0] * jobs
    for job in sorted(work, key=lambda j: -FIGURE_COST.get(Path(j[1][1]).name, 1.0)):
        w = load.index(min(load))
        parts[w].append(job)
        load[w] += FIGURE_COST.get(Path(job[1][1]).name, 1.0)
    return parts


class PendingFigures:
    """Figures being drawn by forked workers (and by this process, for those of
    ``mine``), or to be drawn here when there are none (:func:`start_plot_run`)."""

    def __init__(
        self,
        out: Path,
        work: list,
        workers: list[tuple[Any, Any]],
        graceful: bool = False,
        mine: list | None = None,
    ):
        self.out, self.work, self.workers, self.graceful = out, work, workers, graceful
        self.mine = mine or []  #: the jobs this process draws beside the workers

    def finish(self) -> list[Path]:
        """Wait for the workers (with one job: draw every figure here); return every
        written path (in the order of :func:`plot_run`). A worker that failed raises
        ``RuntimeError`` with its error; an interrupt or error here stops the workers and
        re-raises."""
        try:
            paths = _render(self.mine) if self.workers else _render(self.work)
            for proc, recv in self.workers:
                try:
                    ok, msg = recv.recv()
                except EOFError:
                    proc.join()
                    ok, msg = False, f"the figure worker died (exit code {proc.exitcode})"
                proc.join()
                if not ok:
                    raise RuntimeError(f"drawing the figures failed: {msg}")
                paths += [Path(p) for p in msg]
        except BaseException:
            self.cancel()
            raise
        self.workers = []
        order = {str(p): i for i, p in enumerate(_expected_paths(self.work))}
        return sorted(paths, key=lambda p: order.get(str(p), len(order)))

    def cancel(self) -> None:
        """Stop the workers now and remove the temporary file of any figure they were
        saving."""
        stop_workers(self.workers, self.out, self.graceful)
        self.workers = []


def _worker(part: list, send: Any, parent: int) -> None:
    """A figure worker: open its own font files and say so (``None``), draw ``part``, then
    send ``(True, written paths)`` or ``(False, the error's text)``."""
    worker_dies_with_parent(parent)
    own_font_files()
    send.send(None)
    try:
        send.send((True, [str(p) for p in _render(part)]))
    except Exception as exc:  # noqa: BLE001 - the parent reports it
        send.send((False, f"{type(exc).__name__}: {exc}"))


def _wait_ready(recv: Any) -> None:
    """Wait for a worker's first word (it has its own font files); a worker that died
    before it is reported by ``finish()``."""
    with contextlib.suppress(EOFError, OSError):
        recv.recv()


#: what font files are called (the descriptors :func:`own_font_files` replaces)
_FONT_SUFFIXES = (".ttf", ".otf", ".ttc", ".pfb", ".pfa", ".afm")


def own_font_files() -> int:
    """Give this forked process open file descriptions of its own for the font files it
    inherited open; return how many were replaced.

    matplotlib reads a glyph from its font file by a seek and a read on a descriptor it
    opened once. A forked child shares that descriptor's file offset with its parent (and
    its siblings): two processes drawing at once then read each other's glyph data
    (``FT_Load_Glyph ... invalid outline``, or wrong glyphs). Each such descriptor is
    replaced (``dup2``) by a new one on the same file at the same offset; whoever forked
    this process must not read a font until it has done so (:func:`start_figures` waits for the
    worker's first word). Linux (``/proc/self/fd``) only; elsewhere nothing is done."""
    fd_dir = "/proc/self/fd"
    if not os.path.isdir(fd_dir):
        return 0
    replaced = 0
    for name in os.listdir(fd_dir):
        with contextlib.suppress(OSError, ValueError):
            fd = int(name)
            path = os.readlink(f"{fd_dir}/{name}")
            if not path.lower().endswith(_FONT_SUFFIXES):
                continue
            new = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
            try:
                os.lseek(new, os.lseek(fd, 0, os.SEEK_CUR), os.SEEK_SET)
                os.dup2(new, fd, inheritable=False)
                replaced += 1
            finally:
                os.close(new)
    return replaced


def _expected_paths(work: list[tuple[Callable[..., list[Path]], tuple]]) -> list[Path]:
    paths = []
    for _fn, args in work:
        formats = args[2] if len(args) > 2 else ("png", "pdf")
        paths += [Path(f"{figure_stem(args[1])}.{f}") for f in formats]
    return paths
