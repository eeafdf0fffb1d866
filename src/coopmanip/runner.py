"""Run a scenario end to end: check, build, simulate, compute metrics, save, plot.

This is the library entry point behind ``coopmanip run``::

    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario

    result = run_scenario(load_scenario("paper-n10"), "out/paper-n10")

Everything that can be refused is refused before the simulation starts: the scenario's
resources and known instabilities (:mod:`coopmanip.scenario.checks`) and the output
location (:mod:`coopmanip.io.rundir`, which also keeps an older run until the new one
exists). ``metrics.json`` records how the run ended: ``completed`` (bool), ``status``
(``"ok"``, ``"interrupted"`` or ``"diverged"``) and, for a run that stopped early,
``stop_reason`` (one line).

The lower layers take plain values: :func:`mujoco_options`, :func:`scenario_mjcf` and
:func:`tune_problem` read what the MuJoCo backend and the tuning of rho need from a
resolved scenario.
"""

from __future__ import annotations

import contextlib
import datetime
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from coopmanip.errors import DivergedError, OutputError
from coopmanip.metrics import compute_metrics
from coopmanip.provenance import provenance
from coopmanip.results import RunResult, save_run
from coopmanip.scenario.build import build_spec, control_start
from coopmanip.scenario.checks import consensus_failure, divergence_cause, preflight
from coopmanip.scenario.loader import dumps
from coopmanip.scenario.models import Scenario
from coopmanip.sim.engine import SimSpec, simulate

if TYPE_CHECKING:
    from coopmanip.control.tuning import TuneProblem
    from coopmanip.sim.mjcf import MujocoOptions
    from coopmanip.viz.server import FigureServer

__all__ = [
    "check_run",
    "mujoco_options",
    "scenario_mjcf",
    "tune_problem",
    "finish_run",
    "run_scenario",
    "write_errors_named",
    "STATUS_OK",
    "STATUS_INTERRUPTED",
    "STATUS_DIVERGED",
]

STATUS_OK = "ok"
STATUS_INTERRUPTED = "interrupted"
STATUS_DIVERGED = "diverged"


def check_run(scenario: Scenario) -> SimSpec:
    """Everything :func:`run_scenario` checks before simulating, without simulating:
    resources and known instabilities (:func:`coopmanip.scenario.checks.preflight`), then
    the load, grasp and graph (:func:`coopmanip.scenario.build.build_spec`). Returns the
    spec; raises :class:`coopmanip.errors.CoopmanipError`."""
    preflight(scenario)
    return build_spec(scenario)


def _simulate(scenario: Scenario, progress: Callable[[int, int], None] | None):
    spec = build_spec(scenario)
    if scenario.physics.engine == "mujoco":
        from coopmanip.sim.mujoco_backend import simulate_mujoco

        return simulate_mujoco(spec, mujoco_options(scenario), progress=progress)
    return simulate(spec, progress=progress)


def _interrupt_reason(t_end: float) -> str:
    from coopmanip import signals

    name = signals.last_signal_name() or "KeyboardInterrupt"
    return f"interrupted ({name}) at t = {t_end:.6g} s"


