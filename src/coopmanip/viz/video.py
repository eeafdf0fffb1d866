"""Video writers of :mod:`coopmanip.viz.animate`: a streaming GIF89a writer and an MP4
(H.264) writer piping raw RGB frames to ``ffmpeg``. Both take a :class:`Renderer` (any
object with ``n_frames``, ``fps``, ``size``, ``prepare()`` and ``render(k)``, such as the
two views of :mod:`coopmanip.viz`) and render its frames one after the other.

MP4 (H.264) by piping raw RGB frames to the ``ffmpeg`` binary that the ``imageio-ffmpeg``
wheel ships (:func:`find_ffmpeg`; ``IMAGEIO_FFMPEG_EXE`` names another one), so no system
package is needed. GIF (only when asked for, ``-o x.gif``) by a small streaming GIF89a
writer that uses pillow to quantize (one global 256-colour palette) and LZW-encode each frame. Only
the changed rectangle of a frame is stored. No more than two frames are ever held in
memory: pillow's own ``save(append_images=...)`` accepts an iterator but keeps every
frame in a list until it writes the file (and merges identical consecutive frames,
which would break the frame count), so it is not used. The output is written to a
temporary sibling file and renamed when complete.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import uuid
from collections.abc import Callable
from io import BytesIO
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np

from coopmanip import signals
from coopmanip.errors import AnimationError

__all__ = ["GifStream", "Renderer", "find_ffmpeg", "gif_delays", "write_gif", "write_mp4"]


class Renderer(Protocol):
    """What the writers need of a frame renderer."""

    fps: float  #: frames per second of video
    size: tuple[int, int]  #: (width, height) in pixels, fixed once :meth:`prepare` ran

    @property
    def n_frames(self) -> int: ...

    def prepare(self) -> None:
        """Draw what does not move (idempotent); fixes :attr:`size`."""

    def render(self, k: int) -> np.ndarray:
        """Frame ``k`` as an ``(H, W, 3)`` uint8 RGB image."""
        ...


#: ``progress(done, total)`` after each frame
Progress = Callable[[int, int], None] | None


def find_ffmpeg() -> tuple[str, str]:
    """(path of an ffmpeg executable, one-line description of where it comes from).

    ``IMAGEIO_FFMPEG_EXE`` if set, else the binary bundled in the ``imageio-ffmpeg`` wheel
    (which also falls back to an ``ffmpeg`` on ``PATH``). Raises
    :class:`coopmanip.errors.AnimationError` when there is none."""
    try:
        import imageio_ffmpeg
    except ImportError:  # pragma: no cover - a declared dependency
        raise AnimationError(
            "cannot write MP4: the 'imageio-ffmpeg' package is not installed "
            "(pip install imageio-ffmpeg), or give -o with a .gif suffix"
        ) from None
    try:
        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as exc:
        raise AnimationError(
            f"cannot write MP4: no ffmpeg executable ({' '.join(str(exc).split())}); "
            "give -o with a .gif suffix for a GIF"
        ) from None
    if os.environ.get("IMAGEIO_FFMPEG_EXE"):
        return exe, f"ffmpeg at {exe} (IMAGEIO_FFMPEG_EXE)"
    return exe, f"ffmpeg {imageio_ffmpeg.get_ffmpeg_version()} from imageio-ffmpeg"


def _o16(v: int) -> bytes:
    return int(v).to_bytes(2, "little")


def _gif_image_data(p_img: Any) -> tuple[int, bytes]:
    """(interlace flag 0 or 0x40, LZW image data: min code size + sub-blocks + terminator)
    of a 'P' image, encoded by pillow as a one-frame GIF and cut out of it (plain GIF89a
    format parsing; pillow keeps the palette indices with ``optimize=False``)."""
    buf = BytesIO()
    p_img.save(buf, format="GIF", optimize=False, interlace=False)
    data = buf.getvalue()
    pos = 13
    packed = data[10]
    if packed & 0x80:
        pos += 3 * (2 ** ((packed & 7) + 1))
    while pos < len(data):
        tag = data[pos]
        if tag == 0x21:  # extension: label, then sub-blocks
            pos += 2
            while data[pos]:
                pos += data[pos] + 1
            pos += 1
        elif tag == 0x2C:  # image descriptor
            flags = data[pos + 9]
            pos += 10
            if flags & 0x80:
                pos += 3 * (2 ** ((flags & 7) + 1))
            start = pos
            pos += 1  # LZW minimum code size
            while data[pos]:
                pos += data[pos] + 1
            return flags & 0x40, data[start : pos + 1]
        else:
            break
    raise RuntimeError("pillow wrote an unexpected GIF structure")  # pragma: no cover


class GifStream:
    """Streaming GIF89a writer: one global palette, frames written as they come. A frame
    stores only the rectangle that changed since the previous one, with the unchanged
    pixels in it set to the transparent index (disposal "keep"), which LZW compresses well.
    The palette's last index (255) is reserved for transparency."""

    TRANSPARENT = 255

    def __init__(self, fh: IO[bytes], size: tuple[int, int], palette: bytes, loop: int = 0):
        self.fh = fh
        self.size = size
        self.palette = bytes(palette[:768]).ljust(768, b"\0")
        self.prev: np.ndarray | None = None
        self.count = 0
        w, h = size
        fh.write(b"GIF89a" + _o16(w) + _o16(h) + bytes([0xF7, 0, 0]) + self.palette)
        fh.write(b"!\xff\x0bNETSCAPE2.0\x03\x01" + _o16(loop) + b"\x00")

    def add(self, indices: np.ndarray, delay_cs: int) -> None:
        """Append a frame of palette indices (H, W) uint8, never using index 255."""
        from PIL import Image

        if self.prev is None:
            block, x0, y0, flags = indices, 0, 0, 0x04
        else:
            diff = indices != self.prev
            rows, cols = np.flatnonzero(diff.any(axis=1)), np.flatnonzero(diff.any(axis=0))
            if rows.size:
                y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
                block = np.where(diff[y0:y1, x0:x1], indices[y0:y1, x0:x1], self.TRANSPARENT)
            else:  # identical frame: still one frame (keeps the frame count and timing)
                x0, y0 = 0, 0
                block = np.full((1, 1), self.TRANSPARENT, dtype=np.uint8)
            flags = 0x04 | 0x01  # disposal: keep; transparency on
        self.prev = indices
        sub = Image.fromarray(np.ascontiguousarray(block, dtype=np.uint8), mode="P")
        sub.putpalette(self.palette)
        h, w = block.shape
        gce = b"!\xf9\x04" + bytes([flags]) + _o16(max(int(delay_cs), 0))
        gce += bytes([self.TRANSPARENT, 0])
        interlace, data = _gif_image_data(sub)
        desc = b"," + _o16(x0) + _o16(y0) + _o16(w) + _o16(h) + bytes([interlace])
        self.fh.write(gce + desc + data)
        self.count += 1

    def close(self) -> None:
        self.fh.write(b";")


