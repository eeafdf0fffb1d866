"""The look shared by every figure and animation of a run: the paper style, fixed-layout
figures, atomic saving, robot colours, min/max decimation and the common axes decorations
(control start, shaded phases, robot legend, log axis).

matplotlib is imported inside the functions only, so importing this module stays fast.
Times are in s; ``t`` arrays are the run's sample times ``(K,)``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.results import RunResult, load_run

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "CONTROL_STYLE",
    "DPI",
    "LEGEND_MAX",
    "LOG_FLOOR",
    "MAX_POINTS",
    "PAPER_STYLE",
    "PHASE_COLORS",
    "REF_STYLE",
    "agg_canvas",
    "as_run",
    "decimate",
    "figure_stem",
    "line",
    "log_axis",
    "mark_control",
    "new_figure",
    "paper_style",
    "robot_colors",
    "robot_legend",
    "save_figure",
    "shade_phases",
    "time_window",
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

DPI = 150  #: resolution of saved PNG figures
MAX_POINTS = 1200  #: points per drawn series after min/max decimation
LOG_FLOOR = 1e-8  #: log axes clip values to this floor
LEGEND_MAX = 10  #: a robot legend lists robots one by one up to this many entries
PHASE_COLORS = ("#e6e6e6", "#d3e4f3", "#f7e0c8", "#dcefd3", "#eadcf0", "#f3f0c6")
REF_STYLE: dict[str, Any] = {"linestyle": "--", "linewidth": 0.9, "alpha": 0.9}
CONTROL_STYLE: dict[str, Any] = {"color": "0.35", "linestyle": "-.", "linewidth": 0.7}


#: rcParams a figure does not draw with, which :func:`paper_style` leaves as they are
NOT_DRAWING = ("backend", "backend_fallback", "interactive", "toolbar")
#: matplotlib's default rcParams but :data:`NOT_DRAWING` (made on first use)
_DEFAULTS: dict[str, Any] = {}


@contextmanager
def paper_style() -> Iterator[None]:
    """Apply matplotlib's default rcParams and :data:`PAPER_STYLE` on top while the block
    runs: the figures look the same whatever a ``matplotlibrc`` or the caller's code has
    set (``text.usetex``, colours, sizes). The rcParams are restored afterwards."""
    import matplotlib

    rc: Any = matplotlib.rcParams
    if not _DEFAULTS:
        for k, v in dict.items(matplotlib.rcParamsDefault):  # (no backend resolution)
            if k not in NOT_DRAWING:
                _DEFAULTS[k] = v
    saved = dict(dict.items(rc))  # (past RcParams.__getitem__, which resolves the backend)
    for key in NOT_DRAWING:  # (a backend chosen inside the block stays, as in rc_context)
        del saved[key]
    try:
        # (the defaults are validated already; the style's values are validated here)
        dict.update(rc, _DEFAULTS)
        rc.update(PAPER_STYLE)
        yield
    finally:
        dict.update(rc, saved)


def new_figure(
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
    drawing the figure. ``rows``/``cols``: the subplot grid the gaps are meant for. It is a
    :class:`~coopmanip.viz.styled.StyledFigure`: it draws in the paper style wherever
    it is drawn or saved."""
    from coopmanip.viz.styled import StyledFigure

    fig = StyledFigure(figsize=(width, height), layout="none")  # type: ignore[arg-type]  # "none" is valid
    agg_canvas(fig)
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


#: the class of :func:`agg_canvas` (made when first needed: matplotlib is imported then)
_CANVAS: Any = None
#: the mathtext parsers the renderers of an :func:`agg_canvas` share, one per font context
#: (:func:`_font_context`)
_PARSERS: dict[tuple, Any] = {}
#: the rcParams a parsed label depends on beyond its own ``FontProperties`` (made on first
#: use): a text's properties name a generic family ("serif"), which ``font.serif`` resolves
#: when it is drawn, and the math font settings are read when it is parsed
_FONT_KEYS: tuple[str, ...] = ()


def _font_context() -> tuple:
    """The current values of :data:`_FONT_KEYS`, hashable (read past ``RcParams``' own
    look-up, which is slower and adds nothing for these keys)."""
    import matplotlib

    global _FONT_KEYS
    rc: Any = matplotlib.rcParams
    if not _FONT_KEYS:
        prefixes = ("font.", "mathtext.", "text.")
        _FONT_KEYS = tuple(sorted(k for k in rc if k.startswith(prefixes) and k != "text.color"))
    values = [dict.__getitem__(rc, k) for k in _FONT_KEYS]
    return tuple(tuple(v) if isinstance(v, list) else v for v in values)


class _SharedParser:
    """Stands in for an Agg renderer's mathtext parser: each parse goes to the parser
    :data:`_PARSERS` holds for the font settings in force at that moment (the renderer's
    own parser becomes that parser if there is none yet)."""

    def __init__(self, own: Any) -> None:
        self.own = own

    def parse(self, s: str, dpi: float = 72, prop: Any = None, **kwargs: Any) -> Any:
        parser = _PARSERS.setdefault(_font_context(), self.own)
        return parser.parse(s, dpi, prop, **kwargs)


