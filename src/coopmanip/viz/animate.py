"""Animation of a run (the paper's "accompanying video"): ``coopmanip animate DIR``.

This module holds the frame renderer (:class:`FrameRenderer`, :func:`render_frame`), the
frame times and phase labels, and the entry point :func:`animate_run`; the GIF and MP4
writers are in :mod:`coopmanip.video`.

Each frame shows, on the left, the top view of the load at time ``t`` (outline moving and
turning, CoM C ``+``, contacts' centroid G ``x``, every robot at its contact point labelled
1..n with its force as an arrow on a fixed scale with a key, the communication edges and the
trace of C) and, on the right, ``||e||`` (log axis) and the estimation phase over the whole
window with a moving time cursor. The title reads ``t = 12.34 s - phase: ...``. The visual
vocabulary is the one of :func:`coopmanip.plots.draw_topview`, in the same paper style.

Frame times
    For a window ``[t_from, t_to]`` of duration ``D``, ``fps`` frames per second of video and
    ``speed`` seconds of run per second of video, the animation has exactly
    ``N = floor(D * fps / speed)`` frames (``floor`` with a 1e-9 relative tolerance, so
    5 s x 25 fps / 1 = 125 frames), at ``t_k = t_from + k * speed / fps``,
    ``k = 0 .. N - 1``: the video lasts ``N / fps = D / speed`` seconds, frame ``k`` being on
    screen for the run time ``[t_k, t_k + speed / fps)`` like any video of a process. The
    pose (``p_C``, ``theta``, ``contacts``) is linearly interpolated between logged samples;
    forces, ``||e||`` and the phase are those of the last sample at or before ``t_k`` (forces
    are applied from ``t[k]`` to the next step). Long runs are thus subsampled to the
    requested fps and speed; nothing is rendered that is not shown.

Views
    ``follow`` (default): :class:`coopmanip.viz.follow.FollowRenderer`, a camera centred
    on the load with an overview inset, drawn by a raster renderer. ``whole``:
    :class:`FrameRenderer` below, the whole trajectory in view (matplotlib, blitted).

Output
    MP4 (H.264) through the ffmpeg binary of the ``imageio-ffmpeg`` wheel, or a GIF when
    ``-o`` ends with ``.gif``; the writers are in :mod:`coopmanip.video` (streaming: no
    more than two frames in memory; the output is written to a temporary sibling file and
    renamed when complete).

Rendering uses :class:`matplotlib.figure.Figure` with the Agg canvas directly (no pyplot):
the static parts (axes, curves of ``||e||`` and of the phase, legends) are drawn once; per
frame only the moving artists are updated and blitted.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import CoopmanipError
from coopmanip.plots import (
    LOG_FLOOR,
    _decimate,
    _log_axis,
    _mark_control,
    _robot_colors,
    _rot,
    _shade_phases,
    _style,
)
from coopmanip.results import RunResult, load_run

# the writers; _GifStream and _gif_delays are re-exported (the tests use them from here)
from coopmanip.video import _gif_delays as _gif_delays
from coopmanip.video import _GifStream as _GifStream
from coopmanip.video import _write_gif, _write_mp4

__all__ = [
    "AnimationError",
    "AnimationInfo",
    "FrameRenderer",
    "animate_run",
    "frame_times",
    "phase_label",
    "PHASE_DONE",
    "render_frame",
    "DEFAULT_FPS",
    "DEFAULT_SIZE",
    "MAX_DEFAULT_VIDEO_S",
    "default_speed",
    "GIF_MAX_FPS",
]

DEFAULT_FPS = 25.0
DEFAULT_SIZE = (960, 540)  #: frame size in pixels (width, height); even, for H.264
#: the layout is designed for a figure this wide (inches); any frame size is this design
#: rendered at dpi = width / 9.6 (a 480 px wide frame is the same picture, smaller)
DESIGN_WIDTH_IN = 9.6
#: GIF delays are in 1/100 s and most viewers slow down delays below 2/100 s
GIF_MAX_FPS = 50.0
_TRACE_MAX_POINTS = 4000
#: the window's largest force is drawn this long (x load size), and at least this long
#: (x the extent of the trajectory) when the load travels far
_FORCE_ARROW_FRACTION = 0.3
_FORCE_ARROW_MIN_VIEW = 0.1
_EPS = 1e-9

# same look as coopmanip.plots.draw_topview
_LOAD_STYLE = {"facecolor": "0.92", "edgecolor": "0.15", "linewidth": 0.9}
_EDGE_STYLE = {"color": "C0", "linestyle": "--", "linewidth": 0.8}
_C_STYLE = {"marker": "+", "ms": 9, "mew": 1.2, "color": "k", "linestyle": "none"}
_G_STYLE = {"marker": "x", "ms": 6, "mew": 1.0, "color": "C3", "linestyle": "none"}
_TRACE_STYLE = {"color": "0.45", "linewidth": 0.8, "alpha": 0.9}
_CURSOR_STYLE = {"color": "C3", "linewidth": 0.9}


class AnimationError(CoopmanipError):
    """A bad animation option (fps, speed, window, output) or a failed video writer.
    The message names the option and the allowed range."""


@dataclass(frozen=True)
class AnimationInfo:
    """What :func:`animate_run` wrote."""

    path: Path  #: the written file (``.mp4`` or ``.gif``)
    format: str  #: ``"mp4"`` or ``"gif"``
    n_frames: int
    reason: str  #: why this format was chosen (one line)
    fps: float = DEFAULT_FPS
    size: tuple[int, int] = DEFAULT_SIZE  #: (width, height) in pixels

    @property
    def duration(self) -> float:
        """Length of the video, s."""
        return self.n_frames / self.fps


# ----------------------------------------------------------------------------------------
# options
# ----------------------------------------------------------------------------------------


def _as_run(run_or_dir: RunResult | str | os.PathLike) -> RunResult:
    return run_or_dir if isinstance(run_or_dir, RunResult) else load_run(run_or_dir)


def _check_positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise AnimationError(f"{name} must be a number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise AnimationError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _window(run: RunResult, t_from: float | None, t_to: float | None) -> tuple[float, float]:
    t = np.asarray(run.t, dtype=float)
    t0, t1 = float(t[0]), float(t[-1])
    if not t1 > t0:
        raise AnimationError(
            f"run has a single sample (t = {t0:g} s): nothing to animate (need K >= 2)"
        )
    tol = _EPS * max(1.0, abs(t0), abs(t1))
    span = f"[{t0:g}, {t1:g}] s (the run's time span)"
    out = []
    for name, value, default in (("--from", t_from, t0), ("--to", t_to, t1)):
        if value is None:
            out.append(default)
            continue
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise AnimationError(f"{name} must be a time in {span}, got {value!r}") from None
        if not (math.isfinite(v) and t0 - tol <= v <= t1 + tol):
            raise AnimationError(f"{name} must be in {span}, got {value!r}")
        out.append(min(max(v, t0), t1))
    a, b = out
    if not b > a:
        raise AnimationError(f"--from ({a:g} s) must be < --to ({b:g} s)")
    return a, b


def frame_times(t_from: float, t_to: float, fps: float, speed: float) -> np.ndarray:
    """Frame times ``t_k = t_from + k * speed / fps``, ``k = 0 .. N-1``,
    ``N = floor((t_to - t_from) * fps / speed)`` (see the module docstring)."""
    fps = _check_positive("--fps", fps)
    speed = _check_positive("--speed", speed)
    x = (float(t_to) - float(t_from)) * fps / speed
    n = int(math.floor(x * (1.0 + _EPS) + _EPS))
    if n < 1:
        raise AnimationError(
            f"the window --from {t_from:g} s --to {t_to:g} s is shorter than one frame "
            f"(--speed / --fps = {speed / fps:g} s of run time): widen it, raise --fps "
            "or lower --speed"
        )
    return float(t_from) + np.arange(n) * (speed / fps)


#: ``phase`` value from which a robot's estimation is done (``coopmanip.estimation.robot``:
#: ``S_PHASE`` is the paper's step index 0..3 of Sec. IV-A, 4 = done)
PHASE_DONE = 4


def _phase_name(p: int) -> str:
    return "done" if p >= PHASE_DONE else f"step {p + 1}"


def phase_label(run: RunResult, i: int) -> str:
    """Human label of the team's phase at sample ``i`` (used in the title).

    ``phase`` holds the paper's 0-based step index (0..3 = Steps 1..4 of Sec. IV-A,
    :data:`PHASE_DONE` = estimation done). Labels: ``control`` once ``t >= t_control``;
    before it ``estimation step 2``, ``estimation done``, or ``estimation step 1 to step 2``
    while robots differ (minimum to maximum over robots); ``estimation`` when no ``phase``
    is logged. Without a finite ``t_control`` (control from ``t[0]``): ``control``, followed
    by the estimation phase in parentheses when ``phase`` is logged.
    """
    t = float(np.asarray(run.t)[i])
    tc = run.control_start
    if tc is not None and t >= tc:
        return "control"
    if run.phase is None:
        return "control" if tc is None else "estimation"
    row = np.asarray(run.phase)[i]
    lo, hi = int(row.min()), int(row.max())
    text = "estimation " + _phase_name(lo) + ("" if lo == hi else " to " + _phase_name(hi))
    return text if tc is not None else f"control ({text})"


def _nice_value(x: float) -> float:
    """Largest 1-2-5 x 10^k not above ``x`` (1.0 for x <= 0)."""
    if not (x > 0 and math.isfinite(x)):
        return 1.0
    p = 10.0 ** math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * p <= x * (1 + 1e-12):
            return m * p
    return p


# ----------------------------------------------------------------------------------------
# frame renderer
# ----------------------------------------------------------------------------------------


class FrameRenderer:
    """Renders frames of a run; build once, then :meth:`render` frame after frame.

    ``run``: a :class:`RunResult` or a run directory. The window ``[t_from, t_to]``
    (default: the whole run) fixes the axis limits (covering the outline over the whole
    window), the force scale (from the largest force in the window) and the side panels;
    ``fps`` and ``speed`` fix :attr:`times` (see :func:`frame_times`). ``size`` is the
    frame size in pixels (width, height); the layout scales with the width.

    :attr:`artists` maps names (``load``, ``trace``, ``edges``, ``body_axis``, ``forces``,
    ``contacts``, ``C``, ``G``, ``labels``, ``e_cursor``, ``e_dot``, ``phase_cursor``,
    ``title``) to the matplotlib artists that move; they may be restyled (e.g. hidden)
    before rendering. :meth:`world_to_pixel` maps world points to image coordinates.
    """

    def __init__(
        self,
        run: RunResult | str | os.PathLike,
        *,
        fps: float = DEFAULT_FPS,
        speed: float = 1.0,
        t_from: float | None = None,
        t_to: float | None = None,
        size: tuple[int, int] = DEFAULT_SIZE,
    ) -> None:
        self.run = _as_run(run)
        self.fps = _check_positive("--fps", fps)
        self.speed = _check_positive("--speed", speed)
        self.t_from, self.t_to = _window(self.run, t_from, t_to)
        self.times = frame_times(self.t_from, self.t_to, self.fps, self.speed)
        width, height = (int(s) for s in size)
        if width < 64 or height < 64:
            raise AnimationError(f"frame size must be at least 64 x 64 pixels, got {size!r}")
        self.dpi = width / DESIGN_WIDTH_IN
        self._init_data()
        with _style():
            self._build(width, height)

    # -- data ------------------------------------------------------------------------------

    def _init_data(self) -> None:
        run = self.run
        self._t = np.asarray(run.t, dtype=float)
        self._p_C = np.asarray(run.p_C, dtype=float)
        self._theta = np.asarray(run.theta, dtype=float)
        self._contacts = np.asarray(run.contacts, dtype=float)
        self._forces = np.asarray(run.forces, dtype=float)
        self._outline_body = np.asarray(run.outline_body, dtype=float)
        self._edges = np.asarray(run.edges, dtype=int).reshape(-1, 2)
        self._e_norm = run.e_norm
        self.n = run.n
        t = self._t
        i0 = max(int(np.searchsorted(t, self.t_from, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(t, self.t_to, side="left")), t.shape[0] - 1)
        self._i0, self._i1 = i0, i1  # samples bracketing the window
        self._trace_stride = max(1, -(-(i1 - i0 + 1) // _TRACE_MAX_POINTS))

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    def _index(self, t: float) -> int:
        """Last sample at or before ``t`` (a sample within 1e-9 s counts as reached, so that
        frame times like ``3 * 0.04`` land on the logged sample ``0.12``)."""
        i = int(np.searchsorted(self._t, t + 1e-9, side="right")) - 1
        return min(max(i, 0), self._t.shape[0] - 1)

    def state(self, t: float) -> dict[str, Any]:
        """The drawn state at time ``t``: interpolated ``p_C``, ``theta``, ``contacts`` and
        ``outline`` (world frame), held ``forces``, ``e_norm`` and sample index ``i``."""
        i = self._index(t)
        j = min(i + 1, self._t.shape[0] - 1)
        dt = self._t[j] - self._t[i]
        w = 0.0 if j == i or dt <= 0 else float(np.clip((t - self._t[i]) / dt, 0.0, 1.0))
        p_C = (1 - w) * self._p_C[i] + w * self._p_C[j]
        theta = (1 - w) * self._theta[i] + w * self._theta[j]
        contacts = (1 - w) * self._contacts[i] + w * self._contacts[j]
        return self._make_state(float(t), i, p_C, float(theta), contacts)

    def sample_state(self, i: int) -> dict[str, Any]:
        """The drawn state at logged sample ``i`` (no interpolation)."""
        K = self._t.shape[0]
        if not -K <= i < K:
            raise IndexError(f"sample i = {i} out of range for a run of K = {K} samples")
        i = i % K
        return self._make_state(
            float(self._t[i]), i, self._p_C[i], float(self._theta[i]), self._contacts[i]
        )

    def _make_state(self, t, i, p_C, theta, contacts) -> dict[str, Any]:
        outline = p_C + self._outline_body @ _rot(theta).T
        return {
            "t": t,
            "i": i,
            "p_C": np.asarray(p_C, dtype=float),
            "theta": theta,
            "contacts": np.asarray(contacts, dtype=float),
            "outline": outline,
            "forces": self._forces[i],
            "e_norm": float(self._e_norm[i]),
        }

    # -- figure ----------------------------------------------------------------------------

    def _build(self, width: int, height: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Polygon

        run, n = self.run, self.n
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
        colors = _robot_colors(n)

        # --- limits: the outline (and contacts) over the whole window ---------------------
        i0, i1 = self._i0, self._i1
        stride = max(1, -(-(i1 - i0 + 1) // 5000))
        idx = np.unique(np.r_[np.arange(i0, i1 + 1, stride), i1])
        rots = np.stack(
            [
                np.stack([np.cos(self._theta[idx]), -np.sin(self._theta[idx])], -1),
                np.stack([np.sin(self._theta[idx]), np.cos(self._theta[idx])], -1),
            ],
            -2,
        )
        outlines = self._p_C[idx, None, :] + np.einsum("kab,vb->kva", rots, self._outline_body)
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

        # --- force scale ----------------------------------------------------------------
        fnorm = np.linalg.norm(self._forces[i0 : i1 + 1], axis=-1)
        fmax = float(np.nanmax(fnorm)) if fnorm.size else 0.0
        fmax = fmax if math.isfinite(fmax) and fmax > 0 else 1.0
        self.force_scale = fmax / arrow_len  #: N per metre of arrow
        self.force_key = _nice_value(fmax)  #: N, length of the key arrow

        s0 = self.state(self.times[0])
        a: dict[str, Any] = {}
        a["load"] = ax.add_patch(Polygon(s0["outline"], closed=True, zorder=1, **_LOAD_STYLE))
        (a["trace"],) = ax.plot([], [], zorder=1.5, **_TRACE_STYLE)
        a["edges"] = ax.add_collection(
            LineCollection(self._edge_segments(s0["contacts"]), zorder=2, **_edge_kwargs()),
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
            for k in range(n)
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

        # --- ||e|| panel ----------------------------------------------------------------
        sl = slice(i0, i1 + 1)
        tw = self._t[sl]
        phase = None if run.phase is None else np.asarray(run.phase)[sl]
        _shade_phases(ax_e, tw, phase)
        e = _log_axis(ax_e, self._e_norm[sl])
        td, ed = _decimate(tw, e)
        ax_e.plot(td, ed, color="0.1", label=r"$\|\mathbf{e}\|$")
        threshold = (run.metrics or {}).get("threshold")
        if isinstance(threshold, int | float) and threshold > 0:
            ax_e.axhline(threshold, color="C3", linestyle=":", linewidth=0.8, label="threshold")
        _mark_control(ax_e, run, label=True)
        ax_e.set_ylabel(r"$\|\mathbf{e}\|$ [SI]")
        ax_e.legend(loc="upper right")
        ax_e.tick_params(labelbottom=False)
        a["e_cursor"] = ax_e.axvline(self.times[0], zorder=6, **_CURSOR_STYLE)
        (a["e_dot"],) = ax_e.plot([], [], "o", ms=3.5, color="C3", zorder=6)

        # --- phase panel ------------------------------------------------------------------
        if phase is not None and phase.size:
            lo_p, hi_p = phase.min(axis=1), phase.max(axis=1)
            change = np.flatnonzero((np.diff(lo_p) != 0) | (np.diff(hi_p) != 0)) + 1
            keep = np.unique(np.r_[0, change, tw.shape[0] - 1])  # steps: change points only
            ax_p.plot(
                tw[keep], lo_p[keep], drawstyle="steps-post", color="C0", label="min over robots"
            )
            if np.any(lo_p != hi_p):
                ax_p.plot(
                    tw[keep],
                    hi_p[keep],
                    drawstyle="steps-post",
                    color="C1",
                    linestyle="--",
                    label="max over robots",
                )
            values = np.unique(phase)
            ax_p.set_ylim(float(values.min()) - 0.5, float(values.max()) + 0.5)
            if values.size <= 12:
                ax_p.set_yticks(values, [_phase_name(int(v)) for v in values])
            ax_p.legend(loc="lower right")
        else:
            tc = run.control_start
            text = "control only" if tc is None else f"control from t = {tc:g} s"
            ax_p.text(0.5, 0.55, text, transform=ax_p.transAxes, ha="center", va="center")
            ax_p.set_yticks([])
        _mark_control(ax_p, run)
        ax_p.set_ylabel("estimation phase")
        ax_p.set_xlabel(r"$t$ [s]")
        ax_p.set_xlim(self.t_from, self.t_to)
        a["phase_cursor"] = ax_p.axvline(self.times[0], zorder=6, **_CURSOR_STYLE)

        # --- title (set before the first draw, so the layout reserves its height) ----------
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
        self._background = None
        self.size = (width, height)

    def _edge_segments(self, contacts: np.ndarray) -> np.ndarray:
        e = self._edges
        if not e.shape[0]:
            return np.zeros((0, 2, 2))
        return np.stack([contacts[e[:, 0]], contacts[e[:, 1]]], axis=1)

    def _title(self, t: float, i: int) -> str:
        return f"t = {t:.2f} s \u2014 phase: {phase_label(self.run, i)}"

    def _ensure_background(self) -> None:
        if self._background is not None:
            return
        with _style():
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
        tip = s["p_C"] + 0.12 * float(span.max()) * _rot(s["theta"])[:, 0]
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
        self._ensure_background()
        self._update(s)
        canvas = self.canvas
        canvas.restore_region(self._background)
        for artist in self._animated:
            if artist.get_visible():
                self.figure.draw_artist(artist)
        buf = np.asarray(canvas.buffer_rgba())
        return np.ascontiguousarray(buf[..., :3])

    def render(self, k: int) -> np.ndarray:
        """Frame ``k`` (time :attr:`times`\\ ``[k]``) as an ``(H, W, 3)`` uint8 RGB image."""
        N = self.n_frames
        if not -N <= k < N:
            raise IndexError(f"frame k = {k} out of range for an animation of {N} frames")
        return self._draw(self.state(float(self.times[k])))

    def render_time(self, t: float) -> np.ndarray:
        """The frame at time ``t`` (interpolated pose), ``(H, W, 3)`` uint8."""
        return self._draw(self.state(float(t)))

    def render_sample(self, i: int) -> np.ndarray:
        """The frame at logged sample ``i`` (exact pose), ``(H, W, 3)`` uint8."""
        return self._draw(self.sample_state(i))

    def world_to_pixel(self, xy: Any) -> np.ndarray:
        """Image coordinates ``(px, py)`` (x to the right, y down, in pixels; pixel
        ``(col, row)`` covers ``[col, col+1) x [row, row+1)``) of world points ``xy``
        (shape ``(2,)`` or ``(..., 2)``, metres) in the top view."""
        self._ensure_background()
        pts = np.asarray(xy, dtype=float)
        disp = self.ax_top.transData.transform(pts.reshape(-1, 2))
        out = np.column_stack([disp[:, 0], self.size[1] - disp[:, 1]])
        return out.reshape(pts.shape)

    def frames(self):
        """Iterate over the frames, one ``(H, W, 3)`` array at a time (the same buffer
        is not reused: each is a fresh array)."""
        for k in range(self.n_frames):
            yield self.render(k)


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


# ----------------------------------------------------------------------------------------
# entry point
# ----------------------------------------------------------------------------------------


def _choose_format(out: Path, writer: str) -> tuple[Path, str, str, str | None]:
    """(path, format, reason, ffmpeg executable or None). The format is the one ``out``
    names; when it cannot be written this raises :class:`AnimationError` (nothing is
    written under another name)."""
    from coopmanip.video import find_ffmpeg

    if writer not in ("auto", "ffmpeg", "pillow"):
        raise AnimationError(f"writer must be 'auto', 'ffmpeg' or 'pillow', got {writer!r}")
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise AnimationError(f"-o must end with .mp4 or .gif, got {str(out)!r}")
    if suffix == ".gif":
        if writer == "ffmpeg":
            raise AnimationError("writer 'ffmpeg' writes MP4: give -o with a .mp4 suffix")
        return out, "gif", "-o ends with .gif; written with pillow", None
    if writer == "pillow":
        raise AnimationError("writer 'pillow' writes GIF only: give -o with a .gif suffix")
    ffmpeg, where = find_ffmpeg()
    return out, "mp4", f"H.264 through {where}", ffmpeg


#: the default speed keeps the video at most this long (s)
MAX_DEFAULT_VIDEO_S = 30.0


def default_speed(duration: float) -> float:
    """Default ``--speed`` for a window of ``duration`` seconds: 1 (real time) for windows
    up to :data:`MAX_DEFAULT_VIDEO_S`, else ``duration / MAX_DEFAULT_VIDEO_S`` (the video
    lasts exactly that long: a 200 s run plays at 6.67x in 30 s)."""
    return max(1.0, float(duration) / MAX_DEFAULT_VIDEO_S)


def animate_run(
    run_or_dir: RunResult | str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    fps: float = DEFAULT_FPS,
    speed: float | None = None,
    t_from: float | None = None,
    t_to: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    writer: str = "auto",
    size: tuple[int, int] | None = None,
    on_format: Callable[[AnimationInfo], None] | None = None,
    view: str = "follow",
) -> AnimationInfo:
    """Write the animation of a run (a :class:`RunResult` or a run directory) to ``out``.

    ``out`` ends with ``.mp4`` (H.264 through the ffmpeg of ``imageio-ffmpeg``, see
    :func:`coopmanip.video.find_ffmpeg`) or ``.gif`` (pillow); default
    ``DIR/animation.mp4`` (the run's directory). A format that cannot be written raises
    :class:`AnimationError`; nothing is written under another name. ``writer``:
    ``"auto"``, ``"ffmpeg"`` (MP4 only) or ``"pillow"`` (GIF only).
    ``view``: ``"follow"`` (default; :class:`coopmanip.viz.follow.FollowRenderer`, a camera
    centred on the load with an overview inset, 1280 x 720) or ``"whole"`` (the whole
    trajectory in view, :class:`FrameRenderer`, 960 x 540). ``speed`` (run seconds per
    video second) defaults to :func:`default_speed`: real time, but never more than
    :data:`MAX_DEFAULT_VIDEO_S` seconds of video. Frame times: see
    :func:`frame_times`. ``progress(done, total)`` is called after each frame;
    ``on_format(info)`` once the format is chosen, before rendering (``info.n_frames`` is
    the number of frames to come). Returns an :class:`AnimationInfo`.

    Raises :class:`coopmanip.results.RunFormatError` for a missing or corrupt run
    directory and :class:`AnimationError` (a ValueError) for bad options.
    """
    run = _as_run(run_or_dir)
    fps = _check_positive("--fps", fps)
    if view not in ("follow", "whole"):
        raise AnimationError(f"--view must be 'follow' or 'whole', got {view!r}")
    if speed is None:
        a, b = _window(run, t_from, t_to)
        speed = default_speed(b - a)
    speed = _check_positive("--speed", speed)
    if out is None:
        if run.directory is None:
            raise AnimationError("animate_run: give out= (the run has no directory)")
        out = Path(run.directory) / "animation.mp4"
    path, fmt, reason, ffmpeg = _choose_format(Path(out), writer)
    if fmt == "gif" and fps > GIF_MAX_FPS:
        raise AnimationError(
            f"--fps must be <= {GIF_MAX_FPS:g} for a GIF (delays are in 1/100 s and viewers "
            f"slow down faster frames), got {fps:g}"
        )
    renderer: FrameRenderer
    if view == "follow":
        from coopmanip.viz.follow import FOLLOW_SIZE, FollowRenderer

        size = FOLLOW_SIZE if size is None else size
        renderer = FollowRenderer(run, fps=fps, speed=speed, t_from=t_from, t_to=t_to, size=size)
    else:
        size = DEFAULT_SIZE if size is None else size
        renderer = FrameRenderer(run, fps=fps, speed=speed, t_from=t_from, t_to=t_to, size=size)
    renderer._ensure_background()
    info = AnimationInfo(
        path=path,
        format=fmt,
        n_frames=renderer.n_frames,
        reason=reason,
        fps=fps,
        size=renderer.size,
    )
    if on_format is not None:
        on_format(info)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "mp4":
        assert ffmpeg is not None
        _write_mp4(renderer, path, ffmpeg, progress)
    else:
        _write_gif(renderer, path, progress)
    return info


def _edge_kwargs() -> dict[str, Any]:
    return {
        "colors": _EDGE_STYLE["color"],
        "linestyles": _EDGE_STYLE["linestyle"],
        "linewidths": _EDGE_STYLE["linewidth"],
    }