def run_scenario(
    scenario: Scenario,
    out_dir: str | Path | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    plots: bool = True,
    overwrite: bool = False,
    g_hat: bool = True,
    figures: FigureServer | None = None,
) -> RunResult:
    """Simulate a resolved scenario; if ``out_dir`` is given, write the run directory.

    The run directory holds ``scenario.toml`` (resolved), ``trajectory.npz``,
    ``metrics.json`` and the first-look figures (PNG, :data:`coopmanip.viz.figures.FIRST_LOOK`;
    ``coopmanip plot DIR`` draws every figure, PNG and PDF). It is written into a staging
    sibling and moved into place when done (:func:`coopmanip.io.rundir.staged_run_dir`);
    a non-empty ``out_dir`` is refused unless ``overwrite``, in which case the old run
    stays until the new one replaces it.

    - A run whose state becomes non-finite stops there: the samples before it are saved
      with ``completed = False``, ``status = "diverged"`` and a ``stop_reason``; the
      :class:`RunResult` is returned (the CLI exits 4).
    - An interrupted run (Ctrl-C, or SIGTERM under the CLI) writes what was computed, with
      ``completed = False`` and ``status = "interrupted"``, and then re-raises the
      interrupt.

    ``metrics["provenance"]`` records versions, source hash, command line, scenario hash,
    seed, start and wall time (:func:`coopmanip.provenance.provenance`).

    ``g_hat=False`` leaves ``G_hat`` (eq. (11) from the estimates, no metric reads it) to
    be computed later if wanted (``control.tuning.g_hat_from_run``); campaign trials that
    keep no run directory do so (a few ms of a paper-n4 trial).

    ``figures``: a figure process the caller started (``viz.server.FigureServer``, as
    ``coopmanip run`` does before its imports), used when figures are drawn and closed
    here if it draws none; without one, one is started after the pre-flight check.

    Raises :class:`coopmanip.errors.CoopmanipError` before simulating for a run that
    cannot fit in memory, is known to be unstable, or cannot be written at ``out_dir``.
    """
    start = datetime.datetime.now(datetime.UTC)
    t_start = time.perf_counter()
    server = figures  # (closed however this ends: a no-op once it was handed the run)
    try:
        size = preflight(scenario)
        server = _figures_for(plots and out_dir is not None, figures)
        stage = (
            contextlib.nullcontext(None)
            if out_dir is None
            else _staged(out_dir, overwrite, size.disk)
        )
        with stage as tmp:
            arrays, completed = _simulate(scenario, progress)
            divergence = getattr(arrays, "divergence", None)
            if int(len(arrays.get("t", ()))) == 0:
                if divergence is None:  # interrupted before the first sample: nothing to save
                    raise KeyboardInterrupt
                raise DivergedError(
                    f"the run diverged in its first step ({divergence.describe()}); "
                    f"{divergence_cause(scenario)}"
                )
            with write_errors_named(out_dir):
                run = finish_run(
                    scenario, arrays, completed, tmp, plots=plots, start=start,
                    wall_time=time.perf_counter() - t_start, g_hat=g_hat, figures=server,
                )  # fmt: skip
            if tmp is not None and out_dir is not None:
                run.directory = Path(out_dir).absolute()
            if (run.metrics or {}).get("status") == STATUS_INTERRUPTED:
                raise KeyboardInterrupt
    finally:
        if server is not None:
            server.close()
    return run


def _figures_for(wanted: bool, given: FigureServer | None) -> FigureServer | None:
    """The figure process of a run: ``given`` (closed if the run draws no figures, not
    ``wanted``), else one forked now where it helps: it imports matplotlib while the run
    is simulated (:class:`~coopmanip.viz.server.FigureServer`)."""
    if not wanted:
        if given is not None:
            given.close()
        return None
    if given is not None:
        return given
    from coopmanip.viz.server import FigureServer

    return FigureServer.if_wanted()


@contextlib.contextmanager
def write_errors_named(out_dir: str | Path | None) -> Iterator[None]:
    """An ``OSError`` while a run directory is written (e.g. the disk filled up after the
    pre-flight check) as a one-line :class:`~coopmanip.errors.OutputError` naming
    ``out_dir`` and the OS error. What stays in place is decided by the staging directory
    (:func:`coopmanip.io.rundir.staged_run_dir`), as for any error."""
    try:
        yield
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot write the run ({exc.strerror or exc})") from None


