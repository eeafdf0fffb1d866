"""Paper-like figures of a run: twist tracking (Figs. 4-5), whole run (Fig. 3), estimates,
G-hat (eq. 11). The top view is in :mod:`coopmanip.viz.topview`, every figure of a run at
once (:func:`coopmanip.viz.figures.plot_run`) in :mod:`coopmanip.viz.figures`, the shared
look in :mod:`coopmanip.viz.style`.

Every ``plot_*`` function writes ``<path_stem>.png`` (150 dpi) and ``<path_stem>.pdf`` and
returns both paths; the matching ``*_figure`` function returns the
:class:`matplotlib.figure.Figure` instead (e.g. to embed it elsewhere).

Figures are built with :class:`matplotlib.figure.Figure` directly, never through
``pyplot``: no GUI backend is chosen or changed, nothing is kept in pyplot's figure registry
(no leaks in loops, safe in worker processes), and matplotlib is imported only when a figure
is made, so importing this module (and the CLI) stays fast.

Robots are labelled 1..n in figures (the paper's numbering); arrays are 0-based.
Long runs are decimated for drawing with a per-bucket min/max envelope, so peaks (e.g.
chattering forces) survive.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.results import ESTIMATOR_ARRAYS, RunResult
from coopmanip.viz.style import (
    REF_STYLE,
    line,
    log_axis,
    mark_control,
    new_figure,
    paper_style,
    robot_colors,
    robot_legend,
    save_figure,
    shade_phases,
    time_window,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "prepare_twist",
    "twist_figure",
    "plot_twist",
    "paper_figure",
    "plot_paper_figure",
    "whole_run_figure",
    "plot_whole_run",
    "estimates_figure",
    "plot_estimates",
    "g_hat_figure",
    "plot_g_hat",
]


# ----------------------------------------------------------------------------------------
# Figs. 4-5: twist tracking
# ----------------------------------------------------------------------------------------


def _twist_window(run: RunResult, t_from: float | None, t_to: float | None) -> tuple:
    t = np.asarray(run.t, dtype=float)
    tc = run.control_start
    if t_from is None:
        if tc is None or not tc < t[-1]:
            t_from = float(t[0])
        else:
            t_from = max(float(t[0]), tc - 0.03 * (t[-1] - tc))
    if t_to is None:
        t_to = float(t[-1])
    if not t_to > t_from:
        raise ValueError(f"empty time window: t_from = {t_from} s, t_to = {t_to} s")
    return float(t_from), float(t_to)


def _draw_twist(axes: Any, run: RunResult, t_from: float, t_to: float, legends: bool) -> None:
    """The four panels of Figs. 4-5 into ``axes`` (v_C, omega, forces, |e|)."""
    from matplotlib.lines import Line2D

    ax_v, ax_w, ax_f, ax_e = axes
    t = np.asarray(run.t, dtype=float)
    sl = time_window(t, t_from, t_to)
    tw = t[sl]
    n = run.n
    colors = robot_colors(n)
    v, v_ref = np.asarray(run.v_C)[sl], np.asarray(run.v_C_ref)[sl]
    for j, comp in enumerate("xy"):
        line(ax_v, tw, v[:, j], color=f"C{j}", label=rf"$v_{{C,{comp}}}$")
        line(ax_v, tw, v_ref[:, j], color=f"C{j}", label=rf"$v^d_{{C,{comp}}}$", **REF_STYLE)
    mark_control(ax_v, run, label=legends)
    ax_v.set_ylabel(r"$\mathbf{v}_C$ [m/s]")
    if legends:
        ax_v.legend(ncol=3, loc="best")

    line(ax_w, tw, np.asarray(run.omega)[sl], color="C2", label=r"$\omega$")
    line(ax_w, tw, np.asarray(run.omega_ref)[sl], color="C2", label=r"$\omega^d$", **REF_STYLE)
    mark_control(ax_w, run)
    ax_w.set_ylabel(r"$\omega$ [rad/s]")
    if legends:
        ax_w.legend(ncol=2, loc="best")

    f = np.asarray(run.forces)[sl]
    for i in range(n):
        line(ax_f, tw, f[:, i, 0], color=colors[i])
        line(ax_f, tw, f[:, i, 1], color=colors[i], linestyle="--")
    mark_control(ax_f, run)
    ax_f.set_ylabel(r"$\mathbf{f}_i$ [N]")
    if legends:
        styles = [
            Line2D([], [], color="0.2", label=r"$f_{i,x}$"),
            Line2D([], [], color="0.2", linestyle="--", label=r"$f_{i,y}$"),
        ]
        robot_legend(ax_f, n, colors, styles, loc="upper right")

    e = log_axis(ax_e, run.e_norm[sl])
    line(ax_e, tw, e, color="0.1", label=r"$\|\mathbf{e}\|$")
    threshold = (run.metrics or {}).get("threshold")
    if isinstance(threshold, int | float) and threshold > 0:
        ax_e.axhline(threshold, color="C3", linestyle=":", linewidth=0.8, label="threshold")
        if legends:
            ax_e.legend(loc="upper right")
    mark_control(ax_e, run)
    ax_e.set_ylabel(r"$\|\mathbf{e}\|$ [SI]")
    ax_e.set_xlabel(r"$t$ [s]")
    ax_e.set_xlim(t_from, t_to)


#: twist figures whose axes :func:`prepare_twist` built and drew ahead; the next
#: :func:`twist_figure` of this process takes one
_PREPARED_TWIST: list[tuple[Figure, Any]] = []


def _twist_axes() -> tuple[Figure, Any]:
    """The empty figure and four axes of :func:`twist_figure` (call in ``paper_style``)."""
    fig = new_figure(4.2, 6.2, rows=4)
    return fig, fig.subplots(4, 1, sharex=True)


def prepare_twist() -> None:
    """Build the axes of this process's next :func:`twist_figure` and draw them once, so
    that it starts from them: the first draw of a figure creates its ticks (paper-n10's
    twist figure has 92, 32 of them the log axis' minor ticks), a third of its drawing
    time, and a later draw reuses them for the new limits. For a process that waits for
    a run to draw (``viz.server.FigureServer``); the figure's pixels are the same
    (``tests/viz/test_plots.py``)."""
    with paper_style():
        fig, axes = _twist_axes()
        axes[3].set_yscale("log")  # (the |e| axis: its minor ticks too)
        fig.canvas.draw()
        axes[3].set_yscale("linear")  # (log_axis sets it again where there is data)
    _PREPARED_TWIST.append((fig, axes))


def twist_figure(
    run: RunResult, *, t_from: float | None = None, t_to: float | None = None
) -> Figure:
    """Figure of :func:`plot_twist`. Default window: the control phase (from just before
    ``t_control`` if finite) to the end."""
    t_from, t_to = _twist_window(run, t_from, t_to)
    with paper_style():
        fig, axes = _PREPARED_TWIST.pop() if _PREPARED_TWIST else _twist_axes()
        _draw_twist(axes, run, t_from, t_to, legends=True)
    return fig


def paper_figure(columns: list[tuple[RunResult, str]]) -> Figure:
    """Figs. 4-5 of the paper: one column per run (e.g. sinusoidal | constant reference),
    rows v_C, omega, every robot's force, |e|, over each run's control phase."""
    with paper_style():
        fig = new_figure(4.0 * len(columns), 6.4, top=0.25, rows=4, cols=len(columns))
        axes = fig.subplots(4, len(columns), sharex="col", squeeze=False)
        for c, (run, title) in enumerate(columns):
            t_from, t_to = _twist_window(run, None, None)
            _draw_twist(axes[:, c], run, t_from, t_to, legends=(c == 0))
            axes[0, c].set_title(title)
    return fig


def plot_paper_figure(
    columns: list[tuple[RunResult, str]], path_stem: str | os.PathLike
) -> list[Path]:
    """Write :func:`paper_figure` as ``path_stem.png`` and ``.pdf``."""
    return save_figure(paper_figure(columns), path_stem)


def plot_twist(
    run: RunResult,
    path_stem: str | os.PathLike,
    formats: tuple[str, ...] = ("png", "pdf"),
    *,
    t_from: float | None = None,
    t_to: float | None = None,
) -> list[Path]:
    """Figs. 4-5 layout: (a) ``v_C`` x/y with dashed references, (b) ``omega`` with dashed
    reference, (c) every robot's ``f_x`` (solid) and ``f_y`` (dashed), one colour per robot,
    (d) ``||e||`` on a log axis (floor 1e-8). A vertical line marks ``t_control``.
    Writes ``path_stem.png`` and ``path_stem.pdf``; returns both paths."""
    return save_figure(twist_figure(run, t_from=t_from, t_to=t_to), path_stem, formats)


# ----------------------------------------------------------------------------------------
# Fig. 3: whole run
# ----------------------------------------------------------------------------------------


def whole_run_figure(run: RunResult) -> Figure:
    """Figure of :func:`plot_whole_run`."""
    t = np.asarray(run.t, dtype=float)
    tc = run.control_start
    ref = slice(None) if tc is None else slice(int(np.searchsorted(t, tc, side="left")), None)
    with paper_style():
        fig = new_figure(6.0, 3.4, right=1.1, rows=2)
        ax_v, ax_w = fig.subplots(2, 1, sharex=True)
        handles = []
        for ax in (ax_v, ax_w):
            handles = shade_phases(ax, t, run.phase)
            mark_control(ax, run, label=ax is ax_v)
        v, v_ref = np.asarray(run.v_C), np.asarray(run.v_C_ref)
        for j, comp in enumerate("xy"):
            line(ax_v, t, v[:, j], color=f"C{j}", label=rf"$v_{{C,{comp}}}$")
            line(
                ax_v,
                t[ref],
                v_ref[ref, j],
                color=f"C{j}",
                label=rf"$v^d_{{C,{comp}}}$",
                **REF_STYLE,
            )
        line(ax_w, t, np.asarray(run.omega), color="C2", label=r"$\omega$")
        line(
            ax_w,
            t[ref],
            np.asarray(run.omega_ref)[ref],
            color="C2",
            label=r"$\omega^d$",
            **REF_STYLE,
        )
        outside = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}
        h_v, _ = ax_v.get_legend_handles_labels()
        ax_v.legend(handles=h_v, **outside)
        h_w, _ = ax_w.get_legend_handles_labels()
        ax_w.legend(handles=h_w + handles, **outside)
        ax_v.set_ylabel(r"$\mathbf{v}_C$ [m/s]")
        ax_w.set_ylabel(r"$\omega$ [rad/s]")
        ax_w.set_xlabel(r"$t$ [s]")
        ax_w.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    return fig


def plot_whole_run(
    run: RunResult, path_stem: str | os.PathLike, formats: tuple[str, ...] = ("png", "pdf")
) -> list[Path]:
    """Fig. 3 layout: ``v_C`` and ``omega`` over the whole run, the team's phases shaded
    (if ``phase`` is present: spans of the minimum phase over robots) and the control start
    marked. Writes ``.png`` and ``.pdf``; returns both paths."""
    return save_figure(whole_run_figure(run), path_stem, formats)


# ----------------------------------------------------------------------------------------
# estimates
# ----------------------------------------------------------------------------------------


def estimates_figure(run: RunResult) -> Figure:
    """Figure of :func:`plot_estimates`."""
    from matplotlib.lines import Line2D

    if not run.has_estimates:
        raise ValueError(
            "run has no estimator outputs (none of " + ", ".join(ESTIMATOR_ARRAYS) + "): "
            "nothing to plot"
        )
    t = np.asarray(run.t, dtype=float)
    n = run.n
    colors = robot_colors(n)
    truth_style: dict[str, Any] = {"color": "k", "linestyle": "--", "linewidth": 0.9}
    # (ylabel, per-robot series (K, n), truth (K,) or None, log axis)
    panels: list[tuple[str, np.ndarray, np.ndarray | None, bool]] = []
    if run.m_hat is not None:
        panels.append((r"$\hat m_i$ [kg]", np.asarray(run.m_hat), np.full_like(t, run.mass), False))
    if run.J_hat is not None:
        panels.append(
            (r"$\hat J_i$ [kg m$^2$]", np.asarray(run.J_hat), np.full_like(t, run.inertia), False)
        )
    if run.z_C_hat is not None:
        z_C = run.z_C_true
        for j, comp in enumerate("xy"):
            panels.append(
                (rf"$\hat z_{{C,{comp}}}$ [m]", np.asarray(run.z_C_hat)[..., j], z_C[:, j], False)
            )
    if run.z_i_hat is not None:
        err = np.linalg.norm(np.asarray(run.z_i_hat) - run.z_i_true, axis=-1)
        panels.append((r"$\|\hat{\mathbf{z}}_i - \mathbf{z}_i\|$ [m]", err, None, True))
    if run.v_C_hat is not None:
        err = np.linalg.norm(np.asarray(run.v_C_hat) - np.asarray(run.v_C)[:, None, :], axis=-1)
        panels.append((r"$\|\hat{\mathbf{v}}_{C,i} - \mathbf{v}_C\|$ [m/s]", err, None, True))
    if run.omega_hat is not None:
        err = np.abs(np.asarray(run.omega_hat) - np.asarray(run.omega)[:, None])
        panels.append((r"$|\hat\omega_i - \omega|$ [rad/s]", err, None, True))

    with paper_style():
        fig = new_figure(4.6, 0.3 + 1.15 * len(panels), left=0.72, rows=len(panels))
        axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0])
        for ax, (ylabel, series, truth, log) in zip(axes, panels, strict=True):
            shade_phases(ax, t, run.phase)
            if log:
                series = log_axis(ax, series)
            for i in range(n):
                line(ax, t, series[:, i], color=colors[i])
            if truth is not None:
                line(ax, t, truth, **truth_style)
            mark_control(ax, run)
            ax.set_ylabel(ylabel)
        extra = [Line2D([], [], label="truth", **truth_style)]
        robot_legend(axes[0], n, colors, extra, loc="best")
        axes[-1].set_xlabel(r"$t$ [s]")
        axes[-1].set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    return fig


def plot_estimates(
    run: RunResult, path_stem: str | os.PathLike, formats: tuple[str, ...] = ("png", "pdf")
) -> list[Path]:
    """One panel per estimated quantity present (``m_hat``, ``J_hat``, ``z_C_hat`` x and y
    with the truth dashed; ``||z_i_hat - z_i||``, ``||v_C_hat - v_C||``,
    ``|omega_hat - omega||`` per robot on log axes). Raises ValueError if the run has no
    estimator outputs. Writes ``.png`` and ``.pdf``; returns both paths."""
    return save_figure(estimates_figure(run), path_stem, formats)


# ----------------------------------------------------------------------------------------
# G-hat, eq. (11)
# ----------------------------------------------------------------------------------------


def g_hat_figure(run: RunResult) -> Figure:
    """Figure of :func:`plot_g_hat`."""
    if run.G_hat is None:
        raise ValueError("run has no 'G_hat' array (estimator outputs): nothing to plot")
    t = np.asarray(run.t, dtype=float)
    G = np.asarray(run.G_hat, dtype=float)
    ok = np.all(np.isfinite(G), axis=(1, 2))
    dist = np.full(t.shape, np.nan)
    if np.any(ok):
        dist[ok] = np.linalg.norm(G[ok] - np.eye(3), 2, axis=(1, 2))
    with paper_style():
        from matplotlib.ticker import MaxNLocator

        fig = new_figure(5.2, 5.6, left=0.85, top=0.1, hgap=0.3, wgap=0.55, rows=4, cols=3)
        gs = fig.add_gridspec(4, 3, height_ratios=(1.3, 1.0, 1.0, 1.0))
        ax0 = fig.add_subplot(gs[0, :])
        shade_phases(ax0, t, run.phase)
        line(ax0, t, log_axis(ax0, dist), color="0.1", label=r"$\|\hat{G} - I_3\|_2$")
        mark_control(ax0, run, label=True)
        ax0.set_ylabel(r"$\|\hat{G} - I_3\|$")
        ax0.legend(loc="upper right")
        for a in range(3):
            for b in range(3):
                ax = fig.add_subplot(gs[1 + a, b], sharex=ax0)
                ideal = 1.0 if a == b else 0.0
                y = G[:, a, b]
                line(ax, t, y, color=f"C{3 * a + b}", linewidth=1.1, zorder=3)
                ax.axhline(ideal, color="0.45", linestyle="--", linewidth=0.7, zorder=1)
                mark_control(ax, run)
                # at least +-0.05 around the ideal value: round-off stays on the dashed line
                fin = y[np.isfinite(y)]
                lo = min(ideal, float(fin.min())) if fin.size else ideal
                hi = max(ideal, float(fin.max())) if fin.size else ideal
                pad = max(0.05, 0.08 * (hi - lo))
                ax.set_ylim(lo - pad, hi + pad)
                ax.yaxis.set_major_locator(MaxNLocator(4))
                ax.xaxis.set_major_locator(MaxNLocator(4))
                ax.set_title(rf"$\hat{{G}}_{{{a + 1}{b + 1}}}$", fontsize=7.0, pad=2.0)
                if a == 2:
                    ax.set_xlabel(r"$t$ [s]")
                else:
                    ax.tick_params(labelbottom=False)
        ax0.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    return fig


def plot_g_hat(
    run: RunResult, path_stem: str | os.PathLike, formats: tuple[str, ...] = ("png", "pdf")
) -> list[Path]:
    """``G-hat(t)`` of eq. (11) (``run.G_hat``, from the estimates): top, ``||G-hat - I||``
    (spectral norm, log axis; I when every estimate is exact); below, the 9 entries with
    their ideal values (1 on the diagonal, 0 off it) dashed, on axes spanning at least
    +-0.05 around them. Raises ValueError without
    ``G_hat``. Writes ``.png`` and ``.pdf``; returns both paths."""
    return save_figure(g_hat_figure(run), path_stem, formats)
