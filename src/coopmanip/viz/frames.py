"""What both animation views share: frame times, the window, the phase labels, the drawn
state of the run at a time, and the ``||e||`` and phase side panels.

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

:class:`RunFrames` holds all of that for one run; a view
(:class:`coopmanip.viz.whole.FrameRenderer`, :class:`coopmanip.viz.follow.FollowRenderer`)
adds the drawing: ``_build`` (its figure, once), :meth:`RunFrames.prepare` (static
background) and ``_draw(state)`` (one frame). States are in the world frame, m and
rad; forces in N.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from coopmanip.errors import AnimationError
from coopmanip.model.geometry import rot
from coopmanip.results import RunResult
from coopmanip.viz.style import (
    as_run,
    decimate,
    log_axis,
    mark_control,
    paper_style,
    shade_phases,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "DEFAULT_FPS",
    "DESIGN_WIDTH_IN",
    "FRAME_EPS",
    "PHASE_DONE",
    "RunFrames",
    "check_positive",
    "draw_side_panels",
    "frame_times",
    "nice_value",
    "phase_label",
    "phase_name",
    "run_window",
]

DEFAULT_FPS = 25.0
#: the layouts are designed for a figure this wide (inches); any frame size is this design
#: rendered at dpi = width / 9.6 (a 480 px wide frame is the same picture, smaller)
DESIGN_WIDTH_IN = 9.6
#: relative tolerance of the frame count and of the window's bounds
FRAME_EPS = 1e-9
_TRACE_MAX_POINTS = 4000


def check_positive(name: str, value: Any) -> float:
    """``value`` as a finite float > 0, else :class:`AnimationError` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise AnimationError(f"{name} must be a number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise AnimationError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def run_window(run: RunResult, t_from: float | None, t_to: float | None) -> tuple[float, float]:
    """The animated window ``(t_from, t_to)`` in s: the run's span by default; a bound
    outside the span (beyond a 1e-9 relative tolerance) is an :class:`AnimationError`."""
    t = np.asarray(run.t, dtype=float)
    t0, t1 = float(t[0]), float(t[-1])
    if not t1 > t0:
        raise AnimationError(
            f"run has a single sample (t = {t0:g} s): nothing to animate (need K >= 2)"
        )
    tol = FRAME_EPS * max(1.0, abs(t0), abs(t1))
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
    fps = check_positive("--fps", fps)
    speed = check_positive("--speed", speed)
    x = (float(t_to) - float(t_from)) * fps / speed
    n = int(math.floor(x * (1.0 + FRAME_EPS) + FRAME_EPS))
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


def phase_name(p: int) -> str:
    """``step 1`` .. ``step 4`` or ``done``."""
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
    text = "estimation " + phase_name(lo) + ("" if lo == hi else " to " + phase_name(hi))
    return text if tc is not None else f"control ({text})"


def nice_value(x: float) -> float:
    """Largest 1-2-5 x 10^k not above ``x`` (1.0 for x <= 0)."""
    if not (x > 0 and math.isfinite(x)):
        return 1.0
    p = 10.0 ** math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * p <= x * (1 + 1e-12):
            return m * p
    return p


class RunFrames:
    """The frames of a run over a window, without the drawing (the base of both views).

    ``run``: a :class:`RunResult` or a run directory. The window ``[t_from, t_to]``
    (default: the whole run) and ``fps``, ``speed`` fix :attr:`times` (see
    :func:`frame_times`). ``size`` is the frame size in pixels (width, height), by default
    the view's :attr:`default_size`, at least its :attr:`min_size` (else
    :class:`AnimationError`); the layout scales with the width (``dpi = width /``
    :data:`DESIGN_WIDTH_IN`). A view implements ``_build(width, height)`` (its figure and
    what does not move, run in the paper style) and ``_draw(state)`` returning an
    ``(H, W, 3)`` uint8 image; :meth:`prepare` draws what does not move.
    """

    size: tuple[int, int]
    #: the view's frame size (width, height) in pixels when none is given
    default_size: ClassVar[tuple[int, int]]
    #: the view's smallest frame size (width, height) in pixels
    min_size: ClassVar[tuple[int, int]] = (64, 64)
    #: how the error of a too small frame names the size
    size_name: ClassVar[str] = "frame size"

    def __init__(
        self,
        run: RunResult | str | os.PathLike,
        *,
        fps: float = DEFAULT_FPS,
        speed: float = 1.0,
        t_from: float | None = None,
        t_to: float | None = None,
        size: tuple[int, int] | None = None,
    ) -> None:
        self.run = as_run(run)
        self.fps = check_positive("--fps", fps)
        self.speed = check_positive("--speed", speed)
        self.t_from, self.t_to = run_window(self.run, t_from, t_to)
        self.times = frame_times(self.t_from, self.t_to, self.fps, self.speed)
        size = self.default_size if size is None else size
        width, height = (int(s) for s in size)
        min_w, min_h = self.min_size
        if width < min_w or height < min_h:
            raise AnimationError(
                f"{self.size_name} must be at least {min_w} x {min_h} pixels, got {size!r}"
            )
        self.size = (width, height)
        self.dpi = width / DESIGN_WIDTH_IN
        self._init_data()
        with paper_style():
            self._build(width, height)

    def _build(self, width: int, height: int) -> None:
        raise NotImplementedError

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
        """Number of frames, ``len(times)``."""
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

    def _make_state(
        self, t: float, i: int, p_C: np.ndarray, theta: float, contacts: np.ndarray
    ) -> dict[str, Any]:
        outline = p_C + rot(theta, self._outline_body)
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

    def window_samples(self) -> np.ndarray:
        """Indices of up to ~5000 samples spread over the window (both ends included)."""
        i0, i1 = self._i0, self._i1
        stride = max(1, -(-(i1 - i0 + 1) // 5000))
        return np.unique(np.r_[np.arange(i0, i1 + 1, stride), i1])

    def window_outlines(self, idx: np.ndarray) -> np.ndarray:
        """The load's outline (world frame, m) at samples ``idx``, ``(len(idx), V, 2)``."""
        return self._p_C[idx, None, :] + rot(self._theta[idx, None], self._outline_body[None])

    def _title(self, t: float, i: int) -> str:
        return f"t = {t:.2f} s \u2014 phase: {phase_label(self.run, i)}"

    # -- frames ----------------------------------------------------------------------------

    def prepare(self) -> None:
        """Draw the static background (once; later calls do nothing) and fix :attr:`size`."""

    def _draw(self, s: dict[str, Any]) -> np.ndarray:
        raise NotImplementedError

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

    def frames(self) -> Iterator[np.ndarray]:
        """Iterate over the frames, one ``(H, W, 3)`` array at a time (the same buffer
        is not reused: each is a fresh array)."""
        for k in range(self.n_frames):
            yield self.render(k)


def draw_side_panels(ax_e: Axes, ax_p: Axes, frames: RunFrames, max_points: int) -> None:
    """The side panels of both views over the window: ``||e||`` (log axis, the threshold
    if the run's metrics have one, the control start; decimated to ``max_points``) on
    ``ax_e``, the estimation phase (minimum and, where robots differ, maximum over robots;
    or a note when there is none) on ``ax_p``."""
    run = frames.run
    sl = slice(frames._i0, frames._i1 + 1)
    tw = frames._t[sl]
    phase = None if run.phase is None else np.asarray(run.phase)[sl]
    shade_phases(ax_e, tw, phase)
    e = log_axis(ax_e, frames._e_norm[sl])
    td, ed = decimate(tw, e, max_points)
    ax_e.plot(td, ed, color="0.1", label=r"$\|\mathbf{e}\|$")
    threshold = (run.metrics or {}).get("threshold")
    if isinstance(threshold, int | float) and threshold > 0:
        ax_e.axhline(threshold, color="C3", linestyle=":", linewidth=0.8, label="threshold")
    mark_control(ax_e, run, label=True)
    ax_e.set_ylabel(r"$\|\mathbf{e}\|$ [SI]")
    ax_e.legend(loc="upper right")
    ax_e.tick_params(labelbottom=False)
    if phase is not None and phase.size:
        _draw_phase_steps(ax_p, tw, phase)
    else:
        tc = run.control_start
        text = "control only" if tc is None else f"control from t = {tc:g} s"
        ax_p.text(0.5, 0.55, text, transform=ax_p.transAxes, ha="center", va="center")
        ax_p.set_yticks([])
    mark_control(ax_p, run)
    ax_p.set_ylabel("estimation phase")
    ax_p.set_xlabel(r"$t$ [s]")
    ax_p.set_xlim(frames.t_from, frames.t_to)


def _draw_phase_steps(ax_p: Axes, tw: np.ndarray, phase: np.ndarray) -> None:
    lo_p, hi_p = phase.min(axis=1), phase.max(axis=1)
    change = np.flatnonzero((np.diff(lo_p) != 0) | (np.diff(hi_p) != 0)) + 1
    keep = np.unique(np.r_[0, change, tw.shape[0] - 1])  # steps: change points only
    ax_p.plot(tw[keep], lo_p[keep], drawstyle="steps-post", color="C0", label="min over robots")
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
        ax_p.set_yticks(values, [phase_name(int(v)) for v in values])
    ax_p.legend(loc="lower right")
