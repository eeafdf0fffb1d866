"""Progress on stderr: tqdm on a terminal, whole lines at a slow rate in a log."""

from __future__ import annotations

import io
import sys
import time

from coopmanip import progress
from coopmanip.cli_run import progress_bar


def test_log_bar_writes_whole_lines_and_a_last_one():
    out = io.StringIO()
    b = progress.LogBar("paper-n10", "step", total=200_000, every=0.0, file=out)
    for _ in range(4):
        b.update(50_000)
    b.set_postfix_str("ok 3")
    b.close()
    b.close()  # a second close prints nothing more
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and len(lines) == 5, lines
    assert lines[0].startswith("paper-n10: 25% (50k/200k step), ")
    assert lines[-1].startswith("paper-n10: 100% (200k/200k step), ") and "ok 3" in lines[-1]


def test_log_bar_is_silent_for_short_work_and_then_spaced():
    out = io.StringIO()
    b = progress.LogBar("run", "step", total=None, every=3600.0, file=out)
    for _ in range(1000):
        b.update(10)
    b.close()
    assert out.getvalue() == ""  # under an hour: not a line, not even the last one
    assert b.n == 10_000


def test_the_log_rate_comes_from_the_environment(monkeypatch):
    monkeypatch.setenv("COOPMANIP_PROGRESS_EVERY", "2.5")
    assert progress.LogBar("x", "trial").every == 2.5
    monkeypatch.setenv("COOPMANIP_PROGRESS_EVERY", "soon")
    assert progress.LogBar("x", "trial").every == progress.LOG_EVERY


def test_a_terminal_gets_tqdm_and_a_log_gets_lines(monkeypatch):
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal
    assert isinstance(progress.bar("run", "step", total=3, delay=1.0), progress.LogBar)

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Tty())
    b = progress.bar("run", "step", total=3, unit_scale=True)
    assert type(b).__name__ == "tqdm"
    b.update(3)
    b.close()
    assert "\r" in sys.stderr.getvalue()


def test_a_run_logged_to_a_file_prints_progress_lines(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.setenv("COOPMANIP_PROGRESS_EVERY", "0")
    update, close = progress_bar("paper-n4", quiet=False)
    assert update is not None
    update(0, 100)
    time.sleep(1.05)  # the bar shows only for runs longer than 1 s
    update(40, 100)
    update(100, 100)
    close()
    lines = err.getvalue().splitlines()
    assert [ln.split(",")[0] for ln in lines] == [
        "paper-n4: 40% (40/100 step)", "paper-n4: 100% (100/100 step)",
        "paper-n4: 100% (100/100 step)",
    ]  # fmt: skip
