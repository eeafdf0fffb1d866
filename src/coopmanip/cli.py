"""The ``coopmanip`` command line.

``coopmanip run SCENARIO_OR_PRESET --out DIR [--set key=value]...``,
``coopmanip presets``, ``coopmanip show SCENARIO``, ``coopmanip plot DIR``,
``coopmanip reproduce [--out DIR]``, ``coopmanip export-mjcf SCENARIO -o FILE``,
``coopmanip tune SCENARIO [--write FILE]`` (exit 1 when controller.rho is below the bound).

User errors (bad scenario, missing run directory, ...) print one line
``coopmanip: error: ...`` on stderr and exit with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import import_module
from pathlib import Path

__all__ = ["main"]

#: Modules that add their own subcommands: each has ``add_parser(sub)``, which adds a
#: parser to the ``argparse`` sub-parsers and sets its ``func`` default.
_COMMAND_MODULES: tuple[str, ...] = (
    # one module per line
    "coopmanip.runtime.cli",
)


def _progress_bar(desc: str, quiet: bool):
    """A tqdm progress callback that only appears for runs longer than one second."""
    if quiet:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(
        total=None,
        desc=desc,
        unit="step",
        unit_scale=True,
        delay=1.0,
        file=sys.stderr,
        leave=False,
        dynamic_ncols=True,
    )

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    return update, bar.close


def _cmd_run(args: argparse.Namespace) -> int:
    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario

    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out)
    update, close = _progress_bar(scenario.get("name") or str(args.scenario), args.quiet)
    try:
        run = run_scenario(scenario, out, progress=update, plots=not args.no_plots)
    except KeyboardInterrupt:
        close()
        print(f"interrupted: partial results written to {out}", file=sys.stderr)
        return 130
    close()
    for problem in ((run.metrics or {}).get("estimation") or {}).get("diagnosis", []):
        print(f"warning: estimation: {problem}", file=sys.stderr)
    if not args.quiet:
        m = run.metrics or {}
        ct = m.get("convergence_time")
        ct_text = f"{ct:.3f} s" if isinstance(ct, float) else "not reached"
        print(f"wrote {out}/ (trajectory.npz, metrics.json, figures)")
        print(
            f"convergence time (|e| < {m.get('threshold', 1e-3):g}): {ct_text}; "
            f"steady-state max |e| = {m.get('ss_max_error', float('nan')):.3g}"
        )
        if run.control_start is not None and run.control_start < run.t[-1]:
            from coopmanip.reproduce import trial_metrics

            tm = trial_metrics(run)
            rt = tm.get("convergence_time")
            print(
                f"control from t = {tm['t_control']:g} s: |e0| = {tm['e0']:.3g}, reaching "
                f"time into the steady-state band {tm['convergence_band']:.2g}: "
                + (f"{rt:.2f} s" if rt is not None else "not reached")
            )
            if "m_err" in tm:
                print(
                    f"estimates at t_control: |m_hat - m| <= {tm['m_err']:.3g} kg, "
                    f"|J_hat - J| <= {tm['J_err']:.3g} kg m^2, |z_C_hat - z_C| <= "
                    f"{tm['zC_err']:.3g} m, median |z_i_hat - z_i| = {tm['zi_err_median']:.3g} m"
                )
    return 0


def _cmd_presets(args: argparse.Namespace) -> int:
    from coopmanip.scenario.loader import list_presets

    presets = list_presets()
    width = max(len(k) for k in presets)
    for name, desc in presets.items():
        print(f"{name:<{width}}  {desc}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from coopmanip.scenario.loader import dumps, load_scenario

    sys.stdout.write(dumps(load_scenario(args.scenario, args.set)))
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    """Sec. IV-C: print the rho bound for a scenario; exit 0 if its controller.rho satisfies
    it, 1 if not; ``--write FILE``: the resolved scenario with the tuned rho."""
    from coopmanip.control.tuning import tune
    from coopmanip.scenario.loader import dumps, load_scenario

    scenario = load_scenario(args.scenario, args.set)
    report = tune(
        scenario,
        samples=args.samples,
        seed=args.seed,
        epsilon=args.epsilon,
        zeta_bar=args.zeta_bar,
        quantile=args.quantile,
    )
    sys.stdout.write(report.summary())
    if args.write:
        tuned = load_scenario(
            args.scenario, [*args.set, *report.to_overrides(time_varying=args.time_varying)]
        )
        out = Path(args.write)
        out.write_text(dumps(tuned), encoding="utf-8")
        print(f"wrote {out} ({', '.join(report.to_overrides(time_varying=args.time_varying))})")
    return 0 if report.ok else 1


def _cmd_export_mjcf(args: argparse.Namespace) -> int:
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.mjcf import export_mjcf

    path = export_mjcf(load_scenario(args.scenario, args.set), args.out)
    print(f"wrote {path} (MuJoCo MJCF: body 'load', joints load_x/load_y/load_theta)")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from coopmanip.plots import plot_run
    from coopmanip.results import load_run

    run = load_run(args.dir)
    out = Path(args.out) if args.out else Path(args.dir)
    for p in plot_run(run, out):
        print(p)
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from coopmanip.animate import animate_run
    from coopmanip.results import load_run

    run = load_run(args.dir)
    out = Path(args.out) if args.out else Path(args.dir) / "animation.mp4"
    bar = None

    def on_format(info) -> None:
        nonlocal bar
        if not args.quiet:
            print(f"format: {info.format.upper()}: {info.reason}", flush=True)
            from tqdm import tqdm

            bar = tqdm(
                total=info.n_frames,
                desc="rendering",
                unit="frame",
                file=sys.stderr,
                leave=False,
                dynamic_ncols=True,
            )

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        info = animate_run(
            run,
            out,
            fps=args.fps,
            speed=args.speed,
            t_from=args.t_from,
            t_to=args.t_to,
            progress=progress,
            on_format=on_format,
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


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from coopmanip.reproduce import reproduce

    reproduce(
        Path(args.out),
        seeds=args.seeds,
        quiet=args.quiet,
        quick=args.quick,
        jobs=args.jobs,
        animate=not args.no_animations,
    )
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="coopmanip",
        description="Decentralized cooperative manipulation: simulate, estimate, control.",
    )
    p.add_argument("--version", action="version", version=_version())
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
    r.set_defaults(func=_cmd_run)

    pr = sub.add_parser("presets", help="list the shipped scenario presets")
    pr.set_defaults(func=_cmd_presets)

    s = sub.add_parser("show", help="print the fully resolved scenario as TOML")
    s.add_argument("scenario")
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
        help="run.mp4 or run.gif (default: DIR/animation.mp4; GIF if ffmpeg is missing)",
    )
    an.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25)")
    an.add_argument(
        "--speed", type=float, default=1.0, help="run seconds per video second (default 1)"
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
    rp.add_argument("--quiet", "-q", action="store_true")
    rp.set_defaults(func=_cmd_reproduce)
    for module in _COMMAND_MODULES:
        import_module(module).add_parser(sub)
    return p


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coopmanip")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``coopmanip`` command; returns the exit status."""
    from coopmanip.errors import CoopmanipError

    args = _parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (CoopmanipError, ValueError, FileNotFoundError) as exc:
        msg = " ".join(str(exc).split())
        print(f"coopmanip: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("coopmanip: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
