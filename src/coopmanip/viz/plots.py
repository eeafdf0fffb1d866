"""Paper-like figures of a run: twist tracking (Figs. 4-5), whole run (Fig. 3), top view,
estimates.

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

import contextlib
import math
import os
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.results import ESTIMATOR_ARRAYS, RunResult, load_run

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "PAPER_STYLE",
    "twist_figure",
    "plot_twist",
    "paper_figure",
    "plot_paper_figure",
    "whole_run_figure",
    "plot_whole_run",
    "draw_topview",
    "topview_figure",
    "plot_topview",
    "estimates_figure",
    "plot_estimates",
    "g_hat_figure",
    "plot_g_hat",
    "plot_run",
]

#: matplotlib rcParams of the paper-like look (applied only while a figure is built/saved)
PAPER_STYLE: dict[str, Any] = {
    "font.family": "serif",
    "font.serif": ["STIXGeneral", "DejaVu Serif"],
    "mathtext.fontset": "stix",
    "font.size": 8.0,
    "axes.labelsize": 8.0,
    "axes.titlesize": 8.0,
    "legend.fontsize": 6.5,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "lines.linewidth": 0.8,
    "axes.linewidth": 0.6,
    "axes.grid": True,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.7,
    "grid.linestyle": ":",
    "legend.framealpha": 0.85,
    "legend.handlelength": 2.0,
    "legend.borderpad": 0.3,
    "legend.labelspacing": 0.25,
    "legend.columnspacing": 1.0,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
}

DPI = 150
MAX_POINTS = 1200  # points per drawn series after min/max decimation
LOG_FLOOR = 1e-8
_LEGEND_MAX = 10
_PHASE_COLORS = ("#e6e6e6", "#d3e4f3", "#f7e0c8", "#dcefd3", "#eadcf0", "#f3f0c6")
_REF_STYLE = {"linestyle": "--", "linewidth": 0.9, "alpha": 0.9}
_CONTROL_STYLE = {"color": "0.35", "linestyle": "-.", "linewidth": 0.7}


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------


@contextmanager
def _style() -> Iterator[None]:
    import matplotlib

    with matplotlib.rc_context(PAPER_STYLE):
        yield


def _new_figure(
    width: float,
    height: float,
    *,
    left: float = 0.62,
    right: float = 0.12,
    bottom: float = 0.42,
    top: float = 0.1,
    hgap: float = 0.1,
    wgap: float = 0.6,
    rows: int = 1,
    cols: int = 1,
) -> Figure:
    """A figure with a fixed layout: margins and gaps between subplots in inches (room for
    the tick labels, axis labels and any legend outside the axes). No layout engine runs at
    draw time: solving a constrained layout measures every tick label and cost more than
    drawing the figure. ``rows``/``cols``: the subplot grid the gaps are meant for."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="none")
    aw = max(width - left - right - (cols - 1) * wgap, 0.1) / cols
    ah = max(height - top - bottom - (rows - 1) * hgap, 0.1) / rows
    fig.subplots_adjust(
        left=left / width,
        right=1.0 - right / width,
        bottom=bottom / height,
        top=1.0 - top / height,
        hspace=hgap / ah,
        wspace=wgap / aw,
    )
    return fig


def _stem(path_stem: str | os.PathLike) -> Path:
    stem = Path(path_stem)
    if stem.suffix.lower() in (".png", ".pdf"):
        stem = stem.with_suffix("")
    return stem


def _save(
    fig: Figure, path_stem: str | os.PathLike, formats: tuple[str, ...] = ("png", "pdf")
) -> list[Path]:
    stem = _stem(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [Path(f"{stem}.{fmt}") for fmt in formats]
    for p in paths:
        # through a temporary sibling: an interrupted save never leaves a partial figure
        tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
        try:
            if p.suffix == ".png":  # zlib level 3: a quarter of the default's time, ~10 % larger
                fig.savefig(tmp, format="png", dpi=DPI, pil_kwargs={"compress_level": 3})
            else:
                fig.savefig(tmp, format=p.suffix[1:])
            os.replace(tmp, p)
        finally:
            if tmp.exists():
                tmp.unlink()
    return paths


def _robot_colors(n: int) -> list[Any]:
    import matplotlib

    if n <= 10:
        cmap = matplotlib.colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(v) for v in np.linspace(0.0, 0.92, n)]


def _window(t: np.ndarray, t_from: float, t_to: float) -> slice:
    """Samples in [t_from, t_to], plus one on each side so lines reach the borders."""
    i0 = int(np.searchsorted(t, t_from, side="left"))
    i1 = int(np.searchsorted(t, t_to, side="right"))
    return slice(max(i0 - 1, 0), min(i1 + 1, t.shape[0]))


