"""Progress of long work on stderr: a tqdm bar on a terminal, plain lines in a log.

A tqdm bar redraws itself with carriage returns about ten times a second, which on a
terminal is what one wants; written to a file (a batch job's log, ``2> run.log``) it
becomes one line of megabytes. When stderr is not a terminal, :func:`bar` returns a
:class:`LogBar` instead, which prints a whole line at most every
``COOPMANIP_PROGRESS_EVERY`` seconds (default :data:`LOG_EVERY`), and one when the work
ends if it printed any before.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any, TextIO

__all__ = ["LOG_EVERY", "LogBar", "bar"]

#: seconds between two progress lines in a log (not a terminal)
LOG_EVERY = 30.0


def _log_every() -> float:
    try:
        every = float(os.environ.get("COOPMANIP_PROGRESS_EVERY", LOG_EVERY))
    except ValueError:
        return LOG_EVERY
    return every if every >= 0.0 else LOG_EVERY


def _count(x: float) -> str:
    for div, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.3g}{suffix}"
    return f"{x:g}"


class LogBar:
    """The part of tqdm's interface the commands use (``n``, ``total``, ``update``,
    ``set_postfix_str``, ``close``), written as whole lines: ``desc: 45% (90k/200k step),
    12 s`` at most every ``every`` seconds, nothing for work shorter than ``delay``."""

    def __init__(
        self,
        desc: str,
        unit: str,
        total: int | None = None,
        initial: int = 0,
        delay: float = 0.0,
        every: float | None = None,
        file: TextIO | None = None,
    ) -> None:
        self.desc = desc
        self.unit = unit
        self.total = total
        self.n = initial
        self.postfix = ""
        self.every = _log_every() if every is None else every
        self.file = file
        self._start = time.monotonic()
        self._first = self._start + max(delay, self.every)
        self._last = None if self.every > 0 else self._start
        self._printed = False
        self._closed = False

    def _line(self) -> str:
        took = time.monotonic() - self._start
        if self.total:
            done = f"{100.0 * self.n / self.total:.0f}% ({_count(self.n)}/{_count(self.total)}"
        else:
            done = f"({_count(self.n)}"
        post = f", {self.postfix}" if self.postfix else ""
        return f"{self.desc}: {done} {self.unit}), {took:.0f} s{post}"

    def _print(self) -> None:
        print(self._line(), file=self.file or sys.stderr, flush=True)
        self._printed = True

    def update(self, k: int = 1) -> None:
        """Count ``k`` more units done; print a line if one is due."""
        self.n += k
        now = time.monotonic()
        if now < self._first:
            return
        if self._last is None or now - self._last >= self.every:
            self._last = now
            self._print()

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        """Text printed after the count on the next line."""
        self.postfix = s

    def close(self) -> None:
        """End the work: a last line, if any line was printed before."""
        if self._closed:
            return
        self._closed = True
        if self._printed:
            self._print()


def bar(desc: str, unit: str, **kw: Any) -> Any:
    """A progress bar on stderr for ``desc`` counted in ``unit``: tqdm's when stderr is a
    terminal, else a :class:`LogBar`. ``kw``: ``total``, ``initial``, ``delay`` (s before
    anything shows) and, for tqdm only, any other of its options."""
    if not sys.stderr.isatty():
        keep = {k: kw[k] for k in ("total", "initial", "delay") if k in kw}
        return LogBar(desc, unit, **keep)
    from tqdm import tqdm

    opts = {"file": sys.stderr, "leave": False, "dynamic_ncols": True, **kw}
    return tqdm(desc=desc, unit=unit, **opts)
