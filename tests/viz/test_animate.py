"""Animation of a run: frame count and timing, drawn pose, GIF/MP4 writers, errors, CLI."""

from __future__ import annotations

import io
import os
import stat
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from PIL import Image

from builders import ERROR_DIRECTION, rot, synthetic_run
from coopmanip.cli import main
from coopmanip.errors import AnimationError
from coopmanip.results import TRAJECTORY_FILE, RunFormatError, RunResult, save_run
from coopmanip.viz import follow, video
from coopmanip.viz.animate import animate_run
from coopmanip.viz.frames import frame_times, phase_label
from coopmanip.viz.whole import FrameRenderer, render_frame

SMALL = (320, 200)  # frame size used by the fast tests


def make_run(duration: float = 2.0, dt: float = 0.01, *, phases: bool = True) -> RunResult:
    """A load translating and turning, an estimation phase (Steps 1-3) then control."""
    n, tc = 4, 0.5 * duration
    rng = np.random.default_rng(3)

    def forces(t):
        return np.where(t[:, None, None] >= tc, 3.0, 0.0) + 0.2 * rng.normal(size=(t.size, n, 2))

    def phase(t):
        # 0-based paper steps: 0, 1, 2 during estimation, 3 from t_control on
        phase = np.clip((3 * t / tc).astype(np.int64), 0, 3)[:, None].repeat(n, axis=1)
        phase[(t > 0.34 * tc) & (t < 0.4 * tc), 0] -= 1  # robot 1 lags behind for a while
        return phase

    return synthetic_run(
        n,
        duration,
        dt,
        v=(0.5, 0.2),
        omega=0.4,
        p0=(0.3, -0.2),
        theta0=0.2,
        outline=[[-1.0, -0.5], [1.2, -0.5], [1.2, 0.6], [-1.0, 0.6]],  # C off-centre
        contacts_body=[[-1.0, -0.3], [1.2, -0.4], [1.2, 0.5], [-1.0, 0.4]],
        forces=forces,
        ref_error=0.2 * ERROR_DIRECTION,
        ref_rate=4.0,
        t_control=tc,
        phase=phase if phases else None,
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("anim") / "run"
    save_run(d, make_run())
    return d


# ----------------------------------------------------------------------------------------
# frame times
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("duration", "fps", "speed", "expected"),
    [(5.0, 25, 1.0, 125), (2.0, 10, 1.0, 20), (5.0, 25, 2.0, 62), (2.0, 10, 0.5, 40)],
)
def test_frame_count_is_duration_times_fps_over_speed(duration, fps, speed, expected):
    times = frame_times(1.0, 1.0 + duration, fps, speed)
    assert times.shape == (expected,)
    assert times[0] == 1.0
    np.testing.assert_allclose(np.diff(times), speed / fps)
    assert times[-1] < 1.0 + duration


def test_phase_labels():
    run = make_run()  # phase 0..2 (Steps 1-3) before t_control = 1 s, then 3
    t = np.asarray(run.t)
    assert phase_label(run, 0) == "estimation step 1"
    lag = int(np.flatnonzero((t > 0.35) & (t < 0.39))[0])
    assert phase_label(run, lag) == "estimation step 1 to step 2"
    assert phase_label(run, run.K - 1) == "control"
    run.phase = np.asarray(run.phase).copy()
    run.phase[5] = [3, 4, 4, 4]
    run.phase[6] = 4
    assert phase_label(run, 5) == "estimation step 4 to done"
    assert phase_label(run, 6) == "estimation done"
    run.t_control = None
    assert phase_label(run, 0) == "control (estimation step 1)"
    bare = make_run(phases=False)
    assert phase_label(bare, 0) == "estimation"
    bare.t_control = None
    assert phase_label(bare, 0) == "control"


# ----------------------------------------------------------------------------------------
# acceptance: a GIF of the right length that shows the motion
# ----------------------------------------------------------------------------------------