def agg_canvas(fig: Figure) -> Any:
    """Attach to ``fig`` (and return) an Agg canvas whose renderers share mathtext parsers.
    matplotlib caches parsed mathtext (``$...$`` labels and log tick labels) per parser,
    and every Agg renderer has a parser of its own, so without this each figure parses
    every label again (paper-n10's twist figure: 17 parses, about a third of its drawing
    time). Shared, a label parsed once in a process, or in the process it was forked from,
    is found in the cache by every later figure drawn under the same font settings. The
    parse cache is keyed by the text and its ``FontProperties`` only, so labels parsed
    under different font rcParams (a figure built in :func:`paper_style` but drawn outside
    it draws its generic "serif" in another font) go to different parsers: a figure's
    pixels do not depend on what the process drew before. :func:`new_figure` attaches
    one; PNGs are drawn by it and PDFs by matplotlib's PDF canvas."""
    global _CANVAS
    if _CANVAS is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        class SharedParserCanvas(FigureCanvasAgg):  # type: ignore[misc]
            def get_renderer(self) -> Any:
                renderer = super().get_renderer()
                if not isinstance(renderer.mathtext_parser, _SharedParser):
                    renderer.mathtext_parser = _SharedParser(renderer.mathtext_parser)
                return renderer

        _CANVAS = SharedParserCanvas
    return _CANVAS(fig)


def figure_stem(path_stem: str | os.PathLike) -> Path:
    """``path_stem`` without a ``.png``/``.pdf`` suffix."""
    stem = Path(path_stem)
    if stem.suffix.lower() in (".png", ".pdf"):
        stem = stem.with_suffix("")
    return stem


def save_figure(
    fig: Figure,
    path_stem: str | os.PathLike,
    formats: tuple[str, ...] = ("png", "pdf"),
    *,
    dpi: float = DPI,
) -> list[Path]:
    """Write ``fig`` as ``<stem>.<fmt>`` for each format (PNG at ``dpi``, default
    :data:`DPI`) through a temporary sibling file; return the written paths.

    A Ctrl-C or SIGTERM that arrives while a file is drawn and written is delivered once it
    is written (in the main thread): raised inside matplotlib's drawing, the interrupt can
    surface as one of matplotlib's errors (``ValueError: Invalid bounding box``) instead."""
    from coopmanip import signals

    stem = figure_stem(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [Path(f"{stem}.{fmt}") for fmt in formats]
    for p in paths:
        # through a temporary sibling: an interrupted save never leaves a partial figure
        tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
        try:
            with signals.deferred():
                if p.suffix == ".png":  # zlib level 3: a quarter of the default's time
                    fig.savefig(tmp, format="png", dpi=dpi, pil_kwargs={"compress_level": 3})
                else:
                    fig.savefig(tmp, format=p.suffix[1:])
                os.replace(tmp, p)
        finally:
            if tmp.exists():
                tmp.unlink()
    return paths


def robot_colors(n: int) -> list[Any]:
    """One colour per robot: tab10 up to 10 robots, else samples of viridis."""
    import matplotlib

    if n <= 10:
        cmap = matplotlib.colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(v) for v in np.linspace(0.0, 0.92, n)]


def time_window(t: np.ndarray, t_from: float, t_to: float) -> slice:
    """Samples in [t_from, t_to], plus one on each side so lines reach the borders."""
    i0 = int(np.searchsorted(t, t_from, side="left"))
    i1 = int(np.searchsorted(t, t_to, side="right"))
    return slice(max(i0 - 1, 0), min(i1 + 1, t.shape[0]))


def decimate(
    t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
) -> tuple[np.ndarray, np.ndarray]:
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


def line(ax: Axes, t: np.ndarray, y: np.ndarray, **kwargs: Any) -> Any:
    """Plot ``y(t)`` decimated by :func:`decimate`; return the line."""
    td, yd = decimate(t, y)
    return ax.plot(td, yd, **kwargs)[0]


def mark_control(ax: Axes, run: RunResult, *, label: bool = False) -> None:
    """A vertical line at the run's control start (if any)."""
    tc = run.control_start
    if tc is not None:
        ax.axvline(tc, label="control start" if label else None, zorder=1.5, **CONTROL_STYLE)


def shade_phases(ax: Axes, t: np.ndarray, phase: np.ndarray | None) -> list[Any]:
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
        color = PHASE_COLORS[j % len(PHASE_COLORS)]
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


def robot_legend(ax: Axes, n: int, colors: list[Any], extra: list[Any], **kwargs: Any) -> None:
    """Legend with one entry per robot if it fits in ``LEGEND_MAX`` entries with ``extra``,
    else ``extra`` plus a note that colours are robots."""
    from matplotlib.lines import Line2D

    if n + len(extra) <= LEGEND_MAX:
        handles = [Line2D([], [], color=colors[i], label=f"robot {i + 1}") for i in range(n)]
    else:
        handles = [Line2D([], [], linestyle="none", label=f"colours: robots 1-{n}")]
    handles = handles + extra
    ncol = 1 if len(handles) <= 3 else min(4, math.ceil(len(handles) / 3))
    ax.legend(handles=handles, ncol=ncol, **kwargs)


def log_axis(ax: Axes, y: np.ndarray) -> np.ndarray:
    """Clip to the floor and use a log axis if there is anything to show."""
    y = np.maximum(np.asarray(y, dtype=float), LOG_FLOOR)
    if np.isfinite(y).any():
        ax.set_yscale("log")
    return y


def as_run(run: RunResult | str | os.PathLike) -> RunResult:
    """``run`` itself, or the run read from the directory ``run``."""
    return run if isinstance(run, RunResult) else load_run(run)
