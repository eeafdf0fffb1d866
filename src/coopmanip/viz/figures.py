"""Every figure of a run at once (:func:`plot_run`), drawn by forked worker processes when
there are several; what ``coopmanip run`` draws (:data:`FIRST_LOOK`) and ``coopmanip plot``;
the process that ``coopmanip run`` forks before it simulates, to import matplotlib meanwhile
and draw those figures afterwards (:class:`FigureServer`).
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
from coopmanip.viz.style import as_run, figure_stem
from coopmanip.viz.topview import plot_topview

__all__ = [
    "FIRST_LOOK",
    "FigureServer",
    "PendingFigures",
    "own_font_files",
    "plot_run",
    "preload",
    "start_plot_run",
]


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
    return _start(_figure_jobs(run, out, quick), out, jobs)


def _start(work: list, out: Path, jobs: int | None, here: bool = False) -> PendingFigures:
    """:func:`start_plot_run` of the figure jobs ``work`` (of :func:`_figure_jobs`).
    ``here``: the longest part is drawn by this process (in ``finish()``), the others by
    forked workers: what a :class:`FigureServer`, a process of its own, does."""
    if jobs is None:
        jobs = _default_jobs()
    import multiprocessing as mp

    if jobs < 2 or not work or not _can_fork_workers():
        return PendingFigures(out, work, [])
    preload()  # import matplotlib once, before forking: the workers inherit it
    _flush_std()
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
        _stop(workers, out)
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
        _stop(self.workers, self.out, self.graceful)
        self.workers = []


def _worker(part: list, send: Any, parent: int) -> None:
    """A figure worker: open its own font files and say so (``None``), draw ``part``, then
    send ``(True, written paths)`` or ``(False, the error's text)``."""
    _die_with_parent(parent)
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
    this process must not read a font until it has done so (:func:`_start` waits for the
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


def _stop(workers: list[tuple[Any, Any]], out: Path | None, graceful: bool = False) -> None:
    """SIGKILL to each worker; ``graceful``: SIGTERM (to a :class:`FigureServer`, which
    then stops the workers it forked and removes their temporary files), SIGKILL after 5 s."""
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


def _default_jobs() -> int:
    """Figure processes by default: ``COOPMANIP_PLOT_JOBS``, else 2 (1 on a single CPU)."""
    return int(os.environ.get("COOPMANIP_PLOT_JOBS", "0")) or min(2, os.cpu_count() or 1)


def _can_fork_workers() -> bool:
    """``fork`` is available, and this process may have children (a daemonic process, e.g.
    a Dask worker, may not: it draws its figures itself)."""
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


def _flush_std() -> None:
    """Flush stdout and stderr before a fork: text still buffered would be written again by
    the child as it exits."""
    import sys

    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()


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


class FigureServer:
    """A process forked before a run is simulated: it imports matplotlib meanwhile, on the
    other CPU (a thread importing it would compete with the run for the GIL), and draws the
    run's first-look figures when :meth:`draw` hands it the run.

    :meth:`draw` sends the figure jobs over a pipe, the run without the fields of
    :data:`NOT_FIRST_LOOK` and its arrays as out-of-band buffers (paper-n10: 5 MB in about
    20 ms), and returns the :class:`PendingFigures` whose ``finish()`` waits for the
    server (which draws the longest figure itself and the others in a worker it forks,
    as :func:`start_plot_run` splits them) and ``cancel()`` stops it. :meth:`close` ends
    a server that will draw nothing. The server dies with its parent
    (``PR_SET_PDEATHSIG``) and ignores SIGINT; SIGTERM makes it stop its worker, remove
    its temporary files and exit."""

    def __init__(self) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        job_recv, self._jobs = ctx.Pipe(duplex=False)
        self._results, result_send = ctx.Pipe(duplex=False)
        _flush_std()
        # (not a daemon: daemonic processes may not fork the workers)
        self.proc = ctx.Process(target=_serve, args=(job_recv, result_send, os.getpid()))
        self.proc.start()
        job_recv.close()
        result_send.close()
        self._handed = False

    @staticmethod
    def wanted() -> bool:
        """Whether a server can help here: ``fork`` is available and there are 2+ CPUs
        (``COOPMANIP_PLOT_JOBS=1`` turns it off, as it does the workers)."""
        return _default_jobs() >= 2 and _can_fork_workers()

    def draw(
        self, run: RunResult, out_dir: str | os.PathLike, quick: bool = True
    ) -> PendingFigures:
        """Hand ``run`` to the server: the figures of :func:`plot_run` (``quick``: those of
        :data:`FIRST_LOOK`, PNG) into ``out_dir``. Returns their :class:`PendingFigures`."""
        import pickle

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        work = _figure_jobs(run, out, quick)
        self._handed = True
        sent = _without_estimates(run) if quick else run
        jobs = [(fn, (sent, *args[1:])) for fn, args in work]
        pending = PendingFigures(out, work, [(self.proc, self._results)], graceful=True)
        try:
            buffers: list[pickle.PickleBuffer] = []
            head = pickle.dumps((str(out), jobs), protocol=5, buffer_callback=buffers.append)
            self._jobs.send((len(head), len(buffers)))
            self._jobs.send_bytes(head)
            for buf in buffers:
                self._jobs.send_bytes(buf.raw())
            self._jobs.close()
        except BaseException:
            pending.cancel()
            raise
        return pending

    def close(self) -> None:
        """No figures will be drawn: stop the server (at once; it has written nothing)."""
        if self._handed:
            return
        self._handed = True
        _stop([(self.proc, self._results)], None)
        with contextlib.suppress(Exception):
            self._jobs.close()


#: the fields of a run that no figure of :data:`FIRST_LOOK` reads (the estimator's logs and
#: the extras): a :class:`FigureServer` is sent the run without them (paper-n10: 5 of 28
#: MB); the tests check that its figures are those drawn from the whole run
NOT_FIRST_LOOK = (
    "v_meas", "m_hat", "J_hat", "z_C_hat", "z_i_hat", "v_C_hat", "omega_hat", "z_C", "z_i",
    "G_hat", "saturated", "x_hat",
)  # fmt: skip


def _without_estimates(run: RunResult) -> RunResult:
    import dataclasses

    dropped: dict[str, Any] = dict.fromkeys(NOT_FIRST_LOOK)
    return dataclasses.replace(run, extras={}, **dropped)


def _receive_work(jobs: Any) -> tuple[str, list]:
    """``(out_dir, figure jobs)`` as :meth:`FigureServer.draw` sent them."""
    import pickle

    n_head, n_buffers = jobs.recv()
    head = jobs.recv_bytes()
    if len(head) != n_head:
        raise EOFError("the figure jobs arrived cut short")
    buffers = [jobs.recv_bytes() for _ in range(n_buffers)]
    return pickle.loads(head, buffers=buffers)


def _serve(jobs: Any, send: Any, parent: int) -> None:
    """The :class:`FigureServer` process: import matplotlib, wait for the figure jobs (an
    end of the pipe without them: exit), draw them, send the written paths back."""
    from coopmanip import signals

    _die_with_parent(parent)
    own_font_files()  # (fonts its parent had open: it reads none while this draws)
    with signals.interrupts_from_signals():
        try:
            preload()
            _warm_drawing()
            out, work = _receive_work(jobs)
        except (EOFError, OSError, KeyboardInterrupt):
            return
        try:
            paths = _start(work, Path(out), None, here=True).finish()
            send.send((True, [str(p) for p in paths]))
        except KeyboardInterrupt:
            return
        except Exception as exc:  # noqa: BLE001 - the parent reports it
            if signals.last_signal() is not None:
                return  # the SIGTERM, surfaced as another error inside matplotlib
            send.send((False, f"{type(exc).__name__}: {exc}"))


#: the mathtext strings of the first-look figures' labels (axis labels at the axes' size,
#: legend entries at the legend's): parsed once by a :class:`FigureServer` while it waits,
#: so that its workers find them in matplotlib's parse cache; one missing here is parsed
#: by the worker that draws it, as before
_LABELS: dict[str, tuple[str, ...]] = {
    "axes.labelsize": (
        r"$\mathbf{f}_i$ [N]", r"$\mathbf{v}_C$ [m/s]", r"$\omega$ [rad/s]",
        r"$\|\mathbf{e}\|$ [SI]", r"$t$ [s]", r"$x$ [m]", r"$y$ [m]",
    ),
    "legend.fontsize": (
        r"$\omega$", r"$\omega^d$", r"$\|\mathbf{e}\|$", r"$f_{i,x}$", r"$f_{i,y}$",
        r"$v^d_{C,x}$", r"$v^d_{C,y}$", r"$v_{C,x}$", r"$v_{C,y}$",
    ),
}  # fmt: skip


def _warm_drawing() -> None:
    """Draw a small figure in the paper style: its fonts, the labels of :data:`_LABELS`
    and a log axis' decade tick labels (1e-12 .. 1e3), so that the workers a
    :class:`FigureServer` forks start with those caches filled."""
    import matplotlib
    from matplotlib.figure import Figure

    from coopmanip.viz.style import DPI, agg_canvas, paper_style

    with paper_style():
        fig = Figure(figsize=(3.0, 4.0), dpi=DPI)
        ax = fig.add_subplot()
        ax.semilogy([0.0, 1.0], [1e-12, 1e3])
        ax.set_yticks([10.0**k for k in range(-12, 4)])
        for key, labels in _LABELS.items():
            size = matplotlib.rcParams[key]  # type: ignore[index]
            for j, text in enumerate(labels):
                ax.text(0.5, 10.0 ** (j - 12), text, fontsize=size)
        agg_canvas(fig).draw()
