"""The default animation view: a camera that follows the load, drawn by a raster renderer.

:class:`FollowRenderer` draws each frame directly into a pixel buffer with
:mod:`PIL.ImageDraw` (no matplotlib per frame), which renders a 1280 x 720 frame in a few
milliseconds. Layout of a frame (pixels; ``W x H``):

- a title bar: ``t = 12.34 s - phase: ...``;
- the **main view** (left, about 60 % of the width): centred on the load's bounding-box
  centre at time ``t``, at a fixed scale at which the load's longest body-frame extent
  spans half the main view's width, or more so that its bounding box spans at least a
  third of it at any rotation (:attr:`FollowRenderer.scale`, px/m; capped so that the
  load fits the view's height at any rotation). A world grid with
  a 1-2-5 spacing and its coordinates (metres) on the left and bottom edges shows the
  motion; the trace of C up to ``t``; the load outline; communication edges (dashed);
  the body x-axis; each robot's force as an arrow from its contact point (fixed scale:
  the window's largest force is 0.3 x the load's extent; the **force key** in the lower
  left gives the length of a round number of newtons) and a **metre bar** in the lower
  right; robots at their contact points, labelled 1..n *outside* the outline (each label
  sits along the outward normal of the outline edge holding its contact, at a distance
  larger than the label's half diagonal, so it never overlaps the outline); C ``+`` and
  G ``x``;
- the **overview inset** (top right corner of the main view): the whole trace of C over
  the window, the load at time ``t`` and the rectangle the main view shows;
- right: ``||e||`` (log axis) and the estimation phase over the window with a moving
  time cursor, and the legend. These panels are drawn once by matplotlib (static
  background); per frame only the cursor is drawn.

Frame times, interpolation and :meth:`state` are those of
:class:`coopmanip.viz.frames.RunFrames`, which this class and the ``--view whole``
renderer (:class:`coopmanip.viz.whole.FrameRenderer`) extend; the side panels are
:func:`coopmanip.viz.frames.draw_side_panels`, shared with that renderer.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coopmanip.model.geometry import rot
from coopmanip.viz.frames import (
    RunFrames,
    draw_side_panels,
    nice_value,
)
from coopmanip.viz.raster import arrow, canvas, font, mpl_color, outward_normals, rgb
from coopmanip.viz.style import LOG_FLOOR, robot_colors

__all__ = ["FollowRenderer", "FOLLOW_SIZE", "LOAD_FILL", "LOAD_EDGE", "TRACE_COLOR"]

#: default frame size of the follow view (width, height) in pixels
FOLLOW_SIZE = (1280, 720)
#: colours (RGB) of the load's fill and outline, of the trace of C (main view and inset)
LOAD_FILL = (226, 230, 238)
LOAD_EDGE = (30, 30, 40)
TRACE_COLOR = (110, 110, 110)
_GRID = (232, 232, 232)
_GRID_TEXT = (90, 90, 90)
_EDGE_COLOR = (31, 119, 180)
_INSET_BG = (250, 250, 250)
_VIEW_BOX = (214, 39, 40)
_CURSOR = (214, 39, 40)
_TEXT = (20, 20, 20)
#: fraction of the main view's width the load's longest body-frame extent spans
FILL_FRACTION = 0.5
#: at any rotation, the load's bounding box spans at least this fraction of the width
#: (unless the load would then not fit the view's height)
MIN_WIDTH_FRACTION = 0.33
_FORCE_ARROW_FRACTION = 0.3  # largest force in the window, x load extent
_TRACE_MAX_POINTS = 4000


class FollowRenderer(RunFrames):
    """Frames of the load-following view (see the module docstring); same interface as
    :class:`coopmanip.viz.whole.FrameRenderer` (:attr:`times`, :meth:`render`,
    :meth:`render_sample`, :meth:`render_time`, :meth:`state`, :attr:`size`).

    Pixel geometry: :attr:`main_box` and :attr:`inset_box` are ``(x0, y0, x1, y1)``
    (image coordinates, x right, y down; pixel ``(col, row)`` covers ``[col, col+1) x
    [row, row+1)``). :meth:`world_to_pixel` maps world points (m) to the image for the
    camera of a state; :meth:`inset_world_to_pixel` does the same for the inset;
    :meth:`label_boxes` gives the robots' label rectangles.
    """

    default_size = FOLLOW_SIZE
    min_size = (320, 180)
    size_name = "frame size of the follow view"

    def _build(self, width: int, height: int) -> None:
        self._geometry()
        self._build_static()
        self._last_state: dict[str, Any] | None = None

    # -- geometry ----------------------------------------------------------------------------

    def _geometry(self) -> None:
        W, H = self.size
        self._px = px = self.dpi / 72.0  # pixels per point
        self._title_h = int(round(20 * px))
        mx0, my0 = int(round(34 * px)), self._title_h
        mx1 = int(round(0.615 * W))
        my1 = H - int(round(16 * px))
        self.main_box = (mx0, my0, mx1, my1)
        mw, mh = mx1 - mx0, my1 - my0
        ob = self._outline_body
        ext = ob.max(axis=0) - ob.min(axis=0)
        self._extent = max(float(ext.max()), 1e-3)  # longest body-frame extent, m
        self._centre_body = 0.5 * (ob.max(axis=0) + ob.min(axis=0))
        diam = float(np.max(np.linalg.norm(ob[:, None] - ob[None], axis=-1)))
        # narrowest width of the outline over all rotations (its bounding box at the worst
        # angle), so that the load spans >= MIN_WIDTH_FRACTION of the view at any angle
        ang = np.linspace(0.0, np.pi, 181)
        proj = ob @ np.stack([np.cos(ang), np.sin(ang)])  # (V, angles)
        narrow = max(float((proj.max(axis=0) - proj.min(axis=0)).min()), 1e-3)
        #: px per metre of the main view
        self.scale = min(
            max(FILL_FRACTION * mw / self._extent, MIN_WIDTH_FRACTION * mw / narrow),
            0.72 * mh / max(diam, 1e-3),
        )
        # inset: top right corner of the main view, framing the whole window's motion
        iw = int(round(0.24 * mw))
        ih = int(round(0.24 * mh))
        self.inset_box = (mx1 - iw - 6, my0 + 6, mx1 - 6, my0 + 6 + ih)
        pts = self.window_outlines(self.window_samples()).reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = np.maximum(hi - lo, 1e-3)
        pad = 8
        k = min((iw - 2 * pad) / span[0], (ih - 2 * pad) / span[1])
        self._inset_scale = k
        self._inset_centre = 0.5 * (lo + hi)
        # robots' label directions (body frame)
        self._label_dir_body, self._label_stretch = outward_normals(ob, self._contacts_body())
        self._setup_forces_and_text(mw)

    def _setup_forces_and_text(self, mw: int) -> None:
        i0, i1 = self._i0, self._i1
        px = self._px
        fnorm = np.linalg.norm(self._forces[i0 : i1 + 1], axis=-1)
        fmax = float(np.nanmax(fnorm)) if fnorm.size and np.isfinite(fnorm).any() else 0.0
        fmax = fmax if math.isfinite(fmax) and fmax > 0 else 1.0
        #: pixels per newton of the force arrows
        self.force_px_per_n = _FORCE_ARROW_FRACTION * self._extent * self.scale / fmax
        self.force_key = nice_value(fmax)  #: N, length of the key arrow
        self.force_scale = fmax / (_FORCE_ARROW_FRACTION * self._extent)  #: N per metre
        self._grid_step = nice_value(mw / self.scale / 5.0)
        self._font = font(int(round(7.5 * px)))
        self._font_small = font(int(round(6.5 * px)))
        self._font_title = font(int(round(9 * px)))
        colors = robot_colors(self.n)
        self._colors = [rgb(c) for c in colors]
        self._labels = [str(i + 1) for i in range(self.n)]
        self._label_half = []
        for text in self._labels:
            x0, y0, x1, y1 = self._font.getbbox(text)
            self._label_half.append((0.5 * (x1 - x0), 0.5 * (y1 - y0)))
        stride = max(1, -(-(i1 - i0 + 1) // _TRACE_MAX_POINTS))
        self._trace_stride = stride

    def _contacts_body(self) -> np.ndarray:
        return np.asarray(self.run.contacts_body, dtype=float)

    def camera(self, s: dict[str, Any]) -> np.ndarray:
        """World point (m) at the centre of the main view for state ``s``: the centre of
        the load's body-frame bounding box."""
        return s["p_C"] + rot(s["theta"], self._centre_body)

    def world_to_pixel(self, xy: Any, state: dict[str, Any] | None = None) -> np.ndarray:
        """Image coordinates of world points ``xy`` (``(..., 2)``, m) in the main view with
        the camera of ``state`` (default: the last rendered frame, else the first)."""
        s = state or self._last_state or self.state(float(self.times[0]))
        cam = self.camera(s)
        mx0, my0, mx1, my1 = self.main_box
        pts = np.asarray(xy, dtype=float)
        out = np.empty(pts.shape)
        out[..., 0] = 0.5 * (mx0 + mx1) + self.scale * (pts[..., 0] - cam[0])
        out[..., 1] = 0.5 * (my0 + my1) - self.scale * (pts[..., 1] - cam[1])
        return out

    def inset_world_to_pixel(self, xy: Any) -> np.ndarray:
        """Image coordinates of world points ``xy`` (m) in the overview inset."""
        x0, y0, x1, y1 = self.inset_box
        pts = np.asarray(xy, dtype=float)
        out = np.empty(pts.shape)
        out[..., 0] = 0.5 * (x0 + x1) + self._inset_scale * (pts[..., 0] - self._inset_centre[0])
        out[..., 1] = 0.5 * (y0 + y1) - self._inset_scale * (pts[..., 1] - self._inset_centre[1])
        return out

    def label_boxes(self, state: dict[str, Any] | None = None) -> np.ndarray:
        """The robots' label rectangles ``(n, 4)`` = ``(x0, y0, x1, y1)`` in image pixels."""
        s = state or self._last_state or self.state(float(self.times[0]))
        return self._label_geometry(s)[1]

    def _label_geometry(self, s: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        c_px = self.world_to_pixel(s["contacts"], s)
        d = rot(s["theta"], self._label_dir_body)  # world frame
        d_px = np.column_stack([d[:, 0], -d[:, 1]])
        half = np.asarray(self._label_half)
        r = 4.0 * self._px  # contact marker radius
        # distance so that the box (half-extents hx, hy) clears the edge line: the box's
        # support along d_px is hx |dx| + hy |dy|
        support = half[:, 0] * np.abs(d_px[:, 0]) + half[:, 1] * np.abs(d_px[:, 1])
        gap = (support + r + 2.0) * self._label_stretch
        centre = c_px + gap[:, None] * d_px
        boxes = np.column_stack([centre - half, centre + half])
        return centre, boxes

    # -- static background -------------------------------------------------------------------

    def _build_static(self) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        W, H = self.size
        fig = Figure(figsize=((W + 0.01) / self.dpi, (H + 0.01) / self.dpi), dpi=self.dpi)
        agg = FigureCanvasAgg(fig)
        left = 0.685
        ax_e = fig.add_axes((left, 0.60, 0.295, 0.33))
        ax_p = fig.add_axes((left, 0.24, 0.295, 0.33), sharex=ax_e)
        self.ax_e, self.ax_phase = ax_e, ax_p
        draw_side_panels(ax_e, ax_p, self, 600)
        fig.legend(
            handles=_legend_handles(), loc="lower left", bbox_to_anchor=(left - 0.04, 0.0), ncol=3
        )
        agg.draw()
        bg = np.asarray(agg.buffer_rgba())[..., :3].copy()
        # time -> pixel x of the panels, and (t, e) -> pixel of the e panel
        self._tx = [self._affine_x(ax) for ax in (ax_e, ax_p)]
        self._ax_rows = []
        for ax in (ax_e, ax_p):
            b = ax.get_window_extent()
            self._ax_rows.append((H - b.y1, H - b.y0))
        self._e_trans = ax_e.transData
        # frame and main-view buffers (RGBA numpy arrays drawn into through PIL views)
        self._bg = np.concatenate([bg, np.full((H, W, 1), 255, np.uint8)], axis=2)
        self._frame, self._frame_img = canvas(W, H)
        self._frame[:] = self._bg
        mx0, my0, mx1, my1 = self.main_box
        self._main, self._main_img = canvas(mx1 - mx0, my1 - my0)
        self._dirty: list[tuple[int, int, int, int]] = []
        self._inset_image = self._build_inset()
        self._text_cache: dict[tuple, tuple[Any, int, int]] = {}

    def _build_inset(self) -> Any:
        """The inset's static part: frame and the whole trace of C over the window."""
        from PIL import Image, ImageDraw

        i0, i1 = self._i0, self._i1
        x0, y0, x1, y1 = self.inset_box
        inset = Image.new("RGBA", (x1 - x0, y1 - y0), _INSET_BG)
        d = ImageDraw.Draw(inset)
        tr = self._p_C[i0 : i1 + 1 : self._trace_stride]
        tr = np.vstack([tr, self._p_C[i1][None]])
        ptr = self.inset_world_to_pixel(tr) - [x0, y0]
        d.line([tuple(p) for p in ptr], fill=TRACE_COLOR, width=max(1, int(self._px)))
        d.rectangle((0, 0, x1 - x0 - 1, y1 - y0 - 1), outline=(120, 120, 120))
        d.text((4, 2), "overview", fill=_GRID_TEXT, font=self._font_small)
        return inset

    def _text(self, d: Any, xy: Any, text: str, face: Any, anchor: str, fill: tuple) -> None:
        """Draw ``text`` (cached as a mask bitmap: rendering glyphs is the slow part)."""
        key = (text, id(face), anchor)
        hit = self._text_cache.get(key)
        if hit is None:
            from PIL import Image, ImageDraw

            x0, y0, x1, y1 = face.getbbox(text, anchor=anchor)
            mask = Image.new("L", (max(x1 - x0, 1), max(y1 - y0, 1)), 0)
            ImageDraw.Draw(mask).text((-x0, -y0), text, fill=255, font=face, anchor=anchor)
            hit = (mask, int(x0), int(y0))
            if len(self._text_cache) < 4096:
                self._text_cache[key] = hit
        mask, ox, oy = hit
        d.bitmap((int(round(xy[0])) + ox, int(round(xy[1])) + oy), mask, fill=fill)

    @staticmethod
    def _affine_x(ax: Any) -> tuple[float, float]:
        p0 = ax.transData.transform((0.0, 1.0))[0]
        p1 = ax.transData.transform((1.0, 1.0))[0]
        return float(p0), float(p1 - p0)

    # -- per frame ---------------------------------------------------------------------------

    def _draw(self, s: dict[str, Any]) -> np.ndarray:
        return self._draw_rgba(s)[..., :3].copy()

    def render_rgba(self, k: int) -> np.ndarray:
        """Frame ``k`` as ``(H, W, 4)`` uint8 RGBA (alpha 255), without a copy: the array
        is the renderer's own buffer, overwritten by the next frame (for the writers)."""
        N = self.n_frames
        if not -N <= k < N:
            raise IndexError(f"frame k = {k} out of range for an animation of {N} frames")
        return self._draw_rgba(self.state(float(self.times[k])))

    def _draw_rgba(self, s: dict[str, Any]) -> np.ndarray:
        from PIL import ImageDraw

        self._last_state = s
        frame, bg = self._frame, self._bg
        for x0, y0, x1, y1 in self._dirty:  # restore what the last frame drew outside main
            frame[y0:y1, x0:x1] = bg[y0:y1, x0:x1]
        self._dirty = []
        self._main[:] = 255
        dm = ImageDraw.Draw(self._main_img)
        mx0, my0, mx1, my1 = self.main_box
        off = np.array([mx0, my0], dtype=float)
        lw = max(1, int(round(1.2 * self._px)))
        cam = self.camera(s)
        gx, gy = self._draw_grid(dm, cam)
        self._draw_scene(dm, s, off, lw)
        self._draw_keys(dm, lw)
        self._draw_inset(dm, s, cam, off)
        frame[my0:my1, mx0:mx1] = self._main
        self._draw_outside(ImageDraw.Draw(self._frame_img), s, gx, gy, lw)
        return frame

    def _draw_grid(self, dm: Any, cam: np.ndarray) -> tuple[list, list]:
        """The world grid of the main view; returns its lines ``(value m, pixel)`` in x, y."""
        mx0, my0, mx1, my1 = self.main_box
        mw, mh = mx1 - mx0, my1 - my0
        sc, g = self.scale, self._grid_step
        half_w, half_h = 0.5 * mw / sc, 0.5 * mh / sc
        xs = np.arange(math.ceil((cam[0] - half_w) / g), math.floor((cam[0] + half_w) / g) + 1)
        ys = np.arange(math.ceil((cam[1] - half_h) / g), math.floor((cam[1] + half_h) / g) + 1)
        gx = [(float(v * g), 0.5 * mw + sc * (v * g - cam[0])) for v in xs]
        gy = [(float(v * g), 0.5 * mh - sc * (v * g - cam[1])) for v in ys]
        for _, x in gx:
            dm.line((x, 0, x, mh), fill=_GRID, width=1)
        for _, y in gy:
            dm.line((0, y, mw, y), fill=_GRID, width=1)
        return gx, gy

    def _draw_scene(self, dm: Any, s: dict[str, Any], off: np.ndarray, lw: int) -> None:
        """Load, trace of C, edges, body axis, forces, robots with labels, C and G."""
        px, sc = self._px, self.scale

        def to_main(xy: np.ndarray) -> np.ndarray:
            return self.world_to_pixel(xy, s) - off

        outline = to_main(s["outline"])
        dm.polygon(outline.ravel().tolist(), fill=LOAD_FILL, outline=LOAD_EDGE, width=lw + 1)
        # trace of C up to t (over the load, like the whole view)
        lo = self._i0
        stop = max(min(s["i"], self._i1), lo)
        tr = np.vstack([self._p_C[lo : stop + 1 : self._trace_stride], s["p_C"][None]])
        ptr = to_main(tr)
        if ptr.shape[0] >= 2:
            dm.line(ptr.ravel().tolist(), fill=TRACE_COLOR, width=lw)
        c = to_main(s["contacts"])
        self._draw_edges(dm, c, lw)
        # body x-axis
        pc = to_main(s["p_C"])
        th = s["theta"]
        tip = pc + 0.12 * self._extent * sc * np.array([math.cos(th), -math.sin(th)])
        dm.line((*pc, *tip), fill=(80, 80, 80), width=lw)
        # forces
        f = np.nan_to_num(s["forces"]) * self.force_px_per_n
        for k in range(self.n):
            arrow(dm, c[k], c[k] + [f[k, 0], -f[k, 1]], self._colors[k], lw + 1)
        # robots and labels
        r = 4.0 * px
        centres, _ = self._label_geometry(s)
        centres = centres - off
        for k in range(self.n):
            x, y = c[k]
            dm.ellipse((x - r, y - r, x + r, y + r), fill=self._colors[k], outline=(0, 0, 0))
            self._text(dm, centres[k], self._labels[k], self._font, "mm", _TEXT)
        # C and G
        m = 5.0 * px
        dm.line((pc[0] - m, pc[1], pc[0] + m, pc[1]), fill=(0, 0, 0), width=lw + 1)
        dm.line((pc[0], pc[1] - m, pc[0], pc[1] + m), fill=(0, 0, 0), width=lw + 1)
        gp = c.mean(axis=0)
        m = 3.5 * px
        dm.line((gp[0] - m, gp[1] - m, gp[0] + m, gp[1] + m), fill=(214, 39, 40), width=lw)
        dm.line((gp[0] - m, gp[1] + m, gp[0] + m, gp[1] - m), fill=(214, 39, 40), width=lw)

    def _draw_edges(self, dm: Any, c: np.ndarray, lw: int) -> None:
        """Communication edges between the contacts ``c`` (pixels), dashed."""
        dash = 6.0 * self._px
        for a, b in self._edges:
            p, q = c[a], c[b]
            L = float(np.hypot(*(q - p)))
            m = max(int(L // (2 * dash)), 1)
            u = np.arange(2 * m) / (2 * m)
            pts = p + u[:, None] * (q - p)
            for j in range(0, 2 * m, 2):
                dm.line((*pts[j], *pts[j + 1]), fill=_EDGE_COLOR, width=lw)

    def _draw_keys(self, dm: Any, lw: int) -> None:
        """Force key (lower left) and metre bar (lower right) of the main view."""
        mx0, my0, mx1, my1 = self.main_box
        mw, mh = mx1 - mx0, my1 - my0
        px, sc = self._px, self.scale
        kx, ky = 10 * px, mh - 10 * px
        key_len = self.force_key * self.force_px_per_n
        arrow(dm, np.array([kx, ky]), np.array([kx + key_len, ky]), (50, 50, 50), lw + 1)
        self._text(
            dm, (kx + key_len + 4 * px, ky), f"{self.force_key:g} N", self._font, "lm", _TEXT
        )
        bar_m = nice_value(0.2 * mw / sc)
        bar = bar_m * sc
        bx1 = mw - 10 * px
        dm.line((bx1 - bar, ky, bx1, ky), fill=(50, 50, 50), width=lw + 1)
        for x in (bx1 - bar, bx1):
            dm.line((x, ky - 3 * px, x, ky + 3 * px), fill=(50, 50, 50), width=lw)
        self._text(dm, (bx1 - 0.5 * bar, ky - 4 * px), f"{bar_m:g} m", self._font, "md", _TEXT)

    def _draw_inset(self, dm: Any, s: dict[str, Any], cam: np.ndarray, off: np.ndarray) -> None:
        """Inset: the whole trace (static), the load now and the main view's rectangle;
        then the main view's frame."""
        mx0, my0, mx1, my1 = self.main_box
        mw, mh = mx1 - mx0, my1 - my0
        half_w, half_h = 0.5 * mw / self.scale, 0.5 * mh / self.scale
        ix0, iy0, ix1, iy1 = self.inset_box
        self._main_img.paste(self._inset_image, (ix0 - mx0, iy0 - my0))
        io = self.inset_world_to_pixel(s["outline"]) - off
        dm.polygon(io.ravel().tolist(), fill=(90, 90, 110), outline=(20, 20, 20))
        corners = np.array([cam + [-half_w, -half_h], cam + [half_w, half_h]])
        vb = self.inset_world_to_pixel(corners) - off
        vb = np.clip(vb, [ix0 - mx0, iy0 - my0], [ix1 - mx0 - 1, iy1 - my0 - 1])
        dm.rectangle(
            (vb[0, 0], vb[1, 1], vb[1, 0], vb[0, 1]), outline=_VIEW_BOX, width=max(1, int(self._px))
        )
        dm.rectangle((0, 0, mw - 1, mh - 1), outline=(60, 60, 60), width=1)

    def _draw_outside(self, d: Any, s: dict[str, Any], gx: list, gy: list, lw: int) -> None:
        """Grid coordinates, title and time cursors (outside the main view: the regions
        drawn are recorded in ``_dirty`` and restored from the background next frame)."""
        W, H = self.size
        mx0, my0, mx1, my1 = self.main_box
        mw, mh = mx1 - mx0, my1 - my0
        px = self._px
        fs = self._font_small
        for v, x in gx:
            if 12 * px < x < mw - 12 * px:
                self._text(d, (mx0 + x, my1 + 2 * px), f"{v:g}", fs, "mt", _GRID_TEXT)
        for v, y in gy:
            if 8 * px < y < mh - 8 * px:
                self._text(d, (mx0 - 3 * px, my0 + y), f"{v:g}", fs, "rm", _GRID_TEXT)
        self._text(d, (mx0 - 3 * px, my1 + 2 * px), "m", fs, "rt", _GRID_TEXT)
        self._dirty += [(0, my1, mx1 + 1, H), (0, my0, mx0, my1)]
        d.text(
            (0.5 * W, 0.5 * self._title_h),
            self._title(s["t"], s["i"]),
            fill=_TEXT,
            font=self._font_title,
            anchor="mm",
        )
        self._dirty.append((0, 0, W, my0))
        t = s["t"]
        for (a0, a1), (r0, r1) in zip(self._tx, self._ax_rows, strict=True):
            x = a0 + a1 * t
            d.line((x, r0, x, r1), fill=_CURSOR, width=lw)
            xi = int(x)
            self._dirty.append((max(xi - lw - 2, 0), int(r0) - 1, min(xi + lw + 3, W), int(r1) + 2))
        ex, ey = self._e_trans.transform((t, max(s["e_norm"], LOG_FLOOR)))
        ey = H - ey
        rr = 2.5 * px
        d.ellipse((ex - rr, ey - rr, ex + rr, ey + rr), fill=_CURSOR)
        self._dirty.append(
            (max(int(ex - rr) - 2, 0), max(int(ey - rr) - 2, 0), int(ex + rr) + 3, int(ey + rr) + 3)
        )


def _legend_handles() -> list[Any]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    return [
        Polygon([[0, 0]], facecolor=mpl_color(LOAD_FILL), edgecolor="0.1", label="load"),
        Line2D([], [], color=mpl_color(TRACE_COLOR), label="trace of C"),
        Line2D([], [], color="C0", linestyle="--", label="comm. link"),
        Line2D([], [], marker="o", ls="none", color="0.5", mec="k", label="robot i"),
        Line2D([], [], marker=r"$\rightarrow$", ls="none", color="0.3", ms=9, label="force"),
        Line2D([], [], marker="+", ms=9, mew=1.2, color="k", ls="none", label="C (CoM)"),
        Line2D([], [], marker="x", ms=6, color="C3", ls="none", label="G (centroid)"),
    ]
