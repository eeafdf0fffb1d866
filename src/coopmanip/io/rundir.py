"""Safe run directories: nothing half-written, nothing overwritten by accident, no mixed
results.

A run is written into a hidden *staging* sibling of its run directory and moved into place
in one step when it is complete (or was interrupted and its partial results were saved);
an older run at that place survives until the new one exists::

    from coopmanip.io.rundir import staged_run_dir

    with staged_run_dir("out/n10", overwrite=False) as tmp:   # checks + probes "out/n10"
        save_run(tmp, run)                                   # write everything into tmp
    # now "out/n10" is the new run (the old one, if any, is gone)

Before anything is computed, :func:`staged_run_dir` (and :func:`check_output_dir` on its
own) refuses what cannot work: an empty name, a path that is a file, a name too long for
the file system, an unwritable parent, a non-empty directory without ``overwrite``, too
little free space for an estimated size. It probes the location by creating the staging
directory and writing, syncing and removing a probe file in it.

Staging directories are named ``.coopmanip-staging.<name>.<pid>.<hex>`` (and a replaced
run, while it is removed, ``.coopmanip-old.<name>.<pid>.<hex>``) beside the run directory.
Those of processes that no longer exist (killed with SIGKILL, power loss) are removed by
:func:`sweep_stale` at the next use of the same parent directory; a replaced run whose new
run never arrived is put back.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

from coopmanip import signals
from coopmanip.errors import OutputError, RunDirError

__all__ = [
    "STAGING_PREFIX",
    "OLD_PREFIX",
    "check_output_dir",
    "probe_writable",
    "staged_run_dir",
    "sweep_stale",
    "swap_in",
]

STAGING_PREFIX = ".coopmanip-staging."
OLD_PREFIX = ".coopmanip-old."
#: characters of the run directory's name kept in a staging name (names stay < 255 bytes)
_NAME_KEEP = 96


def _errno_text(exc: OSError) -> str:
    return exc.strerror or errno.errorcode.get(exc.errno or 0, type(exc).__name__)


def _tag(name: str) -> str:
    return name[:_NAME_KEEP]


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


def _owner_pid(entry: str) -> int | None:
    """The pid in ``<prefix><name>.<pid>.<hex>``, or None."""
    parts = entry.rsplit(".", 2)
    if len(parts) != 3 or not parts[1].isdigit():
        return None
    return int(parts[1])


def sweep_stale(out: str | os.PathLike) -> list[Path]:
    """Remove the staging directories left beside ``out`` by dead processes; put back a
    replaced run if its replacement never arrived. Returns the paths removed."""
    out = Path(out)
    parent = out.parent
    removed: list[Path] = []
    try:
        entries = os.listdir(parent)
    except OSError:
        return removed
    tag = _tag(out.name)
    for entry in sorted(entries):
        for prefix in (STAGING_PREFIX, OLD_PREFIX):
            if not entry.startswith(prefix + tag + "."):
                continue
            if entry[len(prefix) :].rsplit(".", 2)[0] != tag:
                continue
            pid = _owner_pid(entry)
            if pid is None or _pid_alive(pid):
                continue
            path = parent / entry
            if prefix == OLD_PREFIX and not out.exists() and len(out.name) <= _NAME_KEEP:
                with contextlib.suppress(OSError):
                    os.rename(path, out)  # the new run never arrived: the old one is back
                    continue
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


def probe_writable(directory: Path, size: int = 4096) -> None:
    """Create, write ``size`` bytes to, fsync and remove a probe file in ``directory``;
    raise :class:`OutputError` naming the directory if any step fails."""
    probe = directory / f".coopmanip-probe.{os.getpid()}.{uuid.uuid4().hex[:8]}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, b"\0" * size)
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(probe)
        raise OutputError(f"{directory}: cannot write there ({_errno_text(exc)})") from None
    try:
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{directory}: cannot remove a file there ({_errno_text(exc)})") from None


def check_output_dir(
    out: str | os.PathLike, *, overwrite: bool = False, need_bytes: int = 0, what: str = "--out"
) -> Path:
    """Check, without writing, that ``out`` can become a run directory; return it absolute.

    Raises :class:`OutputError` / :class:`RunDirError` (one line, naming the path) for an
    empty name, a path that is a file, a name longer than the file system allows, a
    missing or unwritable parent that cannot be created, a non-empty directory without
    ``overwrite`` and less free space than ``need_bytes``.
    """
    text = os.fspath(out)
    if not str(text).strip():
        raise OutputError(f"{what}: empty path; give the run directory to write")
    path = Path(text).expanduser().absolute()
    if path.name in ("", ".", ".."):
        path = path.resolve()
    parent = path.parent
    try:
        name_max = os.pathconf(parent if parent.is_dir() else "/", "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    for part in path.parts:
        if len(os.fsencode(part)) > name_max:
            raise OutputError(
                f"{what}: the name {part[:40]!r}... has {len(os.fsencode(part))} bytes; this "
                f"file system allows {name_max}"
            )
    try:
        if path.exists() and not path.is_dir():
            raise OutputError(f"{path}: exists and is not a directory (expected a run directory)")
        for anc in (parent, *parent.parents):
            if anc.exists():
                if not anc.is_dir():
                    raise OutputError(f"{anc}: is a file, cannot create {path} under it")
                break
    except OSError as exc:
        raise OutputError(f"{path}: cannot be used ({_errno_text(exc)})") from None
    if path.is_dir() and not overwrite:
        try:
            entries = [e for e in os.listdir(path)]
        except OSError as exc:
            raise OutputError(f"{path}: cannot be listed ({_errno_text(exc)})") from None
        if entries:
            raise RunDirError(
                f"{path}: run directory is not empty ({len(entries)} entries); "
                "give --overwrite to replace it, or choose another --out"
            )
    if need_bytes > 0:
        anc = next(a for a in (parent, *parent.parents) if a.exists())
        with contextlib.suppress(OSError):
            free = shutil.disk_usage(anc).free
            if free < need_bytes:
                raise OutputError(
                    f"{anc}: {free / 2**20:.1f} MiB free, the run needs about "
                    f"{need_bytes / 2**20:.1f} MiB"
                )
    return path


def _rename_exchange(a: Path, b: Path) -> bool:
    """Atomically exchange two paths (Linux ``renameat2(RENAME_EXCHANGE)``); False if the
    system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    return rc == 0


