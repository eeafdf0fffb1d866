"""``coopmanip run``: one scenario end to end from the command line, its progress bar and
the summary printed after it (also used by ``coopmanip launch``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from coopmanip.viz.server import FigureServer

__all__ = ["cmd_run", "fmt_s", "progress_bar", "run_summary", "warn"]


def progress_bar(desc: str, quiet: bool):
    """A progress callback (:func:`coopmanip.progress.bar`) that only appears for runs
    longer than one second, and the function that ends it."""
    if quiet:
        return None, lambda: None
    from coopmanip.progress import bar as progress

    bar = progress(desc, "step", total=None, unit_scale=True, delay=1.0)

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    return update, bar.close


def warn(lines: Sequence[str]) -> None:
    for line in lines:
        print(f"warning: {line}", file=sys.stderr)


def fmt_s(x: object, spec: str = ".3g") -> str:
    return format(x, spec) if isinstance(x, int | float) else "n/a"


def run_summary(run, out: Path, plots: bool) -> list[str]:
    """The lines printed after a run: first whether it worked, then the details."""
    m = run.metrics or {}
    files = "trajectory.npz, scenario.toml, metrics.json" + (", figures" if plots else "")
    lines = [f"wrote {out}/ ({files})"]
    tc = run.control_start
    start = f"of the control start at t = {tc:g} s" if tc is not None else "of the start"
    if tc is not None and tc > float(run.t[-1]):
        return [*lines, "no control phase in this run (it ended before t_control)"]
    thr = m.get("threshold", 1e-3)
    if m.get("converged"):
        lines.append(
            f"converged: |e| < {thr:g} within {fmt_s(m.get('convergence_time'), '.3f')} s "
            f"{start}; steady-state max |e| = {fmt_s(m.get('ss_max_error'))}"
        )
    elif m.get("reaching_time") is not None:
        lines.append(
            f"tracking: |e| entered its steady-state band {fmt_s(m.get('reaching_band'), '.2g')}"
            f" within {fmt_s(m.get('reaching_time'), '.2f')} s {start} (|e0| = "
            f"{fmt_s(m.get('e0_norm'))}); steady-state max |e| = "
            f"{fmt_s(m.get('ss_max_error'))}, RMS {fmt_s(m.get('ss_rms_error'))}"
        )
    else:
        lines.append(
            "not converged: |e| never entered a steady-state band; final |e| = "
            f"{fmt_s(m.get('final_error'))}"
        )
    if tc is not None and tc < float(run.t[-1]) and run.m_hat is not None:
        from coopmanip.reproduce import trial_metrics

        tm = trial_metrics(run)
        if "m_err" in tm:
            lines.append(
                f"estimates at t_control: |m_hat - m| <= {tm['m_err']:.3g} kg, "
                f"|J_hat - J| <= {tm['J_err']:.3g} kg m^2, |z_C_hat - z_C| <= "
                f"{tm['zC_err']:.3g} m, median |z_i_hat - z_i| = {tm['zi_err_median']:.3g} m"
            )
    return lines


def cmd_run(args: argparse.Namespace) -> int:
    # the figure process first: it imports matplotlib while this process imports the rest
    # (about half a second) and simulates (viz.server)
    from coopmanip.viz.server import FigureServer

    server = None if args.no_plots else FigureServer.if_wanted()
    try:
        return _run(args, server)
    finally:
        if server is not None:
            server.close()  # (a no-op once it was handed the run)


def _run(args: argparse.Namespace, server: FigureServer | None) -> int:
    from coopmanip.errors import EXIT_DIVERGED, EXIT_ESTIMATION_FAILED
    from coopmanip.io.rundir import check_output_dir
    from coopmanip.runner import STATUS_DIVERGED, run_scenario
    from coopmanip.scenario.checks import advisories
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.warm import compile_helper

    out = check_output_dir(args.out, overwrite=args.overwrite)  # before loading anything
    scenario = load_scenario(args.scenario, args.set)
    update, close = progress_bar(scenario.name or str(args.scenario), args.quiet)
    try:
        # a first run on a cold cache compiles the estimator on two cores (a team without
        # it runs a loop without its code: nothing for the helper to do)
        with compile_helper(bool(scenario.estimator.enabled)):
            run = run_scenario(
                scenario, out, progress=update, plots=not args.no_plots,
                overwrite=args.overwrite, figures=server,
            )  # fmt: skip
    except KeyboardInterrupt:
        close()
        if (out / "metrics.json").is_file():
            print(f"interrupted: partial results written to {out}", file=sys.stderr)
        raise
    close()
    m = run.metrics or {}
    est = m.get("estimation") or {}
    warn([w for w in advisories(scenario) if w != est.get("reason")])  # (said below)
    if args.format:
        from coopmanip.io.cli import export_run_dir

        export_run_dir(out, args.format, quiet=args.quiet)
    if m.get("status") == STATUS_DIVERGED:
        print(
            f"coopmanip: error: the run diverged: {m.get('stop_reason', '')}; the samples "
            f"before it are in {out} (completed = false)",
            file=sys.stderr,
        )
        return EXIT_DIVERGED
    if estimation_failed(m, out):
        return EXIT_ESTIMATION_FAILED
    for problem in est.get("diagnosis", []):
        print(f"warning: estimation: {problem}", file=sys.stderr)
    if not args.quiet:
        for line in run_summary(run, Path(args.out), not args.no_plots):
            print(line)
    return 0


def estimation_failed(metrics: dict, out: Path | str) -> bool:
    """Whether a run's estimation failed (``metrics["estimation"]["ok"]`` False); if so,
    say why on stderr, and whether the controller acted on the estimates, in two lines
    (``coopmanip run`` and ``coopmanip world`` then exit with status 3)."""
    est = metrics.get("estimation") or {}
    if not (est and est.get("ok") is False):
        return False
    print(f"coopmanip: estimation failed: {est.get('reason')}", file=sys.stderr)
    if est.get("control_ran"):  # the robots could not tell (runner._consensus_verdict)
        what = "the controller ran on these estimates"
    else:  # no reaching time, no convergence figures: control never ran on them
        what = "control never started (from the failed step on, the robots held zero force)"
    print(f"coopmanip: {what}; results in {out}", file=sys.stderr)
    return True
