"""Run a campaign into a directory: ``coopmanip sweep CAMPAIGN --out DIR``.

``DIR`` receives ``results.parquet`` (see :mod:`coopmanip.campaign.table`),
``campaign.toml`` (the campaign file as given), ``campaign.json`` (the expanded plan:
trial ids, varied parameters, what to summarize) and, when the campaign keeps them, one
run directory per trial. A re-run skips every trial whose id is already in the table
(and whose run directory, when the campaign keeps one, holds the same trial id and
loads); a trial whose resolved scenario changed has a new id and runs again. Ctrl-C or
SIGTERM stops the campaign: finished trials are in the table, running ones are dropped.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import fcntl
import json
import shutil
import signal
import sys
import threading
import time
import tomllib
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coopmanip.campaign.executors import Executor, make_executor
from coopmanip.campaign.spec import Campaign, TrialTask, format_value
from coopmanip.campaign.table import ResultsTable
from coopmanip.campaign.trial import run_trial
from coopmanip.errors import CoopmanipError
from coopmanip.scenario.loader import scenario_hash

__all__ = ["SweepResult", "sweep", "plan_file"]

PLAN = "campaign.json"


@dataclass
class SweepResult:
    """What a :func:`sweep` did. ``counts``: status -> trials of the campaign in the table."""

    out: Path
    total: int
    reused: int
    ran: int
    counts: dict[str, int]
    interrupted: bool
    signal: int | None
    elapsed_s: float
    trials: list[TrialTask] = field(repr=False, default_factory=list)

    @property
    def missing(self) -> int:
        """Trials of the campaign not in the table (interrupted)."""
        return self.total - sum(self.counts.values())


def plan_file(out: str | Path) -> dict[str, Any]:
    """The expanded plan a sweep wrote into ``out`` (``campaign.json``)."""
    p = Path(out) / PLAN
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CoopmanipError(f"{out}: not a campaign directory (no {PLAN})") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise CoopmanipError(f"{p}: unreadable campaign plan ({exc})") from None


@contextlib.contextmanager
def _lock(out: Path):
    f = open(out / ".lock", "a+")  # noqa: SIM115 - held for the whole sweep
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CoopmanipError(
                f"{out}: another sweep is writing this directory; wait for it or use --out"
            ) from None
        yield
    finally:
        f.close()


@contextlib.contextmanager
def _sigterm_as_interrupt(state: dict[str, int | None]):
    """SIGTERM (timeout, SLURM, systemd) stops the sweep like Ctrl-C does."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        state["signal"] = signum
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _run_dir_ok(task: TrialTask) -> bool:
    """The trial's run directory holds this trial, complete, with what was asked: its
    ``trial.json`` names the trial, the hash of its ``scenario.toml`` and seed is the
    trial id (so a run written there by other means is not taken for it), its metrics
    and trajectory load."""
    if task.run_dir is None:
        return False
    d = Path(task.run_dir)
    try:
        ident = json.loads((d / "trial.json").read_text(encoding="utf-8"))
        scenario = tomllib.loads((d / "scenario.toml").read_text(encoding="utf-8"))
        metrics = json.loads((d / "metrics.json").read_text(encoding="utf-8"))
        with zipfile.ZipFile(d / "trajectory.npz") as z:
            if "t.npy" not in z.namelist():
                return False
    except (OSError, ValueError, zipfile.BadZipFile):  # TOMLDecodeError is a ValueError
        return False
    if not isinstance(ident, dict) or ident.get("trial_id") != task.trial_id:
        return False
    if scenario_hash(scenario, scenario.get("seed")) != task.trial_id:
        return False
    if not isinstance(metrics, dict):
        return False
    if task.figures and not any(d.glob("*.png")):
        return False
    return not (task.animation and not any(d.glob("animation.*")))


def _reusable(task: TrialTask, row: dict[str, Any] | None, retry_failed: bool) -> bool:
    if row is None:
        return False
    if row.get("status") == "failed":
        return not retry_failed
    return task.run_dir is None or _run_dir_ok(task)


def _row(task: TrialTask, outcome: Any, out: Path) -> dict[str, Any]:
    from coopmanip.errors import one_line
    from coopmanip.provenance import package_version

    if isinstance(outcome, BaseException):
        outcome = {"status": "failed", "error": one_line(outcome), "metrics": {},
                   "version": package_version(), "wall_time_s": None}  # fmt: skip
    run_dir = ""
    if task.run_dir is not None and outcome["status"] != "failed":
        run_dir = str(Path(task.run_dir).relative_to(out))
    row: dict[str, Any] = {
        "campaign": task.campaign, "trial_id": task.trial_id, "point": task.point,
        "label": task.label, "seed_index": task.seed_index, "seed": task.seed,
        "status": outcome["status"], "error": outcome.get("error", ""),
        "wall_time_s": outcome.get("wall_time_s"), "version": outcome.get("version"),
        "host": outcome.get("host"), "finished_at": outcome.get("finished_at")
        or datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "run_dir": run_dir,
    }  # fmt: skip
    for k, v in task.params.items():
        row[f"param.{k}"] = v if isinstance(v, bool | int | float) else format_value(v)
    for k, v in (outcome.get("metrics") or {}).items():
        row[f"metric.{k}"] = v
    for k, v in (outcome.get("provenance") or {}).items():
        row[f"provenance.{k}"] = v
    row["metrics_json"] = outcome.get("metrics_json", "")
    return row


