"""The ``--view whole`` animation renderer: the whole trajectory in view, drawn by
matplotlib (Agg canvas, no pyplot) and blitted.

Each frame shows, on the left, the top view of the load at time ``t`` (outline moving and
turning, CoM C ``+``, contacts' centroid G ``x``, every robot at its contact point labelled
1..n with its force as an arrow on a fixed scale with a key, the communication edges and the
trace of C) and, on the right, ``||e||`` (log axis) and the estimation phase over the whole
window with a moving time cursor (:func:`coopmanip.viz.frames.draw_side_panels`). The title
reads ``t = 12.34 s - phase: ...``. The visual vocabulary is the one of
:func:`coopmanip.viz.topview.draw_topview`, in the same paper style. The static parts
(axes, curves, legends) are drawn once; per frame only the moving artists are updated and
blitted. Frame times and the drawn state: :mod:`coopmanip.viz.frames`.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.model.geometry import rot
from coopmanip.results import RunResult
from coopmanip.viz.frames import (
    RunFrames,
    draw_side_panels,
    nice_value,
)
from coopmanip.viz.style import LOG_FLOOR, MAX_POINTS, paper_style, robot_colors

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["DEFAULT_SIZE", "FrameRenderer", "render_frame"]

DEFAULT_SIZE = (960, 540)  #: frame size in pixels (width, height); even, for H.264
#: the window's largest force is drawn this long (x load size), and at least this long
#: (x the extent of the trajectory) when the load travels far
_FORCE_ARROW_FRACTION = 0.3
_FORCE_ARROW_MIN_VIEW = 0.1

# same look as coopmanip.viz.topview.draw_topview
_LOAD_STYLE: dict[str, Any] = {"facecolor": "0.92", "edgecolor": "0.15", "linewidth": 0.9}
_EDGE_STYLE: dict[str, Any] = {"color": "C0", "linestyle": "--", "linewidth": 0.8}
_C_STYLE: dict[str, Any] = {"marker": "+", "ms": 9, "mew": 1.2, "color": "k", "linestyle": "none"}
_G_STYLE: dict[str, Any] = {"marker": "x", "ms": 6, "mew": 1.0, "color": "C3", "linestyle": "none"}
_TRACE_STYLE: dict[str, Any] = {"color": "0.45", "linewidth": 0.8, "alpha": 0.9}
_CURSOR_STYLE: dict[str, Any] = {"color": "C3", "linewidth": 0.9}


class FrameRenderer(RunFrames):
    """Renders frames of a run; build once, then :meth:`render` frame after frame.

    ``run``: a :class:`RunResult` or a run directory. The window ``[t_from, t_to]``
    (default: the whole run) fixes the axis limits (covering the outline over the whole
    window), the force scale (from the largest force in the window) and the side panels;
    ``fps`` and ``speed`` fix :attr:`times` (see :func:`frame_times`). ``size`` is the
    frame size in pixels (width, height), default :data:`DEFAULT_SIZE`, at least 64 x 64;
    the layout scales with the width.

    :attr:`artists` maps names (``load``, ``trace``, ``edges``, ``body_axis``, ``forces``,
    ``contacts``, ``C``, ``G``, ``labels``, ``e_cursor``, ``e_dot``, ``phase_cursor``,
    ``title``) to the matplotlib artists that move; they may be restyled (e.g. hidden)
    before rendering. :meth:`world_to_pixel` maps world points to image coordinates.
    """

    default_size = DEFAULT_SIZE
    min_size = (64, 64)

    # -- figure ----------------------------------------------------------------------------

    def _build(self, width: int, height: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        # +0.01 px: Agg truncates the figure size to whole pixels
        fig = Figure(figsize=((width + 0.01) / self.dpi, (height + 0.01) / self.dpi), dpi=self.dpi)
        fig.set_layout_engine("constrained")
        self.figure = fig
        self.canvas = FigureCanvasAgg(fig)
        gs = fig.add_gridspec(2, 2, width_ratios=(1.55, 1.0), height_ratios=(1.0, 0.8))
        ax = fig.add_subplot(gs[:, 0])
        ax_e = fig.add_subplot(gs[0, 1])
        ax_p = fig.add_subplot(gs[1, 1], sharex=ax_e)
        self.ax_top, self.ax_e, self.ax_phase = ax, ax_e, ax_p
        arrow_len = self._set_limits(ax)
        self._set_force_scale(arrow_len)
        a = self._add_moving_artists(ax)
        self._add_legend(ax)
        draw_side_panels(ax_e, ax_p, self, MAX_POINTS)
        a["e_cursor"] = ax_e.axvline(self.times[0], zorder=6, **_CURSOR_STYLE)
        (a["e_dot"],) = ax_e.plot([], [], "o", ms=3.5, color="C3", zorder=6)
        a["phase_cursor"] = ax_p.axvline(self.times[0], zorder=6, **_CURSOR_STYLE)
        # title, set before the first draw, so the layout reserves its height
        a["title"] = fig.suptitle(self._title(self.t_to, self._i1), fontsize=9)
        self.artists = a
        self._animated: list[Any] = [
            a["load"],
            a["trace"],
            a["edges"],
            a["body_axis"],
            a["forces"],
            a["contacts"],
            *a["labels"],
            a["C"],
            a["G"],
            a["e_cursor"],
            a["e_dot"],
            a["phase_cursor"],
            a["title"],
        ]
        for artist in self._animated:
            artist.set_animated(True)
        self._background: Any = None
        self.size = (width, height)

    def _set_limits(self, ax: Axes) -> float:
        """Limits covering the outline (and contacts) over the whole window; returns the
        length (m) the window's largest force is drawn with."""
        idx = self.window_samples()
        outlines = self.window_outlines(idx)
        pts = np.vstack([outlines.reshape(-1, 2), self._contacts[idx].reshape(-1, 2)])
        body_extent = self._outline_body.max(axis=0) - self._outline_body.min(axis=0)
        size = max(float(body_extent.max()), 1e-3)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        view = max(float((hi - lo).max()), size)
        arrow_len = max(_FORCE_ARROW_FRACTION * size, _FORCE_ARROW_MIN_VIEW * view)
        pad = arrow_len + 0.05 * view
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(r"$x$ [m]")
        ax.set_ylabel(r"$y$ [m]")
        return arrow_len

    def _set_force_scale(self, arrow_len: float) -> None:
        fnorm = np.linalg.norm(self._forces[self._i0 : self._i1 + 1], axis=-1)
        fmax = float(np.nanmax(fnorm)) if fnorm.size else 0.0
        fmax = fmax if math.isfinite(fmax) and fmax > 0 else 1.0
        self.force_scale = fmax / arrow_len  #: N per metre of arrow
        self.force_key = nice_value(fmax)  #: N, length of the key arrow

    def _add_moving_artists(self, ax: Axes) -> dict[str, Any]:
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Polygon

        colors = robot_colors(self.n)
        s0 = self.state(self.times[0])
        a: dict[str, Any] = {}
        a["load"] = ax.add_patch(Polygon(s0["outline"], closed=True, zorder=1, **_LOAD_STYLE))
        (a["trace"],) = ax.plot([], [], zorder=1.5, **_TRACE_STYLE)
        a["edges"] = ax.add_collection(
            LineCollection(list(self._edge_segments(s0["contacts"])), zorder=2, **_edge_kwargs()),
            autolim=False,
        )
        (a["body_axis"],) = ax.plot([], [], color="0.3", linewidth=0.9, zorder=3)
        c = s0["contacts"]
        f = s0["forces"]
        a["forces"] = ax.quiver(
            c[:, 0],
            c[:, 1],
            f[:, 0],
            f[:, 1],
            color=colors,
            angles="xy",
            scale_units="xy",
            scale=self.force_scale,
            pivot="tail",
            width=0.0035,
            headwidth=4.0,
            headlength=4.5,
            headaxislength=4.0,
            zorder=3.5,
        )
        a["contacts"] = ax.scatter(
            c[:, 0], c[:, 1], s=24, c=colors, edgecolors="k", linewidths=0.4, zorder=4
        )
        a["labels"] = [
            ax.annotate(
                str(k + 1), c[k], xytext=(3, 3), textcoords="offset points", fontsize=7, zorder=5
            )
            for k in range(self.n)
        ]
        (a["C"],) = ax.plot([], [], zorder=5, **_C_STYLE)
        (a["G"],) = ax.plot([], [], zorder=5, **_G_STYLE)
        key = ax.quiverkey(
            a["forces"],
            X=0.80,
            Y=0.04,
            U=self.force_key,
            label=f"{self.force_key:g} N",
            labelpos="E",
            coordinates="axes",
            color="0.2",
            fontproperties={"size": 7},
        )
        key.set_zorder(6)
        return a

    def _add_legend(self, ax: Axes) -> None:
        from matplotlib.lines import Line2D
        from matplotlib.patches import Polygon

        handles = [
            Polygon([[0, 0]], label="load", **_LOAD_STYLE),
            Line2D([], [], label="trace of C", **_TRACE_STYLE),
            Line2D(
                [],
                [],
                marker="o",
                linestyle="none",
                color="0.5",
                mec="k",
                mew=0.4,
                label="robots (contacts)",
            ),
            Line2D(
                [],
                [],
                marker=r"$\rightarrow$",
                linestyle="none",
                color="0.3",
                ms=9,
                label="force (scaled)",
            ),
            Line2D([], [], label="C (CoM)", **_C_STYLE),
            Line2D([], [], label="G (centroid)", **_G_STYLE),
        ]
        if self._edges.shape[0]:
            handles.insert(2, Line2D([], [], label="comm. link", **_EDGE_STYLE))
        ax.legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.09),
            ncol=4,
            borderaxespad=0.0,
        )

    def _edge_segments(self, contacts: np.ndarray) -> np.ndarray:
        e = self._edges
        if not e.shape[0]:
            return np.zeros((0, 2, 2))
        return np.stack([contacts[e[:, 0]], contacts[e[:, 1]]], axis=1)

    def prepare(self) -> None:
        """Lay out and draw the static background once (fixes :attr:`size`)."""
        if self._background is not None:
            return
        with paper_style():
            self.canvas.draw()  # layout; the top view's box shrinks to the equal aspect
            self._fill_box()  # widen the limits to the box the layout offered instead
            self.canvas.draw()  # draws everything but the moving artists
        w, h = self.canvas.get_width_height()
        self.size = (int(w), int(h))
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)

    def _fill_box(self) -> None:
        """Widen one of the top view's limits so that, with equal aspect, the axes fill the
        box the layout gave them (limits only grow: the whole trajectory stays in view)."""
        ax = self.ax_top
        box = ax.get_position(original=True)
        w_px = box.width * self.figure.bbox.width
        h_px = box.height * self.figure.bbox.height
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        sx, sy = x1 - x0, y1 - y0
        if not (w_px > 0 and h_px > 0 and sx > 0 and sy > 0):
            return
        want = h_px / w_px
        if sy / sx < want:
            yc, half = 0.5 * (y0 + y1), 0.5 * sx * want
            ax.set_ylim(yc - half, yc + half)
        else:
            xc, half = 0.5 * (x0 + x1), 0.5 * sy / want
            ax.set_xlim(xc - half, xc + half)

    # -- per frame -------------------------------------------------------------------------

    def _update(self, s: dict[str, Any]) -> None:
        a = self.artists
        a["load"].set_xy(s["outline"])
        i = s["i"]
        lo = self._i0
        stop = max(min(i, self._i1), lo)
        tr = self._p_C[lo : stop + 1 : self._trace_stride]
        tr = np.vstack([tr, s["p_C"][None]])
        a["trace"].set_data(tr[:, 0], tr[:, 1])
        c = s["contacts"]
        a["edges"].set_segments(self._edge_segments(c))
        span = self._outline_body.max(axis=0) - self._outline_body.min(axis=0)
        tip = s["p_C"] + 0.12 * float(span.max()) * rot(s["theta"], np.array([1.0, 0.0]))
        a["body_axis"].set_data([s["p_C"][0], tip[0]], [s["p_C"][1], tip[1]])
        a["forces"].set_offsets(c)
        f = np.nan_to_num(s["forces"])
        a["forces"].set_UVC(f[:, 0], f[:, 1])
        a["contacts"].set_offsets(c)
        for k, label in enumerate(a["labels"]):
            label.xy = (float(c[k, 0]), float(c[k, 1]))
        a["C"].set_data([s["p_C"][0]], [s["p_C"][1]])
        g = c.mean(axis=0)
        a["G"].set_data([g[0]], [g[1]])
        t = s["t"]
        a["e_cursor"].set_xdata([t, t])
        a["phase_cursor"].set_xdata([t, t])
        a["e_dot"].set_data([t], [max(s["e_norm"], LOG_FLOOR)])
        a["title"].set_text(self._title(t, i))

    def _draw(self, s: dict[str, Any]) -> np.ndarray:
        self.prepare()
        self._update(s)
        canvas = self.canvas
        canvas.restore_region(self._background)
        with paper_style():  # (the title's fonts: matplotlib picks them when it draws)
            for artist in self._animated:
                if artist.get_visible():
                    self.figure.draw_artist(artist)
        buf = np.asarray(canvas.buffer_rgba())
        return np.ascontiguousarray(buf[..., :3])

    def world_to_pixel(self, xy: Any) -> np.ndarray:
        """Image coordinates ``(px, py)`` (x to the right, y down, in pixels; pixel
        ``(col, row)`` covers ``[col, col+1) x [row, row+1)``) of world points ``xy``
        (shape ``(2,)`` or ``(..., 2)``, metres) in the top view."""
        self.prepare()
        pts = np.asarray(xy, dtype=float)
        disp = self.ax_top.transData.transform(pts.reshape(-1, 2))
        out = np.column_stack([disp[:, 0], self.size[1] - disp[:, 1]])
        return out.reshape(pts.shape)


def render_frame(
    run: RunResult | str | os.PathLike,
    t: float | None = None,
    *,
    k: int | None = None,
    **options: Any,
) -> np.ndarray:
    """One frame of the whole-run animation, at time ``t`` (s, interpolated) or at logged
    sample ``k`` (exact); default: the first sample. ``options`` go to
    :class:`FrameRenderer` (``t_from``, ``t_to``, ``size``, ...). Returns ``(H, W, 3)``
    uint8."""
    if t is not None and k is not None:
        raise ValueError("render_frame: give t or k, not both")
    renderer = FrameRenderer(run, **options)
    if k is not None:
        return renderer.render_sample(k)
    return renderer.render_time(renderer.t_from if t is None else float(t))


def _edge_kwargs() -> dict[str, Any]:
    return {
        "colors": _EDGE_STYLE["color"],
        "linestyles": _EDGE_STYLE["linestyle"],
        "linewidths": _EDGE_STYLE["linewidth"],
    }
