"""Run a scenario end to end: build, simulate, compute metrics, save, plot.

This is the library entry point behind ``coopmanip run``::

    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario

    result = run_scenario(load_scenario("paper-n10"), "out/paper-n10")
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from coopmanip.metrics import compute_metrics
from coopmanip.results import RunResult, save_run
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import dumps
from coopmanip.sim.engine import simulate

__all__ = ["finish_run", "run_scenario"]


def run_scenario(
    scenario: dict[str, Any],
    out_dir: str | Path | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    plots: bool = True,
) -> RunResult:
    """Simulate a resolved scenario; if ``out_dir`` is given, write the run directory.

    The run directory holds ``scenario.toml`` (resolved), ``trajectory.npz``,
    ``metrics.json`` and the figures. An interrupted run (Ctrl-C) still writes what was
    computed, with ``metrics["completed"] = False``, and then re-raises the interrupt.
    """
    spec = build_spec(scenario)
    if scenario.get("physics", {}).get("engine") == "mujoco":
        from coopmanip.sim.mjcf import options_from_scenario
        from coopmanip.sim.mujoco_backend import simulate_mujoco

        mj_options = options_from_scenario(scenario)
        arrays, completed = simulate_mujoco(spec, mj_options, progress=progress)
    else:
        arrays, completed = simulate(spec, progress=progress)
    run = finish_run(scenario, arrays, completed, out_dir, plots=plots)
    if not completed:
        raise KeyboardInterrupt
    return run


def finish_run(
    scenario: dict[str, Any],
    arrays: dict[str, Any],
    completed: bool,
    out_dir: str | Path | None = None,
    *,
    plots: bool = True,
    extra_metrics: dict[str, Any] | None = None,
) -> RunResult:
    """Turn a trajectory in the results schema into a :class:`RunResult` with metrics and,
    if ``out_dir`` is given, write the run directory (``scenario.toml``, ``trajectory.npz``,
    ``metrics.json``, figures). Shared by every way of running a scenario (in process,
    MuJoCo, the networked runtime) so their run directories are the same.

    ``metrics["completed"]`` is ``completed``; ``extra_metrics`` are merged into the
    metrics (e.g. the runtime's per-robot deadline counts). Figures are drawn only when
    ``plots`` and the run has more than one sample.
    """
    run = RunResult.from_arrays(arrays)
    if run.G_hat is None and all(
        getattr(run, k) is not None for k in ("m_hat", "J_hat", "z_i_hat", "z_C_hat")
    ):
        from coopmanip.control.tuning import g_hat_from_run  # eq. (11) from the estimates

        run.G_hat = g_hat_from_run(run)
    metrics = compute_metrics(run)
    metrics["completed"] = completed
    metrics["scenario"] = scenario.get("name", "")
    if extra_metrics:
        metrics.update(extra_metrics)
    run.metrics = metrics
    if out_dir is not None:
        out = Path(out_dir)
        save_run(out, run, scenario_text=dumps(scenario), metrics=metrics)
        run.directory = out
        if plots and run.K > 1:
            from coopmanip.plots import plot_run

            plot_run(run, out)
    return run