def _clean_run_temporaries(trials: list[TrialTask]) -> None:
    parents = {Path(t.run_dir).parent for t in trials if t.run_dir is not None}
    for p in parents:
        if p.is_dir():
            for d in [*p.glob(".*.partial-*"), *p.glob(".*.old-*")]:
                shutil.rmtree(d, ignore_errors=True)


def _write_plan(out: Path, campaign: Campaign, trials: list[TrialTask]) -> None:
    from coopmanip.provenance import package_version

    plan = {
        "name": campaign.name,
        "description": campaign.description,
        "source": campaign.source,
        "base": campaign.base,
        "set": campaign.overrides,
        "varied": campaign.varied,
        "metrics": list(campaign.metrics) if campaign.metrics is not None else None,
        "extra_metrics": list(campaign.extra_metrics),
        "summary": list(campaign.summary) if campaign.summary is not None else None,
        "seeds": len(campaign.seeds),
        "points": len(campaign.points),
        "trial_ids": [t.trial_id for t in trials],
        "version": package_version(),
    }
    tmp = out / f".{PLAN}.tmp"
    tmp.write_text(json.dumps(plan, indent=1) + "\n", encoding="utf-8")
    tmp.replace(out / PLAN)
    if campaign.text:
        (out / "campaign.toml").write_text(campaign.text, encoding="utf-8")


def sweep(
    campaign: Campaign,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    quiet: bool = False,
    retry_failed: bool = False,
    compact_every: float = 5.0,
) -> SweepResult:
    """Run every trial of ``campaign`` not already in ``out``'s table; see the module
    docstring. ``executor`` (if given) is used instead of ``workers``/``scheduler`` and is
    not closed. Returns when all trials are recorded or the sweep was interrupted."""
    t_start = time.perf_counter()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CoopmanipError(f"--out {out}: is a file, not a directory")
    out.mkdir(parents=True, exist_ok=True)
    trials = [
        dataclasses.replace(t, run_dir=str(out / t.run_dir)) if t.run_dir is not None else t
        for t in campaign.trials()
    ]
    ids = [t.trial_id for t in trials]
    order = {t.trial_id: (t.point, t.seed_index) for t in trials}
    table = ResultsTable(out)
    state: dict[str, int | None] = {"signal": None}
    counts: Counter[str] = Counter()
    done: list[TrialTask] = []  # the trials run by this call, in order of completion
    interrupted = False
    with _lock(out):
        table.sweep_temporaries()
        _clean_run_temporaries(trials)
        _write_plan(out, campaign, trials)
        rows = table.rows()
        todo = [t for t in trials if not _reusable(t, rows.get(t.trial_id), retry_failed)]
        pending = {t.trial_id for t in todo}
        for t in trials:
            if t.trial_id not in pending:
                counts[rows[t.trial_id]["status"]] += 1
        reused = len(trials) - len(todo)
        table.compact(keep=ids, order=order)
        bar = None
        own = executor is None
        try:
            with _sigterm_as_interrupt(state):
                if todo:
                    ex = executor or make_executor(workers, scheduler)
                    try:
                        if not quiet:
                            print(
                                f"campaign {campaign.name}: {len(trials)} trials, {reused} "
                                f"already in {out / 'results.parquet'}; running {len(todo)} "
                                f"on {ex.description}",
                                file=sys.stderr,
                            )
                            bar = _bar(campaign.name, len(trials), reused)
                        _record(ex.run(run_trial, todo), out, table, counts, done, bar,
                                len(trials), lambda: table.compact(keep=ids, order=order),
                                compact_every)  # fmt: skip
                    finally:
                        if own:
                            ex.close()
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if bar is not None:
                bar.close()
            table.compact(keep=ids, order=order)  # interrupted here: the fragments remain
    return SweepResult(
        out=out, total=len(trials), reused=reused, ran=len(done), counts=dict(counts),
        interrupted=interrupted, signal=state["signal"],
        elapsed_s=time.perf_counter() - t_start, trials=trials,
    )  # fmt: skip


def _record(
    outcomes,
    out: Path,
    table: ResultsTable,
    counts: Counter,
    done: list,
    bar,
    total: int,
    compact: Callable[[], object],
    compact_every: float,
) -> None:
    """Append each (task, outcome) to ``table`` as it arrives (and to ``done``), update
    ``counts`` and the bar; ``compact()`` the table every ``compact_every`` s, or less
    often once a compaction (which rewrites the whole table) takes more than
    1/:data:`COMPACT_SHARE` of that: this process shares the machine with the workers."""
    last = time.monotonic()
    every = compact_every
    for task, outcome in outcomes:
        row = _row(task, outcome, out)
        table.append(row)
        counts[row["status"]] += 1
        done.append(task)
        if bar is not None:
            _tick(bar, counts, total)
        if time.monotonic() - last > every:
            t0 = time.monotonic()
            compact()
            last = time.monotonic()
            every = max(compact_every, COMPACT_SHARE * (last - t0))


#: a compaction during a sweep takes at most 1/COMPACT_SHARE of the time between two
COMPACT_SHARE = 20.0


def _bar(name: str, total: int, initial: int):
    from coopmanip.progress import bar

    return bar(name, "trial", total=total, initial=initial, smoothing=0.1)


def _tick(bar, counts: Counter, total: int) -> None:
    failed = counts.get("failed", 0)
    done = sum(counts.values())
    other = done - counts.get("ok", 0) - failed
    bar.set_postfix_str(
        f"ok {counts.get('ok', 0)}, failed {failed}, diverged/estimation-failed "
        f"{other}, remaining {total - done}",
        refresh=False,
    )
    bar.update(1)