@pytest.mark.slow(20)
def test_gif_frame_count_and_motion(run_dir, tmp_path):
    calls = []
    info = animate_run(
        run_dir,
        tmp_path / "run.gif",
        fps=10,
        size=SMALL,
        progress=lambda done, total: calls.append((done, total)),
        view="whole",
    )
    assert info.format == "gif" and info.path == tmp_path / "run.gif"
    assert info.n_frames == 20  # 2 s x 10 fps / 1
    assert calls == [(k, 20) for k in range(1, 21)]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left

    with Image.open(info.path) as gif:
        assert gif.n_frames == 20
        assert gif.size == SMALL
        assert gif.info["duration"] == 100  # ms per frame at 10 fps
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).astype(int)
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB")).astype(int)

    # the GIF holds the rendered frames (up to palette rounding)
    renderer = FrameRenderer(run_dir, fps=10, size=SMALL)
    for k, image in ((0, first), (19, last)):
        assert np.abs(image - renderer.render(k)).mean() < 1.0

    # the region swept by the load differs between the first and the last frame
    s0, s1 = renderer.state(renderer.times[0]), renderer.state(renderer.times[-1])
    px = renderer.world_to_pixel(np.vstack([s0["outline"], s1["outline"]]))
    x0, y0 = np.floor(px.min(axis=0)).astype(int)
    x1, y1 = np.ceil(px.max(axis=0)).astype(int)
    region = (slice(max(y0, 0), y1), slice(max(x0, 0), x1))
    changed = np.any(first[region] != last[region], axis=-1)
    assert changed.mean() > 0.2


def test_speed_and_window_subsample(run_dir, tmp_path):
    info = animate_run(
        run_dir, tmp_path / "w.gif", fps=20, speed=2.0, t_from=0.5, t_to=1.5, size=SMALL
    )
    assert info.n_frames == 10  # 1 s x 20 fps / 2
    with Image.open(info.path) as gif:
        assert gif.n_frames == 10


@pytest.mark.slow(20)
def test_gif_memory_does_not_grow_with_frames(run_dir, tmp_path):
    """Frames are streamed: 15 more frames cost far less memory than 15 frames."""
    import gc
    import tracemalloc

    size = (480, 300)
    FrameRenderer(run_dir, fps=10, size=size).render(0)  # warm caches (fonts, imports)
    peaks = []
    for t_to in (0.5, 2.0):  # 5 and 20 frames
        gc.collect()
        tracemalloc.start()
        animate_run(run_dir, tmp_path / f"m{t_to}.gif", fps=10, t_to=t_to, size=size)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    frame_bytes = size[0] * size[1] * 3
    assert peaks[1] - peaks[0] < 4 * frame_bytes  # holding them would take 15


def test_gif_delays_keep_the_frame_rate():
    delays = video.gif_delays(30, 30.0)  # 3.33 cs per frame
    assert set(delays) <= {3, 4}
    assert sum(delays) == 100


def test_gif_stream_roundtrip_exact():
    rng = np.random.default_rng(0)
    palette = rng.integers(0, 256, 768, dtype=np.uint8)
    a = rng.integers(0, 255, (40, 60), dtype=np.uint8)
    b = a.copy()
    b[5:12, 20:33] = rng.integers(0, 255, (7, 13))
    frames = [a, b, b, a]
    buf = io.BytesIO()
    gif = video.GifStream(buf, (60, 40), palette.tobytes())
    for f in frames:
        gif.add(f, 4)
    gif.close()
    colours = palette.reshape(256, 3)
    with Image.open(io.BytesIO(buf.getvalue())) as im:
        assert im.n_frames == len(frames)
        for k, f in enumerate(frames):
            im.seek(k)
            np.testing.assert_array_equal(np.asarray(im.convert("RGB")), colours[f])


# ----------------------------------------------------------------------------------------
# acceptance: the drawn load pose matches the trajectory
# ----------------------------------------------------------------------------------------


def _polygon_centroid(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)


@pytest.mark.parametrize("k", [0, 150])
def test_drawn_load_pose_matches_trajectory(k):
    run = make_run()
    renderer = FrameRenderer(run, size=(640, 400))
    for name, artist in renderer.artists.items():  # keep only the load, in a unique colour
        for a in artist if isinstance(artist, list) else [artist]:
            a.set_visible(name == "load")
    load = renderer.artists["load"]
    load.set_facecolor((1.0, 0.0, 1.0))
    load.set_edgecolor("none")
    load.set_antialiased(False)
    image = renderer.render_sample(k)

    mask = np.all(image == [255, 0, 255], axis=-1)
    assert mask.sum() > 500
    rows, cols = np.nonzero(mask)
    centroid_px = np.array([cols.mean() + 0.5, rows.mean() + 0.5])

    # the outline from p_C, theta and the body-frame outline (not the renderer's own state)
    outline = np.asarray(run.p_C)[k] + np.asarray(run.outline_body) @ rot(run.theta[k]).T
    expected = renderer.world_to_pixel(_polygon_centroid(outline))
    assert np.linalg.norm(centroid_px - expected) < 2.0
    # the body-frame outline's area centroid is not C here, so this also checks theta
    assert np.linalg.norm(_polygon_centroid(outline) - np.asarray(run.p_C)[k]) > 0.05


