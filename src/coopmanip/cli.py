"""The ``coopmanip`` command line.

``coopmanip run SCENARIO_OR_PRESET --out DIR [--set key=value]...``,
``coopmanip presets``, ``coopmanip show SCENARIO``, ``coopmanip plot DIR``,
``coopmanip reproduce [--out DIR]``, ``coopmanip export-mjcf SCENARIO -o FILE``,
``coopmanip tune SCENARIO [--write FILE]`` (exit 1 when controller.rho is below the bound).
``coopmanip run`` exits with status 3 when the estimation failed: a step ended without
enough signal, or the run ended before the schedule did (control never started), or the
consensus windows are too short for the graph (the controller ran on those estimates).

User errors (:class:`coopmanip.errors.CoopmanipError`: a bad scenario, a missing run
directory, ...) print one line ``coopmanip: error: ...`` on stderr and exit with status 2;
any other exception is a bug (traceback, exit 70), except one after SIGINT, SIGTERM or
SIGHUP arrived: the interrupt turned into another error by a library it was raised inside,
reported in one line with the interrupt's status. Exit statuses: 0 ok, 1 ``tune``: rho
below the bound, 2 user error, 3 estimation failed, 4 the run diverged, 70 internal error,
130 interrupted (SIGINT), 143 terminated (SIGTERM); see :mod:`coopmanip.errors`.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Sequence
from importlib import import_module
from pathlib import Path

from coopmanip.cli_options import check_frames, check_number, output_dir, output_file, write_text
from coopmanip.cli_run import cmd_run, progress_bar, run_summary, warn

__all__ = ["main", "progress_bar", "run_summary"]

#: Modules that add their own subcommands: each has ``add_parser(sub)``, which adds a
#: parser to the ``argparse`` sub-parsers and sets its ``func`` default.
_COMMAND_MODULES: tuple[str, ...] = (
    # one module per line
    "coopmanip.io.cli",
    "coopmanip.campaign.cli",
    "coopmanip.estimation.bound_cmd",
    "coopmanip.runtime.cli",
    "coopmanip.scenario.cli",
)


def _cmd_presets(args: argparse.Namespace) -> int:
    from coopmanip.scenario.loader import list_presets

    presets = list_presets()
    width = max(len(k) for k in presets)
    for name, desc in presets.items():
        print(f"{name:<{width}}  {desc}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from coopmanip.scenario.checks import advisories
    from coopmanip.scenario.loader import dumps, load_scenario

    if Path(args.scenario).is_dir():  # a run directory: its provenance and scenario
        from coopmanip.provenance import describe_run_dir

        sys.stdout.write(describe_run_dir(args.scenario))
        return 0
    scenario = load_scenario(args.scenario, args.set)
    sys.stdout.write(dumps(scenario))
    warn(advisories(scenario))
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    """Sec. IV-C: print the rho bound for a scenario; exit 0 if its controller.rho satisfies
    it, 1 if not; ``--write FILE``: the resolved scenario with the tuned rho."""
    from coopmanip.control.tuning import tune
    from coopmanip.runner import tune_problem
    from coopmanip.scenario.loader import dumps, load_scenario

    check_number("--samples", args.samples, lo=1, integer=True)
    check_number("--epsilon", args.epsilon, lo=0.0)
    check_number("--quantile", args.quantile, lo=0.0, hi=1.0, lo_open=True)
    if args.zeta_bar is not None:
        check_number("--zeta-bar", args.zeta_bar, lo=0.0)
    write = output_file(args.write, "--write") if args.write is not None else None
    scenario = load_scenario(args.scenario, args.set)
    report = tune(
        tune_problem(scenario),
        samples=args.samples,
        seed=args.seed,
        epsilon=args.epsilon,
        zeta_bar=args.zeta_bar,
        quantile=args.quantile,
    )
    sys.stdout.write(report.summary())
    if write is not None:
        tuned = load_scenario(
            args.scenario, [*args.set, *report.to_overrides(time_varying=args.time_varying)]
        )
        write_text(write, dumps(tuned))
        print(f"wrote {write} ({', '.join(report.to_overrides(time_varying=args.time_varying))})")
    return 0 if report.ok else 1


def _cmd_export_mjcf(args: argparse.Namespace) -> int:
    from coopmanip.errors import OutputError
    from coopmanip.runner import scenario_mjcf
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.mjcf import export_mjcf

    out = output_file(args.out, "--out")
    scenario = load_scenario(args.scenario, args.set)
    try:
        path = export_mjcf(scenario_mjcf(scenario), out)
    except OSError as exc:
        raise OutputError(f"{out}: cannot be written ({exc.strerror or exc})") from None
    print(f"wrote {path} (MuJoCo MJCF: body 'load', joints load_x/load_y/load_theta)")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from coopmanip.errors import OutputError
    from coopmanip.io.rundir import probe_writable
    from coopmanip.results import load_run
    from coopmanip.viz.figures import plot_run

    out = Path(args.dir) if args.out is None else output_dir(args.out, "--out")
    run = load_run(args.dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create it ({exc.strerror or exc})") from None
    probe_writable(out)
    try:
        paths = plot_run(run, out)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the figures ({exc.strerror or exc})") from None
    for p in paths:
        print(p)
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from coopmanip.results import load_run
    from coopmanip.viz.animate import animate_run

    run = load_run(args.dir)
    default = Path(args.dir) / "animation.mp4"
    out = output_file(args.out, "--out") if args.out is not None else default
    check_frames(run, args)
    bar = None

    def on_format(info) -> None:
        nonlocal bar
        if not args.quiet:
            print(f"format: {info.format.upper()}: {info.reason}", flush=True)
            from coopmanip.progress import bar as progress_bar

            bar = progress_bar("rendering", "frame", total=info.n_frames)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        info = _animate(
            animate_run,
            run,
            out,
            fps=args.fps,
            speed=args.speed,
            t_from=args.t_from,
            t_to=args.t_to,
            progress=progress,
            on_format=on_format,
            view=args.view,
        )
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        print(
            f"wrote {info.path} ({info.n_frames} frames, {info.fps:g} fps, "
            f"{info.duration:.2f} s, {info.size[0]}x{info.size[1]})"
        )
    return 0


def _animate(animate_run, *args, **kw):
    """``animate_run``, with a failure to write the video as a one-line error."""
    from coopmanip.errors import OutputError

    try:
        return animate_run(*args, **kw)
    except OSError as exc:
        raise OutputError(
            f"{exc.filename or 'video'}: cannot be written ({exc.strerror or exc})"
        ) from None


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from coopmanip.reproduce import ReproductionInterrupted, reproduce

    if args.jobs is not None:
        check_number("--jobs", args.jobs, lo=1, integer=True)
    check_number("--seeds", args.seeds, lo=1, integer=True)
    output_dir(args.out, "--out")
    try:
        reproduce(
            Path(args.out),
            seeds=args.seeds,
            quiet=args.quiet,
            quick=args.quick,
            jobs=args.jobs,
            animate=not args.no_animations,
            scheduler=args.scheduler,
        )
    except ReproductionInterrupted as exc:
        print(f"interrupted: finished trials are kept in {args.out}; run again to resume",
              file=sys.stderr)  # fmt: skip
        return 128 + int(exc.signal or 2)
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="coopmanip",
        description="Decentralized cooperative manipulation: simulate, estimate, control.",
    )
    p.add_argument("--version", action=_VersionAction, help="show the version and exit")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="simulate a scenario file or preset")
    r.add_argument("scenario", help="scenario .toml file or preset name (see 'presets')")
    r.add_argument("--out", "-o", required=True, help="run directory to write")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field, e.g. --set controller.kv=2 (repeatable)",
    )
    r.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a non-empty run directory (the old run stays until the new one is saved)",
    )
    r.add_argument(
        "--format",
        action="append",
        choices=("mcap", "parquet"),
        default=[],
        help="also write DIR/run.mcap (ROS 2) or DIR/run.parquet (repeatable)",
    )
    r.set_defaults(func=cmd_run)

    pr = sub.add_parser("presets", help="list the shipped scenario presets")
    pr.set_defaults(func=_cmd_presets)

    s = sub.add_parser(
        "show", help="print the fully resolved scenario as TOML (a run directory: + provenance)"
    )
    s.add_argument("scenario", help="scenario .toml file, preset name or run directory")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=_cmd_show)

    tu = sub.add_parser(
        "tune",
        help="bound the robust gain rho (Sec. IV-C); exit 0 if controller.rho is above it, 1 "
        "if below",
    )
    tu.add_argument("scenario", help="scenario .toml file or preset name")
    tu.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    tu.add_argument("--samples", type=int, default=2000, help="Monte Carlo samples of G-hat")
    tu.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    tu.add_argument("--epsilon", type=float, default=0.05, help="margin eps of the rule")
    tu.add_argument(
        "--zeta-bar",
        type=float,
        default=None,
        help="bound on |d zeta/dt| (default: estimated from the sensors)",
    )
    tu.add_argument(
        "--quantile", type=float, default=1.0, help="quantile of |G-hat| (default 1: max)"
    )
    tu.add_argument(
        "--time-varying",
        action="store_true",
        help="--write the time-varying rule (controller.rho and controller.rho_xd)",
    )
    tu.add_argument("--write", metavar="FILE", default=None, help="write the tuned scenario")
    tu.set_defaults(func=_cmd_tune)

    ex = sub.add_parser("export-mjcf", help="write the scenario's load as a MuJoCo MJCF model")
    ex.add_argument("scenario", help="scenario .toml file or preset name")
    ex.add_argument("--out", "-o", required=True, metavar="FILE", help="MJCF file to write")
    ex.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ex.set_defaults(func=_cmd_export_mjcf)

    pl = sub.add_parser("plot", help="(re)draw the figures of a run directory")
    pl.add_argument("dir")
    pl.add_argument("--out", "-o", default=None, help="where to write (default: DIR)")
    pl.set_defaults(func=_cmd_plot)

    an = sub.add_parser("animate", help="render the video of a run directory (MP4 or GIF)")
    an.add_argument("dir", help="run directory (written by 'run')")
    an.add_argument(
        "--out",
        "-o",
        default=None,
        help="run.mp4 or run.gif (default: DIR/animation.mp4)",
    )
    an.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25)")
    an.add_argument(
        "--speed",
        type=float,
        default=None,
        help="run seconds per video second (default: 1, or faster so the video lasts at most 30 s)",
    )
    an.add_argument(
        "--view",
        choices=("follow", "whole"),
        default="follow",
        help="follow: camera on the load with an overview inset (default); whole: the "
        "whole trajectory in view",
    )
    an.add_argument(
        "--from",
        dest="t_from",
        type=float,
        default=None,
        metavar="T",
        help="start time, s (default: the run's start)",
    )
    an.add_argument(
        "--to",
        dest="t_to",
        type=float,
        default=None,
        metavar="T",
        help="end time, s (default: the run's end)",
    )
    an.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    an.set_defaults(func=_cmd_animate)

    rp = sub.add_parser("reproduce", help="the paper's simulation campaign (Sec. V)")
    rp.add_argument("--out", "-o", default="results", help="output directory")
    rp.add_argument("--seeds", type=int, default=3, help="independent trials per case")
    rp.add_argument(
        "--quick", action="store_true", help="shorter estimation schedules (a first look, CI)"
    )
    rp.add_argument("--jobs", type=int, default=None, help="parallel trials (default: 2)")
    rp.add_argument("--no-animations", action="store_true", help="skip the animations")
    rp.add_argument(
        "--scheduler", default=None, metavar="ADDRESS",
        help="run the trials on a Dask cluster (scheduler address, or 'local')",
    )  # fmt: skip
    rp.add_argument("--quiet", "-q", action="store_true")
    rp.set_defaults(func=_cmd_reproduce)
    for module in _COMMAND_MODULES:
        import_module(module).add_parser(sub)
    return p


_PARSER: argparse.ArgumentParser | None = None


def _cached_parser() -> argparse.ArgumentParser:
    """The parser, built once per process (``main`` may be called many times)."""
    global _PARSER
    if _PARSER is None:
        _PARSER = _parser()
    return _PARSER


class _VersionAction(argparse.Action):
    """``--version``, looked up only when asked (the lookup scans the installed packages)."""

    def __init__(self, option_strings, dest, **kw) -> None:
        super().__init__(option_strings, dest, nargs=0, **kw)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from coopmanip.provenance import package_version

        print(f"coopmanip {package_version()}")
        parser.exit()


def _dump_stacks_on_sigusr1() -> None:
    """``kill -USR1 PID`` prints every thread's Python stack to stderr (to see where a run
    that seems stuck is); the run goes on."""
    import faulthandler
    import signal
    import threading

    if hasattr(signal, "SIGUSR1") and threading.current_thread() is threading.main_thread():
        with contextlib.suppress(ValueError, RuntimeError, OSError):
            faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``coopmanip`` command; returns the exit status (see the module
    docstring). SIGTERM and SIGHUP are handled like Ctrl-C: what was computed is saved."""
    from coopmanip import errors, signals

    _dump_stacks_on_sigusr1()
    args = _cached_parser().parse_args(argv)
    try:
        with signals.interrupts_from_signals():
            return int(args.func(args))
    except errors.CoopmanipError as exc:
        msg = " ".join(str(exc).split())
        print(f"coopmanip: error: {msg}", file=sys.stderr)
        if isinstance(exc, errors.DivergedError):
            return errors.EXIT_DIVERGED
        if isinstance(exc, errors.NoSamplesError):
            return exc.exit_code
        return errors.EXIT_USAGE
    except KeyboardInterrupt as exc:
        term = isinstance(exc, signals.Terminated) or signals.last_signal_name() == "SIGTERM"
        name = signals.last_signal_name() or "SIGINT"
        print(f"coopmanip: interrupted ({name})", file=sys.stderr)
        return errors.EXIT_SIGTERM if term else errors.EXIT_SIGINT
    except Exception as exc:
        sig = signals.last_signal_name()
        if sig is not None:
            # the interrupt, turned into another error by a library it was raised inside
            # (numpy does so in some of its calls): an interrupted run, not a bug
            print(
                f"coopmanip: interrupted ({sig}; it surfaced as {type(exc).__name__}: "
                f"{' '.join(str(exc).split())})",
                file=sys.stderr,
            )
            return errors.EXIT_SIGINT if sig == "SIGINT" else errors.EXIT_SIGTERM
        import traceback

        traceback.print_exc()
        print(
            "coopmanip: internal error: this is a bug in coopmanip, not in your input; please "
            "report it with the command and the traceback above",
            file=sys.stderr,
        )
        return errors.EXIT_BUG


def console(argv: Sequence[str] | None = None) -> int:
    """The ``coopmanip`` command as a program of its own (the console script, ``python -m
    coopmanip.cli``): :func:`main`, then the garbage collector's objects frozen.

    Python's shutdown ends with a garbage collection over every object still alive, and
    numba's compiler and matplotlib leave a great many: measured on ``run paper-n10``, the
    process took 0.5-0.8 s to exit after ``main`` returned, 0.15 s with the objects frozen
    (``gc.freeze``: the collector skips them; the process frees them as it ends). Callers
    that go on after :func:`main` (tests, scripts) call it directly instead.

    A crash of the interpreter (a fault in compiled code: numba's, a library's) prints
    every thread's Python stack on stderr before the process dies (``faulthandler``), so
    that it says where it happened."""
    import faulthandler

    with contextlib.suppress(ValueError, RuntimeError, OSError, AttributeError):
        faulthandler.enable(all_threads=True)
    status = main(argv)
    import gc

    gc.freeze()
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console())
