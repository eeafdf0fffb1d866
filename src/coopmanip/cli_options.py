"""Checks of command-line option values and output paths, shared by the ``coopmanip``
subcommands: each refuses a bad value with a one-line :class:`coopmanip.errors.OptionError`
or :class:`coopmanip.errors.OutputError` before any work is done."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["MAX_FRAMES", "check_frames", "check_number", "output_dir", "output_file", "write_text"]


#: most frames ``animate`` renders without being told otherwise (--speed, --from/--to)
MAX_FRAMES = 100_000


def check_number(
    option: str,
    value: float,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    integer: bool = False,
) -> None:
    """Refuse a non-finite or out-of-range option value (:class:`OptionError`)."""
    import math

    from coopmanip.errors import OptionError

    rng = []
    if lo is not None:
        rng.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        rng.append(f"<= {hi:g}")
    allowed = ("an integer" if integer else "a finite number") + (
        " " + " and ".join(rng) if rng else ""
    )
    ok = isinstance(value, int | float) and math.isfinite(value)
    ok = ok and (lo is None or (value > lo if lo_open else value >= lo))
    ok = ok and (hi is None or value <= hi)
    if not ok:
        raise OptionError(option, f"must be {allowed}, got {value!r}")


def output_file(path: str, option: str) -> Path:
    """A file to write: not empty, not a directory, in a directory that exists (or can be
    created) and is writable. Checked before any work is done."""
    import os

    from coopmanip.errors import OutputError

    if not str(path).strip():
        raise OutputError(f"{option}: empty path; give the file to write")
    p = Path(path)
    if p.is_dir() or str(path).endswith(("/", os.sep)):
        raise OutputError(f"{p}: is a directory; {option} takes a file name")
    parent = p.parent
    for anc in (parent, *parent.parents):
        if anc.exists():
            if not anc.is_dir():
                raise OutputError(f"{anc}: is a file, cannot create {p} under it")
            if not os.access(anc, os.W_OK | os.X_OK):
                raise OutputError(f"{anc}: not writable, cannot create {p}")
            break
    return p


def output_dir(path: str, option: str) -> Path:
    """A directory to write into: not empty, not an existing file."""
    from coopmanip.errors import OutputError

    if not str(path).strip():
        raise OutputError(f"{option}: empty path; give the directory to write")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{p}: is a file; {option} takes a directory")
    return p


def write_text(path: Path, text: str) -> None:
    """Write ``text`` through a temporary sibling and rename it into place."""
    import os

    from coopmanip.errors import OutputError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None


def check_frames(run, args: argparse.Namespace) -> None:
    """Refuse an animation of more than :data:`MAX_FRAMES` frames, giving the count."""
    import math

    from coopmanip.errors import OptionError
    from coopmanip.viz.animate import default_speed

    t0 = float(run.t[0]) if args.t_from is None else max(float(args.t_from), float(run.t[0]))
    t1 = float(run.t[-1]) if args.t_to is None else min(float(args.t_to), float(run.t[-1]))
    speed = default_speed(t1 - t0) if args.speed is None else args.speed
    if not all(math.isfinite(v) and v > 0 for v in (args.fps, speed)):
        return  # animate_run refuses these itself
    frames = (t1 - t0) / speed * args.fps
    if frames > MAX_FRAMES:
        need = (t1 - t0) * args.fps / MAX_FRAMES
        raise OptionError(
            "--speed",
            f"{speed:g} gives {frames:.4g} frames for {t1 - t0:g} s at {args.fps:g} fps "
            f"(at most {MAX_FRAMES}); use --speed >= {need:.3g} or a shorter --from/--to",
        )
