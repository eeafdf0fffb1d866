"""The figure process of ``coopmanip run`` (:class:`FigureServer`): forked before the run
is simulated, it imports matplotlib and warms its caches meanwhile, on the other CPU, then
draws the run's first-look figures (:data:`coopmanip.viz.figures.FIRST_LOOK`) with the
workers of :mod:`coopmanip.viz.figures`. This module imports only the standard library
and :mod:`coopmanip.viz.procs`, so that ``coopmanip run`` forks the process first, before
its own imports (about half a second): the process imports the figure modules itself.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from coopmanip.viz.procs import (
    can_fork_workers,
    default_jobs,
    flush_std,
    stop_workers,
    worker_dies_with_parent,
)

if TYPE_CHECKING:
    from coopmanip.results import RunResult
    from coopmanip.viz.figures import PendingFigures

__all__ = ["FigureServer", "NOT_FIRST_LOOK"]


class FigureServer:
    """A process forked before a run is simulated: it imports matplotlib meanwhile, on the
    other CPU (a thread importing it would compete with the run for the GIL), and draws the
    run's first-look figures when :meth:`draw` hands it the run.

    :meth:`draw` sends the figure jobs over a pipe, the run without the fields of
    :data:`NOT_FIRST_LOOK` and its arrays as out-of-band buffers (paper-n10: 5 MB in about
    20 ms), and returns the :class:`PendingFigures` whose ``finish()`` waits for the
    server (which draws the longest figure itself and the others in a worker it forks,
    as :func:`~coopmanip.viz.figures.start_plot_run` splits them) and ``cancel()`` stops
    it. :meth:`close` ends a server that will draw nothing. The server dies with its
    parent (``PR_SET_PDEATHSIG``) and ignores SIGINT; SIGTERM makes it stop its worker,
    remove its temporary files and exit."""

    def __init__(self) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        job_recv, self._jobs = ctx.Pipe(duplex=False)
        self._results, result_send = ctx.Pipe(duplex=False)
        flush_std()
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
        return default_jobs() >= 2 and can_fork_workers()

    @classmethod
    def if_wanted(cls) -> FigureServer | None:
        """A new server where one can help (:meth:`wanted`), else None (the figures are
        then drawn after the run)."""
        return cls() if cls.wanted() else None

    def draw(
        self, run: RunResult, out_dir: str | os.PathLike, quick: bool = True
    ) -> PendingFigures:
        """Hand ``run`` to the server: the figures of :func:`plot_run` (``quick``: those of
        :data:`FIRST_LOOK`, PNG) into ``out_dir``. Returns their :class:`PendingFigures`."""
        import pickle

        from coopmanip.viz.figures import PendingFigures, figure_jobs

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        work = figure_jobs(run, out, quick)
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
        stop_workers([(self.proc, self._results)], None)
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
    """The :class:`FigureServer` process: import matplotlib, prepare the twist figure's
    axes if the run has not come yet (``viz.plots.prepare_twist``), wait for the figure
    jobs (an end of the pipe without them: exit), draw them, send the written paths back."""
    from coopmanip import signals

    worker_dies_with_parent(parent)
    from coopmanip.viz.figures import own_font_files, preload, start_figures
    from coopmanip.viz.plots import prepare_twist

    own_font_files()  # (fonts its parent had open: it reads none while this draws)
    with signals.interrupts_from_signals():
        try:
            preload()
            _warm_drawing()
            if not jobs.poll():  # (the run is not here yet: prepare the longest figure)
                prepare_twist()
            out, work = _receive_work(jobs)
        except (EOFError, OSError, KeyboardInterrupt):
            return
        try:
            paths = start_figures(work, Path(out), None, here=True).finish()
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