def swap_in(staging: Path, out: Path) -> None:
    """Move the finished ``staging`` directory to ``out``; a run already at ``out`` is
    replaced in one step where the system allows it (else it is moved aside first, and put
    back by :func:`sweep_stale` if this process dies between the two renames). Interrupt
    signals are deferred until the swap is done."""
    with signals.deferred():
        _swap_in(staging, out)


def _swap_in(staging: Path, out: Path) -> None:
    try:
        os.rename(staging, out)  # out absent or an empty directory: one step
        return
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise OutputError(
                f"{out}: cannot move the run into place ({_errno_text(exc)})"
            ) from None
    if _rename_exchange(staging, out):
        # the old run is now at ``staging``; rename it so a sweep never restores it
        old = out.parent / f"{OLD_PREFIX}{_tag(out.name)}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        try:
            os.rename(staging, old)
        except OSError:
            old = staging
        shutil.rmtree(old, ignore_errors=True)
        return
    old = out.parent / f"{OLD_PREFIX}{_tag(out.name)}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
    try:
        os.rename(out, old)
        os.rename(staging, out)
    except OSError as exc:
        raise OutputError(f"{out}: cannot move the run into place ({_errno_text(exc)})") from None
    shutil.rmtree(old, ignore_errors=True)


def _drop_unfinished(staging: Path) -> None:
    """Remove the temporary files of writes that never finished (``.<name>.<...>.tmp``:
    every writer of this package renames its temporary file into place when it is done, so
    one still present belongs to a write that was cut short, e.g. a killed figure worker)."""
    for tmp in staging.rglob(".*.tmp"):
        with contextlib.suppress(OSError):
            tmp.unlink()


def _has_saved_run(d: Path) -> bool:
    from coopmanip.results import METRICS_FILE, TRAJECTORY_FILE

    return (d / TRAJECTORY_FILE).is_file() and (d / METRICS_FILE).is_file()


@contextlib.contextmanager
def staged_run_dir(
    out: str | os.PathLike,
    overwrite: bool = False,
    *,
    need_bytes: int = 0,
    keep_on_error: Callable[[Path], bool] = _has_saved_run,
) -> Iterator[Path]:
    """Yield a fresh, empty staging directory to write a run into; on exit move it to ``out``.

    Checks ``out`` first (:func:`check_output_dir`), removes stale staging directories
    (:func:`sweep_stale`), creates the staging sibling and probes it
    (:func:`probe_writable`). On normal exit the staging directory replaces ``out``. If the
    block raises (Ctrl-C, SIGTERM, an error), the staging directory is moved into place only
    if ``keep_on_error(staging)`` (default: it holds ``trajectory.npz`` and
    ``metrics.json``, i.e. partial results were saved); otherwise it is removed and ``out``
    is left as it was. The exception propagates either way.
    """
    path = check_output_dir(out, overwrite=overwrite, need_bytes=need_bytes)
    sweep_stale(path)
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{parent}: cannot create it ({_errno_text(exc)})") from None
    staging = parent / f"{STAGING_PREFIX}{_tag(path.name)}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
    try:
        staging.mkdir()
    except OSError as exc:
        raise OutputError(
            f"{parent}: cannot create a directory there ({_errno_text(exc)})"
        ) from None
    try:
        probe_writable(staging)
    except BaseException:
        with signals.deferred():  # a signal must not cut the clean-up short
            shutil.rmtree(staging, ignore_errors=True)
        raise
    try:
        yield staging
    except BaseException:
        with signals.deferred():
            try:
                if keep_on_error(staging):
                    _drop_unfinished(staging)
                    _swap_in(staging, path)
            finally:
                shutil.rmtree(staging, ignore_errors=True)
        raise
    with signals.deferred():
        try:
            _drop_unfinished(staging)
            _swap_in(staging, path)
        finally:
            if staging.exists():
                shutil.rmtree(staging, ignore_errors=True)
