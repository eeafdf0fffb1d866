"""Run a scenario end to end: build, simulate, compute metrics, save, plot.

This is the library entry point behind ``coopmanip run``::

    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario

    result = run_scenario(load_scenario("paper-n10"), "out/paper-n10")
"""

from __future__ import annotations

import datetime
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from coopmanip.metrics import compute_metrics
from coopmanip.provenance import provenance
from coopmanip.results import RunResult, save_run
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import dumps
from coopmanip.sim.engine import simulate

__all__ = ["run_scenario"]


def run_scenario(
    scenario: dict[str, Any],
    out_dir: str | Path | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    plots: bool = True,
) -> RunResult:
    """Simulate a resolved scenario; if ``out_dir`` is given, write the run directory.

    The run directory holds ``scenario.toml`` (resolved), ``trajectory.npz``,
    ``metrics.json`` and the first-look figures (PNG, :data:`coopmanip.plots.FIRST_LOOK`;
    ``coopmanip plot DIR`` draws every figure, PNG and PDF). An interrupted run (Ctrl-C)
    still writes what was computed, with ``metrics["completed"] = False``, and then
    re-raises the interrupt.
    ``metrics["provenance"]`` records versions, source hash, command line, scenario hash,
    seed, start and wall time (:func:`coopmanip.provenance.provenance`).
    """
    start = datetime.datetime.now(datetime.UTC)
    t_start = time.perf_counter()
    preload = None
    if plots and out_dir is not None:  # import matplotlib while the compiled loop runs
        import threading

        from coopmanip.plots import preload as _preload

        preload = threading.Thread(target=_preload, daemon=True)
        preload.start()
    spec = build_spec(scenario)
    if scenario.get("physics", {}).get("engine") == "mujoco":
        from coopmanip.sim.mjcf import options_from_scenario
        from coopmanip.sim.mujoco_backend import simulate_mujoco

        mj_options = options_from_scenario(scenario)
        arrays, completed = simulate_mujoco(spec, mj_options, progress=progress)
    else:
        arrays, completed = simulate(spec, progress=progress)
    run = RunResult.from_arrays(arrays)
    if run.G_hat is None and all(
        getattr(run, k) is not None for k in ("m_hat", "J_hat", "z_i_hat", "z_C_hat")
    ):
        from coopmanip.control.tuning import g_hat_from_run  # eq. (11) from the estimates

        run.G_hat = g_hat_from_run(run)
    metrics = compute_metrics(run)
    metrics["completed"] = completed
    metrics["scenario"] = scenario.get("name", "")
    metrics["provenance"] = provenance(
        scenario, start=start, wall_time=time.perf_counter() - t_start
    )
    run.metrics = metrics
    if out_dir is not None:
        out = Path(out_dir)
        save_run(out, run, scenario_text=dumps(scenario), metrics=metrics)
        run.directory = out
        if preload is not None:
            preload.join()
        if plots and run.K > 1:
            from coopmanip.plots import plot_run

            plot_run(run, out, quick=True)  # the first-look figures; the rest: plot DIR
    if not completed:
        raise KeyboardInterrupt
    return run