def _pack(rgb: np.ndarray) -> np.ndarray:
    """24-bit colour keys of an (..., 3) uint8 image."""
    key = rgb[..., 0].astype(np.uint32) << 16
    key |= rgb[..., 1].astype(np.uint32) << 8
    key |= rgb[..., 2]
    return key


class _Quantizer:
    """Maps RGB frames to a fixed palette of 255 colours, exactly to the nearest colour.

    The palette is built from a few sample frames: their 96 most frequent colours exactly
    (background, load, text, lines), the rest from pillow's max-coverage quantizer
    (antialiasing shades). Each colour met is mapped once (nearest palette entry in RGB)
    and cached in a 2^24 lookup table, so a frame costs one table look-up per pixel.
    """

    N_COLOURS = 255  #: index 255 marks "not cached yet" in the table
    N_EXACT = 96

    def __init__(self, samples: list[np.ndarray]) -> None:
        from PIL import Image

        stacked = np.vstack(samples)
        keys, counts = np.unique(_pack(stacked).ravel(), return_counts=True)
        top = keys[np.argsort(-counts, kind="stable")[: self.N_EXACT]]
        exact = np.column_stack([(top >> 16) & 255, (top >> 8) & 255, top & 255])
        n_rest = self.N_COLOURS - exact.shape[0]
        rest = Image.fromarray(stacked).quantize(
            colors=n_rest, method=Image.Quantize.MAXCOVERAGE, dither=Image.Dither.NONE
        )
        extra = np.asarray(rest.getpalette() or [], dtype=np.int64).reshape(-1, 3)[:n_rest]
        pal = np.vstack([exact, extra]).astype(np.int64)
        pal = np.pad(pal, ((0, self.N_COLOURS - pal.shape[0]), (0, 0)), mode="edge")
        self.palette_rgb = pal.astype(np.uint8)  # (255, 3)
        self._pal = pal
        self._lut = np.full(1 << 24, 255, dtype=np.uint8)

    @property
    def palette_bytes(self) -> bytes:
        return np.vstack([self.palette_rgb, [[0, 0, 0]]]).astype(np.uint8).tobytes()

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        keys = _pack(rgb)
        idx = self._lut[keys]
        missing = idx == 255
        if missing.any():
            new = np.unique(keys[missing])
            cols = np.column_stack([(new >> 16) & 255, (new >> 8) & 255, new & 255])
            for j in range(0, new.shape[0], 64):  # chunks: bounded temporary memory
                c = cols[j : j + 64, None, :].astype(np.int64)
                d = ((c - self._pal[None]) ** 2).sum(axis=-1)
                self._lut[new[j : j + 64]] = np.argmin(d, axis=1).astype(np.uint8)
            idx = self._lut[keys]
        return idx


