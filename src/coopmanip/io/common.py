"""What every export shares: the run to export, the checked output path, and writing it
atomically (through a temporary sibling renamed when complete)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from coopmanip.errors import CoopmanipError
from coopmanip.results import RunResult, load_run

__all__ = ["atomic_output", "export_target"]


def export_target(
    run_or_dir: RunResult | str | os.PathLike, out: str | os.PathLike, suffix: str, what: str
) -> tuple[RunResult, Path]:
    """The run (read from its directory if need be) and the output path, which must end
    with ``suffix`` (e.g. ``".mcap"``; ``what`` names the export in the error); its parent
    directory is created."""
    run = run_or_dir if isinstance(run_or_dir, RunResult) else load_run(run_or_dir)
    path = Path(out)
    if path.suffix.lower() != suffix:
        raise CoopmanipError(f"-o must end with {suffix} for {what}, got {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    return run, path


@contextmanager
def atomic_output(out: Path) -> Iterator[Path]:
    """Yield a temporary sibling of ``out`` to write; rename it to ``out`` when the block
    completes, remove it if the block fails. An OS error becomes a one-line
    :class:`CoopmanipError` naming ``out``."""
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    try:
        yield tmp
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CoopmanipError(f"{out}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