def test_interpolated_pose_between_samples():
    run = make_run()
    renderer = FrameRenderer(run, size=SMALL)
    s = renderer.state(0.105)
    np.testing.assert_allclose(s["p_C"], 0.5 * (run.p_C[10] + run.p_C[11]))
    np.testing.assert_allclose(s["theta"], 0.5 * (run.theta[10] + run.theta[11]))
    np.testing.assert_array_equal(s["forces"], run.forces[10])  # zero-order hold
    assert renderer.state(3 * 0.04)["i"] == 12  # frame time 0.12000000000000001 -> sample 12


def test_render_frame_shape_and_change():
    run = make_run()
    a = render_frame(run, k=0, size=SMALL)
    b = render_frame(run, 1.9, size=SMALL)
    assert a.shape == (SMALL[1], SMALL[0], 3) and a.dtype == np.uint8
    assert np.any(a != b)
    with pytest.raises(ValueError, match="not both"):
        render_frame(run, 1.0, k=3)


def test_a_whole_view_frame_draws_its_moving_title_in_the_paper_fonts():
    """The moving artists (the title among them) are drawn in the paper style however the
    caller's rcParams are set: a frame rendered under the default rcParams is the frame
    rendered inside ``paper_style``, pixel for pixel (matplotlib picks fonts when it draws)."""
    from coopmanip.viz.style import paper_style

    renderer = FrameRenderer(make_run(), size=SMALL)
    outside = renderer.render(3)
    with paper_style():
        inside = renderer.render(3)
    assert np.array_equal(outside, inside)


# ----------------------------------------------------------------------------------------
# writers: format choice, ffmpeg
# ----------------------------------------------------------------------------------------


def test_mp4_without_ffmpeg_is_an_error_and_writes_nothing(run_dir, tmp_path, monkeypatch):
    def missing():
        raise AnimationError("cannot write MP4: no ffmpeg executable")

    monkeypatch.setattr(video, "find_ffmpeg", missing)
    with pytest.raises(AnimationError, match="cannot write MP4"):
        animate_run(run_dir, tmp_path / "run.mp4", fps=5, size=SMALL)
    with pytest.raises(AnimationError, match="GIF only"):
        animate_run(run_dir, tmp_path / "run.mp4", fps=5, size=SMALL, writer="pillow")
    assert not list(tmp_path.iterdir())  # no GIF under another name, no temp file


FAKE_FFMPEG = """\
#!{python}
import sys
args = sys.argv[1:]
size = args[args.index("-s") + 1]
w, h = (int(v) for v in size.split("x"))
bpp = 4 if args[args.index("-pix_fmt") + 1] == "rgba" else 3
data = sys.stdin.buffer.read()
with open(args[-1], "wb") as fh:
    fh.write(("FAKE %d %d %d\\n" % (w, h, len(data) // (bpp * w * h))).encode())
"""


def test_mp4_streams_raw_frames_to_ffmpeg(run_dir, tmp_path, monkeypatch):
    exe = tmp_path / "bin" / "ffmpeg"
    exe.parent.mkdir()
    exe.write_text(textwrap.dedent(FAKE_FFMPEG.format(python=sys.executable)))
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(exe))
    info = animate_run(run_dir, tmp_path / "run.mp4", fps=5, size=SMALL)
    assert info.format == "mp4" and info.path == tmp_path / "run.mp4"
    assert str(exe) in info.reason
    assert (tmp_path / "run.mp4").read_text() == f"FAKE {SMALL[0]} {SMALL[1]} 10\n"


