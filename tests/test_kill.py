"""SIGTERM at seeded random points of ``coopmanip run`` (start-up, simulation, saving,
figures, the final swap): whatever is left at ``--out`` loads (complete, or marked
incomplete), or nothing is there; an older run being replaced is never lost; no
temporary file and no child process remains."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coopmanip import load_run
from coopmanip.cli import main

#: a two-phase run with five figures (drawn by two forked workers): a few seconds
RUN = [
    "--set", "duration=64", "--set", "estimator.t1=20", "--set", "estimator.window=1",
    "--set", "estimator.t2=33", "--set", "estimator.t3=46", "--set", "estimator.t4=58",
]  # fmt: skip


def _session_members(sid: int) -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[3]) == sid:  # state, ppid, pgrp, session
            pids.append(int(entry))
    return pids


def _wait_or_dump(p: subprocess.Popen, timeout: float = 180.0) -> str:
    """stderr of ``p`` once it exits; if it does not within ``timeout`` s, fail with every
    thread's stack (``coopmanip`` dumps them on SIGUSR1)."""
    try:
        return p.communicate(timeout=timeout)[1].decode(errors="replace")
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGUSR1)
        time.sleep(3.0)
        p.kill()
        err = p.communicate()[1].decode(errors="replace")
        pytest.fail(f"a run did not exit within {timeout:.0f} s of SIGTERM; its stacks:\n{err}")


def _debris(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]


def _check_left_behind(root: Path, out: Path, had_old: bool) -> str:
    if _debris(root):
        # issue 15 item 5: temporaries are removed, or swept by the next run into the same
        # place (what `coopmanip run` does first): that sweep must leave nothing
        from coopmanip.io.rundir import sweep_stale

        for d in {root / p.name.split(".")[2] for p in _debris(root) if p.parent == root}:
            sweep_stale(d)
    assert not _debris(root), _debris(root)
    if not out.exists():
        assert not had_old, "the old run was lost"
        return "absent"
    run = load_run(out)
    m = json.loads((out / "metrics.json").read_text())
    assert isinstance(m["completed"], bool) and m["status"] in ("ok", "interrupted")
    assert run.K >= 1 and (m["completed"] or "stop_reason" in m)
    return "old" if m.get("scenario") == "old" else m["status"]


@pytest.mark.slow(60)
def test_sigterm_at_random_points(tmp_path):
    rng = random.Random(15)
    old = tmp_path / "old-template"
    assert (
        main(["run", "paper-n4", "--out", str(old), "-q", "--no-plots", "--set", "duration=0.5",
              "--set", 'controller.type="partial"', "--set", 'name="old"'])
        == 0
    )  # fmt: skip
    shutil.move(old, tmp_path.parent / f"{tmp_path.name}-old")
    old = tmp_path.parent / f"{tmp_path.name}-old"
    outcomes = []
    # (run, signal after start-up?, delay): two during start-up, eight at random points
    # after the run directory is staged (simulation, saving, figures, the final swap)
    points = [(0, False, rng.uniform(0.3, 2.0)), (1, False, rng.uniform(0.3, 2.0))]
    points += [(i, True, rng.uniform(0.0, 0.5) if i < 6 else rng.uniform(0.5, 4.0))
               for i in range(2, 10)]  # fmt: skip
    for pair in (points[k : k + 2] for k in range(0, 10, 2)):
        procs = []
        for i, staged, delay in pair:
            out = tmp_path / f"run{i}"
            had_old = i % 2 == 1
            if had_old:
                shutil.copytree(old, out)
            args = ["run", "paper-n4", "--out", str(out), "-q", *RUN]
            args += ["--overwrite"] if had_old else []
            p = subprocess.Popen(
                [sys.executable, "-m", "coopmanip.cli", *args],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                env={**os.environ, "COOPMANIP_PLOT_JOBS": "2"},
            )  # fmt: skip
            procs.append((p, staged, delay, out, had_old))
        try:
            t0 = time.monotonic()
            pending = list(procs)
            staged_at: dict[int, float] = {}
            while pending:
                now = time.monotonic()
                for item in list(pending):
                    p, staged, delay, out, _had = item
                    if staged and p.pid not in staged_at:
                        if any(tmp_path.glob(f".coopmanip-staging.{out.name}.*")):
                            staged_at[p.pid] = now
                        elif p.poll() is None:
                            continue
                    start = staged_at.get(p.pid, t0) if staged else t0
                    if now >= start + delay or p.poll() is not None:
                        if p.poll() is None:
                            p.send_signal(signal.SIGTERM)
                        pending.remove(item)
                time.sleep(0.02)
            errs = {}  # every run ends (saves, swaps, sweeps) before any check; reading
            for p, *_ in procs:  # stderr while waiting, so a full pipe cannot block a run
                errs[p.pid] = _wait_or_dump(p)
            for p, _staged, _delay, out, had_old in procs:
                err = errs[p.pid]
                assert p.returncode in (0, 143, -signal.SIGTERM), err
                assert "Traceback" not in err, err
                end = time.monotonic() + 10
                while _session_members(p.pid) and time.monotonic() < end:
                    time.sleep(0.1)
                assert not _session_members(p.pid), "child processes outlived the run"
                outcomes.append((p.returncode, _check_left_behind(tmp_path, out, had_old)))
        finally:
            for p, *_ in procs:
                if p.poll() is None:
                    p.kill()
                for pid in _session_members(p.pid):
                    os.kill(pid, signal.SIGKILL)
    shutil.rmtree(old)
    assert len(outcomes) == 10
    assert any(rc == 143 for rc, _ in outcomes), outcomes  # some landed inside the run
