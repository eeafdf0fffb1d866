"""Animation of a run (the paper's "accompanying video"): ``coopmanip animate DIR``.

This module is the entry point :func:`animate_run`: it checks the options, picks the view
and the output format, and streams the frames to a writer. The pieces:
:mod:`coopmanip.viz.frames` (frame times, window, phase labels, the drawn state, the side
panels), :mod:`coopmanip.viz.follow` and :mod:`coopmanip.viz.whole` (the two views),
:mod:`coopmanip.viz.video` (GIF and MP4 writers).

Frame times
    See :mod:`coopmanip.viz.frames`: ``N = floor(D * fps / speed)`` frames for a window of
    duration ``D``, at ``t_k = t_from + k * speed / fps``.

Views
    ``follow`` (default): :class:`coopmanip.viz.follow.FollowRenderer`, a camera centred
    on the load with an overview inset, drawn by a raster renderer. ``whole``:
    :class:`coopmanip.viz.whole.FrameRenderer`, the whole trajectory in view (matplotlib,
    blitted).

Output
    MP4 (H.264) through the ffmpeg binary of the ``imageio-ffmpeg`` wheel, or a GIF when
    ``-o`` ends with ``.gif``; the writers are in :mod:`coopmanip.viz.video` (streaming:
    no more than two frames in memory; the output is written to a temporary sibling file and
    renamed when complete).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from coopmanip.errors import AnimationError
from coopmanip.results import RunResult
from coopmanip.viz import video
from coopmanip.viz.frames import DEFAULT_FPS, RunFrames, check_positive, run_window
from coopmanip.viz.style import as_run
from coopmanip.viz.whole import DEFAULT_SIZE, FrameRenderer

__all__ = [
    "AnimationInfo",
    "GIF_MAX_FPS",
    "MAX_DEFAULT_VIDEO_S",
    "animate_run",
    "default_speed",
]

#: GIF delays are in 1/100 s and most viewers slow down delays below 2/100 s
GIF_MAX_FPS = 50.0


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


def _choose_format(out: Path, writer: str) -> tuple[Path, str, str, str | None]:
    """(path, format, reason, ffmpeg executable or None). The format is the one ``out``
    names; when it cannot be written this raises :class:`AnimationError` (nothing is
    written under another name)."""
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
    ffmpeg, where = video.find_ffmpeg()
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
    :func:`coopmanip.viz.video.find_ffmpeg`) or ``.gif`` (pillow); default
    ``DIR/animation.mp4`` (the run's directory). A format that cannot be written raises
    :class:`AnimationError`; nothing is written under another name. ``writer``:
    ``"auto"``, ``"ffmpeg"`` (MP4 only) or ``"pillow"`` (GIF only).
    ``view``: ``"follow"`` (default; :class:`coopmanip.viz.follow.FollowRenderer`, a camera
    centred on the load with an overview inset, 1280 x 720) or ``"whole"`` (the whole
    trajectory in view, :class:`FrameRenderer`, 960 x 540). ``speed`` (run seconds per
    video second) defaults to :func:`default_speed`: real time, but never more than
    :data:`MAX_DEFAULT_VIDEO_S` seconds of video. Frame times: see
    :func:`coopmanip.viz.frames.frame_times`. ``progress(done, total)`` is called after each frame;
    ``on_format(info)`` once the format is chosen, before rendering (``info.n_frames`` is
    the number of frames to come). Returns an :class:`AnimationInfo`.

    Raises :class:`coopmanip.results.RunFormatError` for a missing or corrupt run
    directory and :class:`coopmanip.errors.AnimationError` (a ValueError) for bad options.
    """
    run = as_run(run_or_dir)
    fps = check_positive("--fps", fps)
    if view not in ("follow", "whole"):
        raise AnimationError(f"--view must be 'follow' or 'whole', got {view!r}")
    if speed is None:
        a, b = run_window(run, t_from, t_to)
        speed = default_speed(b - a)
    speed = check_positive("--speed", speed)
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
    renderer = _renderer(run, view, fps, speed, t_from, t_to, size)
    renderer.prepare()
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
    if ffmpeg is not None:
        video.write_mp4(renderer, path, ffmpeg, progress)
    else:
        video.write_gif(renderer, path, progress)
    return info


def _renderer(
    run: RunResult,
    view: str,
    fps: float,
    speed: float,
    t_from: float | None,
    t_to: float | None,
    size: tuple[int, int] | None,
) -> RunFrames:
    if view == "follow":
        from coopmanip.viz.follow import FOLLOW_SIZE, FollowRenderer

        size = FOLLOW_SIZE if size is None else size
        return FollowRenderer(run, fps=fps, speed=speed, t_from=t_from, t_to=t_to, size=size)
    size = DEFAULT_SIZE if size is None else size
    return FrameRenderer(run, fps=fps, speed=speed, t_from=t_from, t_to=t_to, size=size)
