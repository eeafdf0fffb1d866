"""One trial of a campaign: simulate, classify, collect metrics. Runs on a worker.

:func:`run_trial` never raises for a problem of the trial itself: an exception becomes a
``failed`` result carrying its message, so one bad trial does not stop a campaign.
Statuses: ``ok``; ``failed`` (the trial raised); ``diverged`` (``metrics["status"] ==
"diverged"``); ``estimation-failed`` (``metrics["estimation"]["ok"] is False``).
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import os
import shutil
import socket
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import one_line
from coopmanip.provenance import package_version

__all__ = ["EXTRA_METRICS", "STATUSES", "collect_metrics", "run_trial"]

STATUSES = ("ok", "failed", "diverged", "estimation-failed")

#: set in worker processes (local pool initializer); there a KeyboardInterrupt raised by a
#: trial is the trial stopping early, not the user interrupting the campaign
IN_WORKER = False


def _sec5(run) -> dict[str, Any]:
    from coopmanip.reproduce import trial_metrics

    return trial_metrics(run)


def chattering_metrics(run) -> dict[str, Any]:
    """Force chattering in the second half of the control phase (logged samples).

    ``force_increment_rms`` [N]: RMS over samples and robots of ``||f(t_k+1) - f(t_k)||``;
    ``force_tv_rate`` [N/s]: total variation of the force per second, median over robots.
    """
    t = np.asarray(run.t, dtype=float)
    tc = run.control_start if run.control_start is not None else float(t[0])
    late = t >= tc + 0.5 * (t[-1] - tc)
    f = np.asarray(run.forces, dtype=float)[late]
    if f.shape[0] < 2:
        return {"force_increment_rms": None, "force_tv_rate": None}
    df = np.linalg.norm(np.diff(f, axis=0), axis=-1)  # (k-1, n)
    span = float(t[late][-1] - t[late][0])
    tv = float(np.median(df.sum(axis=0))) / span if span > 0 else None
    return {"force_increment_rms": float(np.sqrt(np.mean(df**2))), "force_tv_rate": tv}


#: Named metrics computed from the in-memory run (``extra_metrics = [...]`` in a campaign
#: file); stored under their name, e.g. ``sec5.m_err``.
EXTRA_METRICS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "sec5": _sec5,
    "chattering": chattering_metrics,
}


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, bool | int | float | str)


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _leaves(value: Any, prefix: str, out: dict[str, Any], expand_lists: bool) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _leaves(v, f"{prefix}.{k}" if prefix else str(k), out, expand_lists)
    elif isinstance(value, list | tuple):
        if expand_lists and all(_scalar(v) for v in value):
            for i, v in enumerate(value):
                out[f"{prefix}.{i}"] = _clean(v)
    elif _scalar(value):
        out[prefix] = _clean(value)


def collect_metrics(metrics: Mapping[str, Any], keys: tuple[str, ...] | None) -> dict[str, Any]:
    """The metrics a campaign collects, flattened to ``dotted.key -> scalar``.

    ``keys`` None: every scalar leaf (nested tables joined with dots, lists left out).
    Otherwise each key names a leaf, a table (all its scalar leaves) or a list of scalars
    (one column per element, ``key.0``, ``key.1``, ...); a key the run lacks gives None.
    ``provenance`` is left out (it becomes its own columns).
    """
    out: dict[str, Any] = {}
    if keys is None:
        body = {k: v for k, v in metrics.items() if k != "provenance"}
        _leaves(body, "", out, expand_lists=False)
        return out
    for key in keys:
        node: Any = metrics
        for part in key.split("."):
            if isinstance(node, Mapping) and part in node:
                node = node[part]
            elif isinstance(node, list | tuple) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            else:
                node = None
                break
        if isinstance(node, Mapping | list | tuple):
            _leaves(node, key, out, expand_lists=True)
        else:
            out[key] = _clean(node) if _scalar(node) else str(node)
    return out


def classify(metrics: Mapping[str, Any]) -> tuple[str, str]:
    """(status, message) of a run that returned, from its metrics (absent keys = ok)."""
    if metrics.get("status") == "diverged":
        reason = metrics.get("reason") or metrics.get("divergence") or "diverged"
        return "diverged", " ".join(str(reason).split())
    est = metrics.get("estimation")
    if isinstance(est, Mapping) and est.get("ok") is False:
        why = est.get("reason") or "; ".join(str(d) for d in est.get("diagnosis") or [])
        return "estimation-failed", " ".join(str(why or "estimator reported failure").split())
    return "ok", ""


def _write_run(task, tmp: Path) -> Any:
    from coopmanip.runner import run_scenario

    run = run_scenario(task.scenario, tmp, plots=task.figures)
    if task.animation:
        from coopmanip.viz.animate import animate_run

        animate_run(tmp, tmp / "animation.mp4", fps=20, speed=10.0)
    ident = {"trial_id": task.trial_id, "campaign": task.campaign, "point": task.point,
             "label": task.label, "seed": task.seed, "seed_index": task.seed_index}  # fmt: skip
    (tmp / "trial.json").write_text(json.dumps(ident, indent=2) + "\n", encoding="utf-8")
    return run


def _swap_in(tmp: Path, final: Path) -> None:
    """Replace ``final`` by ``tmp``: the old directory stays until the new one is in place."""
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(final)


def run_trial(task) -> dict[str, Any]:
    """Run one :class:`~coopmanip.campaign.spec.TrialTask`; return its result record.

    Keys: ``trial_id``, ``status``, ``error`` (one line, "" when ok), ``wall_time_s`` (s,
    simulation + metrics + any figures), ``metrics`` (the collected, flattened metrics),
    ``metrics_json`` (all of ``metrics.json``), ``provenance`` (flattened
    ``metrics["provenance"]`` if the run has one), ``version``, ``host``, ``finished_at``
    (UTC, ISO 8601). With ``task.run_dir`` the run directory is written beside it under a
    temporary name and swapped in complete, with ``trial.json`` holding the trial id.
    """
    t0 = time.perf_counter()
    status, error = "ok", ""
    metrics: dict[str, Any] = {}
    tmp = None
    try:
        with _draws_of_a_worker():
            if task.run_dir is not None:
                final = Path(task.run_dir)
                tmp = final.with_name(f".{final.name}.partial-{os.getpid()}")
                shutil.rmtree(tmp, ignore_errors=True)
                run = _write_run(task, tmp)
            else:
                from coopmanip.runner import run_scenario

                run = run_scenario(task.scenario, None, plots=False, g_hat=False)
        metrics = dict(run.metrics or {})
        for name in task.extra_metrics:
            metrics[name] = EXTRA_METRICS[name](run)
        status, error = classify(metrics)
        if tmp is not None:
            _swap_in(tmp, Path(task.run_dir))
            tmp = None
    except KeyboardInterrupt as exc:
        if not _in_worker():
            raise
        status, error = "failed", "stopped before the end of the run (completed = false)"
        metrics = {}
        del exc
    except Exception as exc:  # noqa: BLE001 - a failing trial is recorded, not fatal
        status, error = "failed", one_line(exc)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    collected = collect_metrics(metrics, task.metrics) if metrics else {}
    for name in task.extra_metrics:
        if name in metrics:
            collected.update(collect_metrics(metrics, (name,)))
    prov: dict[str, Any] = {}
    if isinstance(metrics.get("provenance"), Mapping):
        _leaves(metrics["provenance"], "", prov, expand_lists=False)
    return {
        "trial_id": task.trial_id,
        "status": status,
        "error": error,
        "wall_time_s": time.perf_counter() - t0,
        "metrics": collected,
        "metrics_json": json.dumps(metrics, sort_keys=True, default=str) if metrics else "",
        "provenance": prov,
        "version": package_version(),
        "host": socket.gethostname(),
        "finished_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def warm_up(
    *, entry_points: bool = False, helper: bool = True, strict: bool = False, share: bool = False
) -> None:
    """Run two tiny simulations (the partial law, and estimation + robust law) so that
    the engine's compiled kernels are loaded in this process (compiled into the numba
    cache on a cold one, with ``helper`` a second process compiling half of the
    estimator's kernels meanwhile: ``sim.warm.compile_helper``); campaign workers call
    this before their first trial.

    With ``entry_points``, instead call once every kernel Python enters directly (the
    per-step entry point MuJoCo uses, the networked nodes' kernels, the standalone team
    step and sensors: ``sim.warm``), which the engine's loop does not compile; ``make
    test`` runs both at once, in two processes (the first without ``helper``: the second
    compiles the estimator's kernels in reverse order first, and with ``share``, which
    makes the first go on with ``sim.warm.independent_entry_points`` last first, the
    second ends with them; the first also takes ``sim.warm.warm_team_threads`` if the robot's
    step is in the cache by then), so that the test workers and the ``coopmanip`` processes they
    start load every kernel from the cache.

    With ``strict``, raise ``RuntimeError`` if ``estimation.robot.step_kernels`` is out of
    date (a kernel of it was compiled for other argument types)."""
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim import warm

    small = ["duration=0.01"]
    if entry_points:
        warm.warm_entry_points(build_spec(load_scenario("paper-n4", small)))
    else:
        from coopmanip.runner import run_scenario

        with warm.compile_helper(helper):
            for over in (["controller.type=partial"], []):
                run_scenario(load_scenario("paper-n4", [*over, *small]), None, plots=False)
        if share:
            spec = build_spec(load_scenario("paper-n4", small))
            warm.warm_team_threads(spec, if_ready=True)
            for call in reversed(warm.independent_entry_points(spec)):
                call()
    stale = warm.stale_estimator_kernels() if strict else []
    if stale:
        raise RuntimeError(
            "estimation.robot.step_kernels lists other argument types than the estimator "
            f"step passes; it compiled {', '.join(stale)}"
        )


def _draws_of_a_worker() -> contextlib.AbstractContextManager[None]:
    """In a pool worker, a trial's random draws stay on its own thread
    (:func:`coopmanip.sim.draws.no_thread`): the pool's other workers use the other CPUs.
    A trial run in the campaign's own process may use a spare CPU for them."""
    from coopmanip.sim.draws import no_thread

    return no_thread() if _in_worker() else contextlib.nullcontext()


def _in_worker() -> bool:
    if IN_WORKER:
        return True
    if "distributed" not in sys.modules:  # (a Dask worker has imported it: no 0.7 s import)
        return False
    try:
        from distributed import get_worker

        get_worker()
        return True
    except (ImportError, ValueError):
        return False
