"""``coopmanip export DIR -o FILE``: a run directory as MCAP (ROS 2) or Parquet.

The format follows the suffix of ``-o`` (``.mcap``: :mod:`coopmanip.io.mcap_export`,
``.parquet``: :mod:`coopmanip.io.parquet_export`) or ``--format``; a suffix that does not
match the format is an error (nothing is written under another name).
:func:`export_run_dir` is what ``run --format mcap`` calls after writing the run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from coopmanip.errors import CoopmanipError

__all__ = ["FORMATS", "add_parser", "export", "export_run_dir"]

#: format -> file suffix
FORMATS: dict[str, str] = {"mcap": ".mcap", "parquet": ".parquet"}


def export(
    directory: str | Path, out: str | Path, fmt: str | None = None, *, quiet: bool = True
) -> Path:
    """Export the run directory ``directory`` to ``out`` in ``fmt`` (default: from the
    suffix of ``out``); return the written path."""
    out = Path(out)
    suffix = out.suffix.lower()
    if fmt is None:
        fmt = next((f for f, s in FORMATS.items() if s == suffix), None)
        if fmt is None:
            raise CoopmanipError(
                f"-o {str(out)!r}: cannot tell the format from the suffix; use .mcap or "
                ".parquet (or --format mcap|parquet)"
            )
    if fmt not in FORMATS:
        raise CoopmanipError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if suffix != FORMATS[fmt]:
        raise CoopmanipError(f"-o {str(out)!r} does not end with {FORMATS[fmt]} (--format {fmt})")
    from coopmanip.results import load_run

    run = load_run(directory)
    if fmt == "mcap":
        from coopmanip.io.mcap_export import export_mcap

        progress, close = _bar("export", quiet)
        try:
            return export_mcap(run, out, progress=progress)
        finally:
            close()
    from coopmanip.io.parquet_export import export_parquet

    return export_parquet(run, out)


def export_run_dir(
    directory: str | Path, formats: list[str] | None, *, quiet: bool = True
) -> list[Path]:
    """Write ``DIR/run.<suffix>`` for each format in ``formats`` (``run --format``);
    return the paths."""
    paths = []
    for fmt in dict.fromkeys(formats or []):
        if fmt not in FORMATS:
            raise CoopmanipError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        paths.append(export(directory, Path(directory) / f"run{FORMATS[fmt]}", fmt, quiet=quiet))
        if not quiet:
            print(f"wrote {paths[-1]}")
    return paths


def _bar(desc: str, quiet: bool):
    if quiet:
        return None, lambda: None
    from coopmanip.progress import bar as progress

    bar = progress(desc, "sample", total=None, delay=1.0)

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    return update, bar.close


def _cmd_export(args: argparse.Namespace) -> int:
    path = export(args.dir, args.out, args.format, quiet=args.quiet)
    if not args.quiet:
        print(f"wrote {path}")
    return 0


def add_parser(sub) -> None:
    """Add ``export`` to the ``coopmanip`` sub-parsers."""
    p = sub.add_parser(
        "export",
        help="export a run directory as MCAP (ROS 2: Foxglove, PlotJuggler, ros2 bag) or "
        "Parquet (one row per sample and robot)",
    )
    p.add_argument("dir", help="run directory (written by 'run')")
    p.add_argument("--out", "-o", required=True, metavar="FILE", help="run.mcap or run.parquet")
    p.add_argument(
        "--format", choices=tuple(FORMATS), default=None, help="default: from the suffix of -o"
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=_cmd_export)