def finish_run(
    scenario: Scenario,
    arrays: dict[str, Any],
    completed: bool,
    out_dir: str | Path | None = None,
    *,
    plots: bool = True,
    extra_metrics: dict[str, Any] | None = None,
    start: datetime.datetime | None = None,
    wall_time: float = float("nan"),
    g_hat: bool = True,
    figures: FigureServer | None = None,
) -> RunResult:
    """Turn a trajectory in the results schema into a :class:`RunResult` with metrics and,
    if ``out_dir`` is given, write the run directory into it (``scenario.toml``,
    ``trajectory.npz``, ``metrics.json``, the first-look figures). Shared by every way of
    running a scenario (in process, MuJoCo, the networked runtime) so that their run
    directories are the same.

    ``metrics["status"]`` is "diverged" when ``arrays.divergence`` is set (with a
    ``stop_reason``), "interrupted" when not ``completed``, else "ok";
    ``metrics["completed"]`` is True only for "ok". ``extra_metrics`` are merged into the
    metrics (e.g. the runtime's per-robot deadline counts); ``start`` (UTC) and
    ``wall_time`` (s) go into the provenance record. Figures are drawn only when ``plots``
    and the run has more than one sample, by ``figures`` if given (a
    :class:`~coopmanip.viz.server.FigureServer` started before the run), else by workers
    forked here. ``G_hat`` is computed from the estimates when ``g_hat`` (and it is not
    given).
    """
    divergence = getattr(arrays, "divergence", None)
    if len(arrays["t"]) == 0:
        _no_samples(divergence)
    run = RunResult.from_arrays(arrays)
    if (
        g_hat
        and run.G_hat is None
        and all(getattr(run, k) is not None for k in ("m_hat", "J_hat", "z_i_hat", "z_C_hat"))
    ):
        from coopmanip.control.tuning import g_hat_from_run  # eq. (11) from the estimates

        run.G_hat = g_hat_from_run(run)
    run.scenario_text = dumps(scenario)  # (as a loaded run has it; the metrics read it)
    metrics = compute_metrics(run)
    _consensus_verdict(scenario, metrics)
    if divergence is not None:
        status = STATUS_DIVERGED
        reason = f"{divergence.describe()}; {divergence_cause(scenario)}"
    elif not completed:
        status = STATUS_INTERRUPTED
        reason = _interrupt_reason(float(run.t[-1]))
    else:
        status, reason = STATUS_OK, None
    metrics["completed"] = status == STATUS_OK
    metrics["status"] = status
    if reason is not None:
        metrics["stop_reason"] = reason
    metrics["scenario"] = scenario.name
    if extra_metrics:
        metrics.update(extra_metrics)
    metrics["provenance"] = provenance(
        scenario, start=start or datetime.datetime.now(datetime.UTC), wall_time=wall_time
    )
    run.metrics = metrics
    if out_dir is not None:
        _write_run(run, Path(out_dir), plots, figures)
    return run


def _consensus_verdict(scenario: Scenario, metrics: dict[str, Any]) -> None:
    """A run whose consensus windows are too short for its graph
    (:func:`~coopmanip.scenario.checks.consensus_failure`) did not obtain its estimates,
    although its robots finished the schedule and flagged nothing: its ``estimation`` is
    marked failed (``ok`` False, the reason, and ``control_ran``: whether the controller
    acted on those estimates)."""
    est = metrics.get("estimation")
    if not isinstance(est, dict) or est.get("ok") is False:
        return
    why = consensus_failure(scenario)
    if why is None:
        return
    est["ok"] = False
    est["reason"] = why
    est["control_ran"] = scenario.duration > control_start(scenario)


def _write_run(run: RunResult, out: Path, plots: bool, figures: FigureServer | None) -> None:
    """The run directory of :func:`finish_run`: the first-look figures (the rest: ``plot
    DIR``) are drawn by other processes while this process saves the run."""
    pending = None
    if plots and run.K > 1:
        from coopmanip.viz.figures import start_plot_run

        if figures is not None:
            pending = figures.draw(run, out, quick=True)
        else:
            pending = start_plot_run(run, out, quick=True)
    try:
        save_run(out, run, metrics=run.metrics)  # (with run.scenario_text, set above)
    except BaseException:
        if pending is not None:
            pending.cancel()
        raise
    run.directory = out.absolute()
    if pending is not None:
        pending.finish()


def _no_samples(divergence: Any) -> None:
    """Raise :class:`NoSamplesError` for a run that logged nothing, saying why it stopped."""
    from coopmanip import errors, signals

    if divergence is not None:
        why, code = f"diverged: {divergence.describe()}", errors.EXIT_DIVERGED
    else:
        name = signals.last_signal_name() or "KeyboardInterrupt"
        code = errors.EXIT_SIGTERM if name == "SIGTERM" else errors.EXIT_SIGINT
        why = f"interrupted ({name})"
    raise errors.NoSamplesError(
        f"the run stopped before its first logged sample ({why}): nothing was saved", code
    )