def _decimate(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS):
    """Keep each bucket's min and max sample of ``y`` (1-D), in time order."""
    K = t.shape[0]
    if K <= max_points:
        return t, y
    nb = max(max_points // 2, 1)
    size = -(-K // nb)
    pad = nb * size - K
    yv = np.asarray(y, dtype=float)
    yp = np.pad(yv, (0, pad), mode="edge").reshape(nb, size)
    nan = np.isnan(yp)
    lo = np.argmin(np.where(nan, np.inf, yp), axis=1)
    hi = np.argmax(np.where(nan, -np.inf, yp), axis=1)
    base = np.arange(nb) * size
    idx = np.unique(np.clip(np.concatenate([base + lo, base + hi, [0, K - 1]]), 0, K - 1))
    return t[idx], yv[idx]


def _line(ax: Axes, t: np.ndarray, y: np.ndarray, **kwargs: Any):
    td, yd = _decimate(t, y)
    return ax.plot(td, yd, **kwargs)[0]


def _mark_control(ax: Axes, run: RunResult, *, label: bool = False) -> None:
    tc = run.control_start
    if tc is not None:
        ax.axvline(tc, label="control start" if label else None, zorder=1.5, **_CONTROL_STYLE)


def _shade_phases(ax: Axes, t: np.ndarray, phase: np.ndarray | None) -> list[Any]:
    """Shade the spans of the team phase (min over robots); return legend handles."""
    if phase is None or t.shape[0] < 2:
        return []
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Patch

    team = np.asarray(phase).min(axis=1)
    change = np.flatnonzero(np.diff(team)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [t.shape[0] - 1]])
    values = team[starts]
    handles = []
    for j, value in enumerate(np.unique(values)):
        color = _PHASE_COLORS[j % len(_PHASE_COLORS)]
        sel = values == value
        verts = [
            [(t[s], 0.0), (t[s], 1.0), (t[e], 1.0), (t[e], 0.0)]
            for s, e in zip(starts[sel], ends[sel], strict=True)
        ]
        coll = PolyCollection(
            verts,
            facecolors=color,
            edgecolors="none",
            transform=ax.get_xaxis_transform(),
            zorder=0,
        )
        ax.add_collection(coll, autolim=False)
        handles.append(
            Patch(facecolor=color, edgecolor="0.6", linewidth=0.4, label=f"phase {value}")
        )
    return handles[:6]


def _robot_legend(ax: Axes, n: int, colors: list[Any], extra: list[Any], **kwargs: Any) -> None:
    """Legend with one entry per robot if it fits in ``_LEGEND_MAX`` entries with ``extra``,
    else ``extra`` plus a note that colours are robots."""
    from matplotlib.lines import Line2D

    if n + len(extra) <= _LEGEND_MAX:
        handles = [Line2D([], [], color=colors[i], label=f"robot {i + 1}") for i in range(n)]
    else:
        handles = [Line2D([], [], linestyle="none", label=f"colours: robots 1-{n}")]
    handles = handles + extra
    ncol = 1 if len(handles) <= 3 else min(4, math.ceil(len(handles) / 3))
    ax.legend(handles=handles, ncol=ncol, **kwargs)


def _log_axis(ax: Axes, y: np.ndarray) -> np.ndarray:
    """Clip to the floor and use a log axis if there is anything to show."""
    y = np.maximum(np.asarray(y, dtype=float), LOG_FLOOR)
    if np.isfinite(y).any():
        ax.set_yscale("log")
    return y


def _as_run(run: RunResult | str | os.PathLike) -> RunResult:
    return run if isinstance(run, RunResult) else load_run(run)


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
    sl = _window(t, t_from, t_to)
    tw = t[sl]
    n = run.n
    colors = _robot_colors(n)
    v, v_ref = np.asarray(run.v_C)[sl], np.asarray(run.v_C_ref)[sl]
    for j, comp in enumerate("xy"):
        _line(ax_v, tw, v[:, j], color=f"C{j}", label=rf"$v_{{C,{comp}}}$")
        _line(ax_v, tw, v_ref[:, j], color=f"C{j}", label=rf"$v^d_{{C,{comp}}}$", **_REF_STYLE)
    _mark_control(ax_v, run, label=legends)
    ax_v.set_ylabel(r"$\mathbf{v}_C$ [m/s]")
    if legends:
        ax_v.legend(ncol=3, loc="best")

    _line(ax_w, tw, np.asarray(run.omega)[sl], color="C2", label=r"$\omega$")
    _line(ax_w, tw, np.asarray(run.omega_ref)[sl], color="C2", label=r"$\omega^d$", **_REF_STYLE)
    _mark_control(ax_w, run)
    ax_w.set_ylabel(r"$\omega$ [rad/s]")
    if legends:
        ax_w.legend(ncol=2, loc="best")

    f = np.asarray(run.forces)[sl]
    for i in range(n):
        _line(ax_f, tw, f[:, i, 0], color=colors[i])
        _line(ax_f, tw, f[:, i, 1], color=colors[i], linestyle="--")
    _mark_control(ax_f, run)
    ax_f.set_ylabel(r"$\mathbf{f}_i$ [N]")
    if legends:
        styles = [
            Line2D([], [], color="0.2", label=r"$f_{i,x}$"),
            Line2D([], [], color="0.2", linestyle="--", label=r"$f_{i,y}$"),
        ]
        _robot_legend(ax_f, n, colors, styles, loc="upper right")

    e = _log_axis(ax_e, run.e_norm[sl])
    _line(ax_e, tw, e, color="0.1", label=r"$\|\mathbf{e}\|$")
    threshold = (run.metrics or {}).get("threshold")
    if isinstance(threshold, int | float) and threshold > 0:
        ax_e.axhline(threshold, color="C3", linestyle=":", linewidth=0.8, label="threshold")
        if legends:
            ax_e.legend(loc="upper right")
    _mark_control(ax_e, run)
    ax_e.set_ylabel(r"$\|\mathbf{e}\|$ [SI]")
    ax_e.set_xlabel(r"$t$ [s]")
    ax_e.set_xlim(t_from, t_to)


def twist_figure(
    run: RunResult, *, t_from: float | None = None, t_to: float | None = None
) -> Figure:
    """Figure of :func:`plot_twist`. Default window: the control phase (from just before
    ``t_control`` if finite) to the end."""
    t_from, t_to = _twist_window(run, t_from, t_to)
    with _style():
        fig = _new_figure(4.2, 6.2, rows=4)
        axes = fig.subplots(4, 1, sharex=True)
        _draw_twist(axes, run, t_from, t_to, legends=True)
    return fig


def paper_figure(columns: list[tuple[RunResult, str]]) -> Figure:
    """Figs. 4-5 of the paper: one column per run (e.g. sinusoidal | constant reference),
    rows v_C, omega, every robot's force, |e|, over each run's control phase."""
    with _style():
        fig = _new_figure(4.0 * len(columns), 6.4, top=0.25, rows=4, cols=len(columns))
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
    return _save(paper_figure(columns), path_stem)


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
    with _style():
        fig = twist_figure(run, t_from=t_from, t_to=t_to)
        return _save(fig, path_stem, formats)


# ----------------------------------------------------------------------------------------
# Fig. 3: whole run
# ----------------------------------------------------------------------------------------


def whole_run_figure(run: RunResult) -> Figure:
    """Figure of :func:`plot_whole_run`."""
    t = np.asarray(run.t, dtype=float)
    tc = run.control_start
    ref = slice(None) if tc is None else slice(int(np.searchsorted(t, tc, side="left")), None)
    with _style():
        fig = _new_figure(6.0, 3.4, right=1.1, rows=2)
        ax_v, ax_w = fig.subplots(2, 1, sharex=True)
        handles = []
        for ax in (ax_v, ax_w):
            handles = _shade_phases(ax, t, run.phase)
            _mark_control(ax, run, label=ax is ax_v)
        v, v_ref = np.asarray(run.v_C), np.asarray(run.v_C_ref)
        for j, comp in enumerate("xy"):
            _line(ax_v, t, v[:, j], color=f"C{j}", label=rf"$v_{{C,{comp}}}$")
            _line(
                ax_v,
                t[ref],
                v_ref[ref, j],
                color=f"C{j}",
                label=rf"$v^d_{{C,{comp}}}$",
                **_REF_STYLE,
            )
        _line(ax_w, t, np.asarray(run.omega), color="C2", label=r"$\omega$")
        _line(
            ax_w,
            t[ref],
            np.asarray(run.omega_ref)[ref],
            color="C2",
            label=r"$\omega^d$",
            **_REF_STYLE,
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
    with _style():
        return _save(whole_run_figure(run), path_stem, formats)


# ----------------------------------------------------------------------------------------
# top view
# ----------------------------------------------------------------------------------------


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _topview_geometry(obj: Any, k: int) -> dict[str, Any]:
    if isinstance(obj, RunResult):
        K = obj.K
        if not -K <= k < K:
            raise IndexError(f"sample k = {k} out of range for a run of K = {K} samples")
        theta = float(np.asarray(obj.theta)[k])
        p_C = np.asarray(obj.p_C, dtype=float)[k]
        contacts = np.asarray(obj.contacts, dtype=float)[k]
        return {
            "outline": p_C + np.asarray(obj.outline_body, float) @ _rot(theta).T,
            "contacts": contacts,
            "p_C": p_C,
            "theta": theta,
            "edges": np.asarray(obj.edges, dtype=int).reshape(-1, 2),
            "t": float(np.asarray(obj.t)[k]),
        }

    def get(name: str) -> Any:
        if isinstance(obj, Mapping):
            return obj.get(name)
        return getattr(obj, name, None)

    outline_body, contacts_body = get("outline_body"), get("contacts_body")
    if outline_body is None or contacts_body is None:
        raise ValueError(
            "plot_topview needs a RunResult or a geometry with 'outline_body' and "
            "'contacts_body' (and optionally 'edges', 'p_C', 'theta')"
        )
    p_C = np.zeros(2) if get("p_C") is None else np.asarray(get("p_C"), dtype=float)
    if p_C.ndim == 2:
        p_C = p_C[k]
    theta = np.asarray(0.0 if get("theta") is None else get("theta"), dtype=float)
    theta = float(theta[k] if theta.ndim == 1 else theta)
    rot = _rot(theta)
    contacts = get("contacts")
    if contacts is not None:
        contacts = np.asarray(contacts, dtype=float)
        contacts = contacts[k] if contacts.ndim == 3 else contacts
    else:
        contacts = p_C + np.asarray(contacts_body, dtype=float) @ rot.T
    edges = get("edges")
    edges = np.zeros((0, 2), int) if edges is None else np.asarray(edges, int).reshape(-1, 2)
    return {
        "outline": p_C + np.asarray(outline_body, dtype=float) @ rot.T,
        "contacts": contacts,
        "p_C": p_C,
        "theta": theta,
        "edges": edges,
        "t": None,
    }


def draw_topview(ax: Axes, run_or_geometry: Any, *, k: int = 0, legend: bool = True) -> Axes:
    """Draw the top view at sample ``k`` on ``ax``: load outline, CoM C (+), contacts'
    centroid G (x), contacts labelled 1..n, communication edges between contacts, body
    x-axis; equal aspect, metres. ``run_or_geometry``: a :class:`RunResult`, or a mapping /
    object with ``outline_body``, ``contacts_body`` and optionally ``edges``, ``p_C``,
    ``theta``, ``contacts`` (arrays over time are indexed by ``k``)."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    g = _topview_geometry(run_or_geometry, k)
    outline, contacts, p_C, edges = g["outline"], g["contacts"], g["p_C"], g["edges"]
    n = contacts.shape[0]
    colors = _robot_colors(n)
    p_G = contacts.mean(axis=0)

    ax.add_patch(
        Polygon(outline, closed=True, facecolor="0.92", edgecolor="0.15", lw=0.9, zorder=1)
    )
    handles = [Polygon([[0, 0]], facecolor="0.92", edgecolor="0.15", lw=0.9, label="load")]
    if edges.shape[0]:
        segments = np.stack([contacts[edges[:, 0]], contacts[edges[:, 1]]], axis=1)
        ax.add_collection(
            LineCollection(segments, colors="C0", linestyles="--", linewidths=0.8, zorder=2),
            autolim=False,
        )
        handles.append(
            Line2D([], [], color="C0", linestyle="--", linewidth=0.8, label="comm. link")
        )
    ax.scatter(
        contacts[:, 0], contacts[:, 1], s=24, c=colors, edgecolors="k", linewidths=0.4, zorder=4
    )
    handles.append(
        Line2D(
            [], [], marker="o", linestyle="none", color="0.5", mec="k", mew=0.4, label="contacts"
        )
    )
    for i, (x, y) in enumerate(contacts):
        ax.annotate(
            str(i + 1), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=7, zorder=5
        )
    ax.plot(*p_C, marker="+", ms=9, mew=1.2, color="k", linestyle="none", zorder=5)
    ax.plot(*p_G, marker="x", ms=6, mew=1.0, color="C3", linestyle="none", zorder=5)
    handles += [
        Line2D([], [], marker="+", ms=9, mew=1.2, color="k", linestyle="none", label="C (CoM)"),
        Line2D(
            [], [], marker="x", ms=6, mew=1.0, color="C3", linestyle="none", label="G (centroid)"
        ),
    ]

    pts = np.vstack([outline, contacts, p_C[None], p_G[None]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = max(float((hi - lo).max()), 1e-3)
    axis_len = 0.12 * span
    tip = p_C + axis_len * _rot(g["theta"])[:, 0]
    ax.annotate(
        "",
        xy=tip,
        xytext=p_C,
        arrowprops={"arrowstyle": "-|>", "lw": 0.7, "color": "0.3", "mutation_scale": 7},
        zorder=4,
    )
    pad = 0.12 * span
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(r"$x$ [m]")
    ax.set_ylabel(r"$y$ [m]")
    if g["t"] is not None:
        ax.set_title(rf"$t$ = {g['t']:.2f} s")
    if legend:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return ax


def topview_figure(run_or_geometry: Any, *, k: int = 0) -> Figure:
    """Figure of :func:`plot_topview`."""
    g = _topview_geometry(run_or_geometry, k)
    pts = np.vstack([g["outline"], g["contacts"]])
    extent = np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-3)
    aspect = float(np.clip(extent[1] / extent[0], 0.3, 2.0))
    with _style():
        fig = _new_figure(5.0, 0.9 + 3.4 * aspect, right=1.3, top=0.3)
        draw_topview(fig.subplots(), run_or_geometry, k=k)
    return fig


def plot_topview(
    run_or_geometry: Any,
    path_stem: str | os.PathLike,
    formats: tuple[str, ...] = ("png", "pdf"),
    *,
    k: int = 0,
) -> list[Path]:
    """Top view at sample ``k`` (see :func:`draw_topview`); writes ``.png`` and ``.pdf``,
    returns both paths."""
    with _style():
        return _save(topview_figure(run_or_geometry, k=k), path_stem, formats)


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
    colors = _robot_colors(n)
    truth_style = {"color": "k", "linestyle": "--", "linewidth": 0.9}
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

    with _style():
        fig = _new_figure(4.6, 0.3 + 1.15 * len(panels), left=0.72, rows=len(panels))
        axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0])
        for ax, (ylabel, series, truth, log) in zip(axes, panels, strict=True):
            _shade_phases(ax, t, run.phase)
            if log:
                series = _log_axis(ax, series)
            for i in range(n):
                _line(ax, t, series[:, i], color=colors[i])
            if truth is not None:
                _line(ax, t, truth, **truth_style)
            _mark_control(ax, run)
            ax.set_ylabel(ylabel)
        extra = [Line2D([], [], label="truth", **truth_style)]
        _robot_legend(axes[0], n, colors, extra, loc="best")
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
    with _style():
        return _save(estimates_figure(run), path_stem, formats)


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
    with _style():
        from matplotlib.ticker import MaxNLocator

        fig = _new_figure(5.2, 5.6, left=0.85, top=0.1, hgap=0.3, wgap=0.55, rows=4, cols=3)
        gs = fig.add_gridspec(4, 3, height_ratios=(1.3, 1.0, 1.0, 1.0))
        ax0 = fig.add_subplot(gs[0, :])
        _shade_phases(ax0, t, run.phase)
        _line(ax0, t, _log_axis(ax0, dist), color="0.1", label=r"$\|\hat{G} - I_3\|_2$")
        _mark_control(ax0, run, label=True)
        ax0.set_ylabel(r"$\|\hat{G} - I_3\|$")
        ax0.legend(loc="upper right")
        for a in range(3):
            for b in range(3):
                ax = fig.add_subplot(gs[1 + a, b], sharex=ax0)
                ideal = 1.0 if a == b else 0.0
                y = G[:, a, b]
                _line(ax, t, y, color=f"C{3 * a + b}", linewidth=1.1, zorder=3)
                ax.axhline(ideal, color="0.45", linestyle="--", linewidth=0.7, zorder=1)
                _mark_control(ax, run)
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
    with _style():
        return _save(g_hat_figure(run), path_stem, formats)


# ----------------------------------------------------------------------------------------
# everything
# ----------------------------------------------------------------------------------------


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
    run = _as_run(run)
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
        pool.shutdown(wait=True, cancel_futures=True)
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

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    armed = False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        armed = False
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(1)
    if not armed:

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()


def _expected_paths(work: list[tuple[Callable[..., list[Path]], tuple]]) -> list[Path]:
    paths = []
    for _fn, args in work:
        formats = args[2] if len(args) > 2 else ("png", "pdf")
        paths += [Path(f"{_stem(args[1])}.{f}") for f in formats]
    return paths