def test_failing_ffmpeg_is_reported(run_dir, tmp_path, monkeypatch):
    exe = tmp_path / "ffmpeg"
    exe.write_text("#!/bin/sh\necho 'Unknown encoder libx264' >&2\nexit 1\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(exe))
    with pytest.raises(AnimationError, match="Unknown encoder libx264"):
        animate_run(run_dir, tmp_path / "run.mp4", fps=5, size=SMALL)
    assert not (tmp_path / "run.mp4").exists()


# ----------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------


def test_missing_and_corrupt_dir(tmp_path):
    with pytest.raises(RunFormatError, match="does not exist"):
        animate_run(tmp_path / "nope", tmp_path / "a.gif")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / TRAJECTORY_FILE).write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(RunFormatError, match="trajectory.npz"):
        animate_run(bad, tmp_path / "a.gif")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fps": 0}, r"--fps must be a finite number > 0"),
        ({"fps": float("nan")}, r"--fps"),
        ({"speed": -1.0}, r"--speed must be a finite number > 0"),
        ({"t_from": 1.5, "t_to": 1.0}, r"--from \(1\.5 s\) must be < --to \(1 s\)"),
        ({"t_from": -1.0}, r"--from must be in \[0, 2\] s"),
        ({"t_to": 9.0}, r"--to must be in \[0, 2\] s"),
        ({"t_from": 1.0, "t_to": 1.01}, r"shorter than one frame"),
        ({"fps": 60}, r"--fps must be <= 50 for a GIF"),
    ],
)
def test_bad_options(run_dir, tmp_path, kwargs, match):
    with pytest.raises(AnimationError, match=match) as exc:
        animate_run(run_dir, tmp_path / "a.gif", size=SMALL, **kwargs)
    assert isinstance(exc.value, ValueError)
    assert not list(tmp_path.iterdir())


def test_bad_output_suffix(run_dir, tmp_path):
    with pytest.raises(AnimationError, match=r"\.mp4 or \.gif"):
        animate_run(run_dir, tmp_path / "a.avi")


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------


def test_cli_animate_writes_gif(run_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(follow, "FOLLOW_SIZE", SMALL)
    out = tmp_path / "v.gif"
    code = main(["animate", str(run_dir), "-o", str(out), "--fps", "5", "--from", "1"])
    assert code == 0
    stdout = capsys.readouterr().out
    assert "format: GIF: -o ends with .gif" in stdout
    assert f"wrote {tmp_path / 'v.gif'} (5 frames" in stdout
    with Image.open(tmp_path / "v.gif") as gif:
        assert gif.n_frames == 5


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--fps", "0"], "--fps must be a finite number > 0"),
        (["--speed", "0"], "--speed must be a finite number > 0"),
        (["--from", "1", "--to", "0.5"], "--from (1 s) must be < --to (0.5 s)"),
        (["--to", "99"], "--to must be in [0, 2] s"),
    ],
)
def test_cli_bad_options_exit_2(run_dir, tmp_path, capsys, args, match):
    code = main(["animate", str(run_dir), "-o", str(tmp_path / "a.gif"), *args])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("coopmanip: error: ") and match in err[0]


@pytest.mark.slow(15)
def test_cli_missing_and_corrupt_dir_subprocess(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / TRAJECTORY_FILE).write_bytes(b"not an npz")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    for target, needle in ((tmp_path / "nope", "does not exist"), (bad, "trajectory.npz")):
        proc = subprocess.run(
            [sys.executable, "-m", "coopmanip.cli", "animate", str(target)],
            capture_output=True,
            text=True,
            env=env,
            timeout=60,
        )
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("coopmanip: error: ")
        assert needle in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.parametrize("fmt", ["gif", "mp4"])
def test_an_interrupt_while_a_frame_is_drawn_comes_after_it(tmp_path, fmt):
    """A Ctrl-C that arrives while a frame is drawn (inside matplotlib it could surface as
    one of matplotlib's errors) is raised as KeyboardInterrupt once that frame is done;
    no later frame is drawn and no file or temporary file is left."""
    import signal

    drawn: list[int] = []

    class Interrupted:
        fps, size, n_frames = 10.0, (32, 24), 8

        def prepare(self) -> None:
            pass

        def render(self, k: int) -> np.ndarray:
            if k == 3:
                signal.raise_signal(signal.SIGINT)
            drawn.append(k)
            return np.full((24, 32, 3), 20 * k, dtype=np.uint8)

    out = tmp_path / f"x.{fmt}"
    with pytest.raises(KeyboardInterrupt):
        if fmt == "gif":
            video.write_gif(Interrupted(), out)
        else:
            video.write_mp4(Interrupted(), out, video.find_ffmpeg()[0])
    assert drawn[-1] == 3  # the frame the interrupt came in was finished, and no later one
    assert list(tmp_path.iterdir()) == []