def gif_delays(n: int, fps: float) -> list[int]:
    """Per-frame delays in 1/100 s whose running sum tracks ``k * 100 / fps``."""
    edges = np.round(np.arange(n + 1) * (100.0 / fps)).astype(int)
    return np.diff(edges).tolist()


def _temp_sibling(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part")


def _frame(render: Callable[[int], np.ndarray], k: int) -> np.ndarray:
    """Frame ``k`` of ``render``, a Ctrl-C or SIGTERM that arrives meanwhile held until it
    is drawn (in the main thread): raised inside matplotlib's drawing, the interrupt can
    surface as one of matplotlib's errors instead (see ``viz.style.save_figure``)."""
    with signals.deferred():
        return render(k)


def write_gif(renderer: Renderer, path: Path, progress: Progress = None) -> None:
    """Write ``renderer``'s frames to the GIF ``path`` (through a temporary sibling)."""
    N = renderer.n_frames
    picks = sorted({0, N // 2, N - 1})
    quantize = _Quantizer([_frame(renderer.render, k) for k in picks])
    delays = gif_delays(N, renderer.fps)
    tmp = _temp_sibling(path)
    try:
        with open(tmp, "wb") as fh:
            gif = GifStream(fh, renderer.size, quantize.palette_bytes)
            for k in range(N):
                gif.add(quantize(_frame(renderer.render, k)), delays[k])
                if progress is not None:
                    progress(k + 1, N)
            gif.close()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_mp4(renderer: Renderer, path: Path, ffmpeg: str, progress: Progress = None) -> None:
    """Pipe ``renderer``'s frames to ``ffmpeg`` (H.264, MP4 at ``path``, through a temporary
    sibling); a failing ffmpeg is an :class:`AnimationError` with its message."""
    N = renderer.n_frames
    renderer.prepare()
    w, h = renderer.size
    # a renderer with its own RGBA buffer hands it over without a copy
    rgba = getattr(renderer, "render_rgba", None)
    tmp = _temp_sibling(path)
    cmd = [
        ffmpeg,
        "-hide_banner",
        "-loglevel",
        "error",
        "-y",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24" if rgba is None else "rgba",
        "-s",
        f"{w}x{h}",
        "-r",
        f"{renderer.fps:g}",
        "-i",
        "-",
        "-an",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-preset",
        "ultrafast",  # the encoder is the bottleneck: 2.4x veryfast's rate, ~2.8x the bytes
        "-crf",
        "20",
        "-movflags",
        "+faststart",
        "-f",
        "mp4",
        str(tmp),
    ]
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
        assert proc.stdin is not None
        try:
            try:
                for k in range(N):
                    frame = _frame(renderer.render if rgba is None else rgba, k)
                    proc.stdin.write(np.ascontiguousarray(frame).data)
                    if progress is not None:
                        progress(k + 1, N)
                proc.stdin.close()
            except BrokenPipeError:
                pass
            rc = proc.wait()
        except BaseException:
            proc.kill()
            proc.wait()
            tmp.unlink(missing_ok=True)
            raise
        if rc != 0 or not tmp.is_file():
            err.seek(0)
            msg = " ".join(err.read().decode("utf-8", "replace").split())[-400:]
            tmp.unlink(missing_ok=True)
            raise AnimationError(f"ffmpeg ({ffmpeg}) failed with exit status {rc}: {msg}")
    os.replace(tmp, path)
