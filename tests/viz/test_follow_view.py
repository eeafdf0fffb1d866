"""The load-following animation view: the load fills the main view, the inset shows the
whole trace, labels stay off the outline, force key; MP4 with no system ffmpeg; the
default speed bounds the video's length."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image, ImageDraw

from builders import rectangle, rot, run_preset, synthetic_run
from coopmanip.results import RunResult, load_run
from coopmanip.viz.animate import MAX_DEFAULT_VIDEO_S, animate_run, default_speed
from coopmanip.viz.follow import LOAD_EDGE, LOAD_FILL, TRACE_COLOR, FollowRenderer


@pytest.fixture(scope="module")
def n10_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("follow") / "n10"
    # the whole run: the load only turns about C during Step 1, it travels afterwards
    run_preset("paper-n10", out=d)
    return d


def _outline_px(r: FollowRenderer, run: RunResult, s: dict) -> np.ndarray:
    """The outline from the run's arrays (interpolated like the frame time), in pixels."""
    t = s["t"]
    p = np.array([np.interp(t, run.t, run.p_C[:, j]) for j in range(2)])
    th = float(np.interp(t, run.t, run.theta))
    return r.world_to_pixel(p + np.asarray(run.outline_body) @ rot(th).T, s)


def test_load_fills_half_the_main_view_and_the_inset_shows_the_whole_trace(n10_dir):
    run = load_run(n10_dir)
    r = FollowRenderer(run, fps=2.0)
    x0, y0, x1, y1 = r.main_box
    ix0, iy0, ix1, iy1 = r.inset_box
    trace_px = np.zeros((r.size[1], r.size[0]), bool)
    for k in (0, r.n_frames // 2, r.n_frames - 1):
        img = r.render(k)
        s = r.state(float(r.times[k]))
        main = img[y0:y1, x0:x1].copy()
        main[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = 255  # the inset is not the view
        load = np.all(main == LOAD_FILL, axis=-1) | np.all(main == LOAD_EDGE, axis=-1)
        cols, rows = np.flatnonzero(load.any(axis=0)), np.flatnonzero(load.any(axis=1))
        width_px = cols[-1] - cols[0] + 1
        assert width_px >= 0.3 * (x1 - x0)
        # it is the load at its pose: the drawn extent is the outline's, within 3 px
        out = _outline_px(r, run, s)
        assert abs(cols[0] + x0 - out[:, 0].min()) < 3 and abs(cols[-1] + x0 - out[:, 0].max()) < 3
        assert abs(rows[0] + y0 - out[:, 1].min()) < 3 and abs(rows[-1] + y0 - out[:, 1].max()) < 3
        # and it is centred (the camera follows it)
        centre = 0.5 * (out.min(axis=0) + out.max(axis=0))
        assert np.all(np.abs(centre - [0.5 * (x0 + x1), 0.5 * (y0 + y1)]) < 0.12 * (x1 - x0))
        trace_px[iy0:iy1, ix0:ix1] |= np.all(img[iy0:iy1, ix0:ix1] == TRACE_COLOR, axis=-1)

    # the inset: the trace of C over the whole window, none of it clipped
    rows, cols = np.nonzero(trace_px)
    assert rows.size > 20
    assert ix0 + 2 < cols.min() and cols.max() < ix1 - 3 and iy0 + 2 < rows.min()
    assert rows.max() < iy1 - 3
    ends = r.inset_world_to_pixel(np.asarray(run.p_C)[[0, -1]])
    for px in ends:  # both ends of the trace are drawn (first and last frame)
        near = (np.abs(cols + 0.5 - px[0]) < 3) & (np.abs(rows + 0.5 - px[1]) < 3)
        assert near.any()
    world = np.asarray(run.p_C)
    span_w = world.max(axis=0) - world.min(axis=0)
    span_px = np.array([cols.max() - cols.min(), rows.max() - rows.min()])
    big = int(np.argmax(span_w))
    assert span_px[big] > 0.25 * (ix1 - ix0 if big == 0 else iy1 - iy0)


def test_labels_never_overlap_the_outline_and_the_force_key_is_drawn(n10_dir):
    run = load_run(n10_dir)
    r = FollowRenderer(run, fps=0.1)
    x0, y0, x1, y1 = r.main_box
    for k in range(0, r.n_frames, 2):
        img = r.render(k)
        s = r.state(float(r.times[k]))
        mask_img = Image.new("1", r.size, 0)
        ImageDraw.Draw(mask_img).polygon(
            [tuple(p) for p in _outline_px(r, run, s)], fill=1, outline=1
        )
        mask = np.asarray(mask_img)
        boxes = r.label_boxes(s)
        assert boxes.shape == (run.n, 4)
        for b in boxes:
            bx0, by0 = np.floor(b[:2]).astype(int)
            bx1, by1 = np.ceil(b[2:]).astype(int)
            assert x0 <= bx0 and bx1 <= x1 and y0 <= by0 and by1 <= y1
            assert not mask[by0 : by1 + 1, bx0 : bx1 + 1].any()
            # the label is drawn there (dark text pixels in its box)
            assert (img[by0 : by1 + 1, bx0 : bx1 + 1].max(axis=-1) < 80).any()
    # the force key: an arrow in the lower left of the main view, a round number of newtons
    assert r.force_key > 0 and r.force_px_per_n * r.force_key > 10
    corner = img[y1 - int(0.1 * (y1 - y0)) : y1, x0 : x0 + int(0.3 * (x1 - x0))]
    assert (np.all(corner == (50, 50, 50), axis=-1)).sum() > 20


def test_mp4_without_system_ffmpeg_decodes_back(n10_dir, tmp_path, monkeypatch):
    import imageio_ffmpeg

    monkeypatch.setenv("PATH", str(tmp_path))  # no ffmpeg on PATH
    monkeypatch.delenv("IMAGEIO_FFMPEG_EXE", raising=False)
    assert shutil.which("ffmpeg") is None
    out = tmp_path / "n10.mp4"
    size = (640, 360)
    info = animate_run(n10_dir, out, fps=10, speed=1.0, t_to=1.5, size=size)
    assert info.format == "mp4" and info.path == out and info.n_frames == 15
    assert info.size == size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["n10.mp4"]
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == size
    frames = list(reader)
    assert len(frames) == 15
    first = np.frombuffer(frames[0], np.uint8).reshape(size[1], size[0], 3)
    expected = FollowRenderer(n10_dir, fps=10, t_to=1.5, size=size).render(0)
    assert np.abs(first.astype(int) - expected).mean() < 6  # H.264 of the rendered frame


@pytest.mark.parametrize("duration", [5.0, 3600.0])
def test_default_speed_keeps_the_video_short(duration, tmp_path):
    run = synthetic_run(
        3,
        duration,
        duration / 200,
        v=(0.1, 0.0),
        omega=0.0,
        outline=rectangle(),
        contacts_body=[[-2.0, 0.0], [2.0, 0.0], [0.0, 1.1]],
        forces=1.0,
    )

    class Stop(Exception):
        pass

    seen = []

    def on_format(info):
        seen.append(info)
        raise Stop  # the frame count is known before rendering

    with pytest.raises(Stop):
        animate_run(run, tmp_path / "v.mp4", fps=25, on_format=on_format)
    (info,) = seen
    assert info.duration <= MAX_DEFAULT_VIDEO_S + 1e-9 <= 60.0
    assert info.duration == pytest.approx(min(duration, MAX_DEFAULT_VIDEO_S), abs=0.04)
    for d in (1.0, duration, 200.0, 1e6):
        assert default_speed(d) == max(1.0, d / MAX_DEFAULT_VIDEO_S)
    assert not list(tmp_path.iterdir())