def _staged(out_dir: str | Path, overwrite: bool, need_bytes: int):
    from coopmanip.io.rundir import staged_run_dir

    return staged_run_dir(out_dir, overwrite, need_bytes=need_bytes)


# ----------------------------------------------------------------------------------------
# what the lower layers need of a scenario
# ----------------------------------------------------------------------------------------


def mujoco_options(s: Scenario) -> MujocoOptions:
    """The :class:`coopmanip.sim.mjcf.MujocoOptions` of a resolved scenario
    (``physics.mujoco``)."""
    from coopmanip.sim.mjcf import MujocoOptions

    mj = s.physics.mujoco
    fr = mj.friction
    pc = mj.payload_change
    lag = mj.actuator_lag
    return MujocoOptions(
        integrator=mj.integrator,
        apply=mj.apply,
        coulomb=fr.coulomb,
        coulomb_rot=fr.coulomb_rot,
        viscous=fr.viscous,
        viscous_rot=fr.viscous_rot,
        friction_model=fr.model,
        actuator_lag=tuple(lag) if isinstance(lag, tuple) else float(lag),
        payload_time=pc.time,
        payload_mass=pc.mass,
        payload_inertia=pc.inertia,
    )


def scenario_mjcf(s: Scenario, options: MujocoOptions | None = None) -> str:
    """The MJCF text (:func:`coopmanip.sim.mjcf.load_mjcf`) of a resolved scenario's load,
    with its ``physics.mujoco`` options unless ``options`` are given."""
    import numpy as np

    from coopmanip.scenario.build import build_load
    from coopmanip.sim.mjcf import load_mjcf

    built = build_load(s)
    ini = s.load.initial
    q0 = np.array([*ini.position, ini.theta, *ini.velocity, ini.omega])
    disk = None
    radius = built.shape.radius
    if built.shape.kind == "disk" and radius is not None:
        disk = (-np.asarray(built.com_shape, dtype=np.float64), float(radius))
    return load_mjcf(
        built.model,
        q0,
        s.dt,
        options or mujoco_options(s),
        substeps=s.physics.substeps,
        disk=disk,
        name=s.name or "coopmanip_load",
    )


def tune_problem(s: Scenario) -> TuneProblem:
    """The :class:`coopmanip.control.tuning.TuneProblem` of a resolved scenario: its load
    at the initial attitude, the robots' nominal knowledge (estimator off: the records
    :func:`coopmanip.scenario.build.build_robot_cfg` writes), the reference over
    ``[t_control, duration]``, the controller and the sensors."""
    import numpy as np

    from coopmanip.control.tuning import TuneProblem, geometry_from_load
    from coopmanip.scenario.build import (
        build_graph_for,
        build_load,
        build_reference,
        build_robot_cfg,
    )

    built = build_load(s)
    ini = s.load.initial
    c = s.controller
    estimator = bool(s.estimator.enabled)
    cfg = None
    if not estimator:
        cfg = build_robot_cfg(s, built, build_graph_for(s, built.contacts_shape))
    knowledge = tuple(k for k in ("mass", "inertia", "com") if getattr(c.knowledge, k) is not None)
    geometry = geometry_from_load(
        built.model.contacts_body,
        built.model.mass,
        built.model.inertia,
        float(ini.theta),
        robot_cfg=cfg,
        knowledge=knowledge,
    )
    t0 = control_start(s)
    return TuneProblem(
        name=str(s.name or ""),
        geometry=geometry,
        reference=build_reference(s.reference),
        window=(t0, max(t0, float(s.duration))),
        x0=np.array([*ini.velocity, ini.omega], dtype=np.float64),
        dt=float(s.dt),
        controller_type=str(c.type),
        rho=float(c.rho),
        rho_xd=float(c.rho_xd),
        force_limit=float(c.force_limit),
        twist_source=str(c.twist_source),
        xhat_tau=float(c.xhat_tau),
        estimator=estimator,
        sensor_sigma=float(s.sensors.sigma),
        sensor_period_steps=int(s.sensors.period_steps),
    )
