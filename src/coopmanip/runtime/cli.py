"""Subcommands ``robot``, ``world`` and ``launch`` (the networked runtime)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path
from typing import Any

from coopmanip.errors import CoopmanipError
from coopmanip.runtime import MODES

__all__ = ["add_parser"]


def _sigterm_as_interrupt() -> None:
    def handler(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def _exit(args: argparse.Namespace, status: int) -> int:
    """``status``; a launched child (``--child``) leaves at once instead of returning: its
    results are written and its session closed, and the Zenoh runtime's teardown at
    interpreter exit can take seconds after a peer died."""
    if getattr(args, "child", False):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    return status


def _node_process() -> None:
    """Settings of a node process: hand the GIL over every 0.1 ms (default 5 ms), so a
    packet arriving on a Zenoh thread waits less for the main loop (measured: p99 one-way
    latency 1.7 ms -> 0.27 ms on a loaded 2-core machine)."""
    sys.setswitchinterval(1e-4)


def _freeze_gc() -> None:
    """Everything a node built before its run lives to the end: move it out of the
    collector's reach (``gc.freeze``), so no collection during the run walks the
    interpreter's whole heap (tens of ms with numba loaded: a missed real-time tick)."""
    import gc

    gc.collect()
    gc.freeze()


def _positive(kind: type, what: str):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected a number, got {text!r}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"{what}: must be > 0, got {text}")
        return v

    return parse


def _rt_priority(text: str) -> int:
    from coopmanip.runtime.priority import PRIORITY_RANGE

    lo, hi = PRIORITY_RANGE
    try:
        v = int(text)
    except ValueError:
        v = lo - 1
    if not lo <= v <= hi:
        raise argparse.ArgumentTypeError(f"expected an integer {lo}..{hi}, got {text!r}")
    return v


def _add_rt_priority(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rt-priority", type=_rt_priority, default=None, metavar="P",
        help="run the steps under real-time scheduling (Linux SCHED_FIFO) at priority P, "
        "1..99: a node then preempts ordinary processes at once (needs root, CAP_SYS_NICE "
        "or an rtprio limit; default: the ordinary scheduler)",
    )  # fmt: skip


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="override a scenario field (repeatable; every node must use the same)",
    )  # fmt: skip
    p.add_argument(
        "--session", default="default",
        help="name of the run on the network: keys are coopmanip/<session>/... (default: "
        "default)",
    )  # fmt: skip
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # by launch
    p.add_argument(
        "--mode", choices=MODES, default="lockstep",
        help="lockstep: the world's tick orders everything; realtime: wall-clock ticks",
    )  # fmt: skip
    _add_rt_priority(p)


def _cmd_robot(args: argparse.Namespace) -> int:
    from coopmanip.runtime.priority import check_realtime, enter_realtime
    from coopmanip.runtime.robot_node import RobotNode
    from coopmanip.runtime.transport import Transport, check_endpoint
    from coopmanip.scenario.loader import load_scenario

    _node_process()
    check_realtime(args.rt_priority)  # refused: say so before waiting on the network
    scenario = load_scenario(args.scenario, args.set)
    ep = check_endpoint(args.connect, "--connect")
    node = RobotNode(  # checks --id before anything waits on the network
        scenario, args.id, None, session=args.session, mode=args.mode, timeout=args.timeout
    )
    links = node.neighbour_links(args.neighbour)  # checks every --neighbour J=ENDPOINT
    if args.listen is None and links:
        raise CoopmanipError("--neighbour needs --listen (this robot's own endpoint)")
    node.warm()
    if args.listen is None:  # a client of the world: messages go through its router
        tr = Transport("client", connect=[ep], connect_timeout=args.connect_timeout)
    else:  # a peer: messages go straight to and from the neighbours
        own = check_endpoint(args.listen, "--listen")
        tr = Transport("peer", listen=[own], connect=[ep, *links])
    node.t = tr
    try:
        node.subscribe()
        _freeze_gc()  # before the handshake: the world's step 0 follows it at once
        if args.rt_priority is not None:  # (every thread: Zenoh's have started by now)
            enter_realtime(args.rt_priority)
        node.handshake(args.connect_timeout)
        code = node.run()
        if not args.quiet:
            print(f"robot {args.id}: {node.steps} steps; world stopped the run (status {code})")
    finally:
        tr.close()
    return _exit(args, 0)


def _cmd_world(args: argparse.Namespace) -> int:
    from coopmanip.cli import progress_bar
    from coopmanip.cli_run import estimation_failed
    from coopmanip.errors import EXIT_ESTIMATION_FAILED
    from coopmanip.runtime.transport import Transport, check_endpoint
    from coopmanip.runtime.world_node import run_world
    from coopmanip.scenario.loader import load_scenario

    _sigterm_as_interrupt()
    _node_process()
    scenario = load_scenario(args.scenario, args.set)
    ep = check_endpoint(args.listen, "--listen")

    def log(msg: str) -> None:
        if not args.quiet or msg.startswith("world: refused"):
            print(msg, file=sys.stderr, flush=True)

    if args.child:

        def update(done: int, total: int) -> None:
            print(f"@progress {done} {total}", flush=True)

        close = lambda: None  # noqa: E731
    else:
        update, close = progress_bar(scenario.name or str(args.scenario), args.quiet)
    tr = Transport("router", listen=[ep])
    try:
        res = run_world(
            scenario, tr, Path(args.out), session=args.session, mode=args.mode,
            rate=args.rate, timeout=args.timeout, budget=args.budget,
            connect_timeout=args.connect_timeout, progress=update, plots=not args.no_plots,
            overwrite=args.overwrite, log=log, on_ready=_freeze_gc,
            rt_priority=args.rt_priority,
        )  # fmt: skip
    finally:
        close()
        tr.close()
    if res.message:
        print(res.message, file=sys.stderr, flush=True)
    if res.run is not None:
        if res.status:
            print(f"partial results written to {args.out} (completed = false)", file=sys.stderr)
        else:
            if args.format:
                from coopmanip.io.cli import export_run_dir

                export_run_dir(args.out, args.format, quiet=args.quiet)
            if not args.quiet:
                from coopmanip.cli import run_summary

                for line in run_summary(res.run, Path(args.out), not args.no_plots):
                    print(line)
        if not args.quiet or res.status:
            print(summary(res.stats), flush=True)
        if not res.status and estimation_failed(res.run.metrics or {}, args.out):
            return _exit(args, EXIT_ESTIMATION_FAILED)  # (as coopmanip run)
    return _exit(args, res.status)


def _cmd_launch(args: argparse.Namespace) -> int:
    from coopmanip.cli import progress_bar
    from coopmanip.io.rundir import check_output_dir
    from coopmanip.runtime.launcher import launch
    from coopmanip.scenario.loader import load_scenario

    check_output_dir(args.out, overwrite=args.overwrite)  # before starting any process
    scenario = load_scenario(args.scenario, args.set)  # fail early on a bad scenario
    n = int(scenario.team.n)
    update, close = progress_bar(scenario.name or str(args.scenario), args.quiet)
    try:
        return launch(
            args.scenario, args.set, args.out, n=n, mode=args.mode, rate=args.rate,
            timeout=args.timeout, connect_timeout=args.connect_timeout, quiet=args.quiet,
            plots=not args.no_plots, overwrite=args.overwrite, formats=args.format,
            progress=update, rt_priority=args.rt_priority,
        )  # fmt: skip
    finally:
        close()


def add_parser(sub) -> None:
    """Add ``robot``, ``world`` and ``launch`` to the ``coopmanip`` sub-parsers."""
    r = sub.add_parser("robot", help="run one robot as its own process (robot_step over Zenoh)")
    r.add_argument("--id", type=int, required=True, help="robot index, 0..n-1")
    r.add_argument("--scenario", required=True, help="scenario .toml file or preset name")
    r.add_argument(
        "--connect", required=True, metavar="ENDPOINT",
        help="the world's Zenoh endpoint, e.g. tcp/192.168.1.10:7447",
    )  # fmt: skip
    r.add_argument(
        "--listen", metavar="ENDPOINT", default=None,
        help="this robot's own endpoint, e.g. tcp/192.168.1.11:7448: its neighbours "
        "connect to it and its messages go straight to them (default: none; messages "
        "then go through the world)",
    )  # fmt: skip
    r.add_argument(
        "--neighbour", action="append", default=[], metavar="J=ENDPOINT",
        help="neighbour J's --listen endpoint (repeatable); the robot connects to the "
        "neighbours with a lower id, the others connect to it",
    )  # fmt: skip
    _common(r)
    r.add_argument(
        "--timeout", type=_positive(float, "--timeout"), default=10.0,
        help="give up when the world is silent this long during the run, s (default 10)",
    )  # fmt: skip
    r.add_argument(
        "--connect-timeout", type=_positive(float, "--connect-timeout"), default=60.0,
        help="give up when the world has not started the run after this long, s",
    )  # fmt: skip
    r.add_argument("--quiet", "-q", action="store_true")
    r.set_defaults(func=_cmd_robot)

    w = sub.add_parser("world", help="run the load (physics + sensors) as its own process")
    w.add_argument("--scenario", required=True, help="scenario .toml file or preset name")
    w.add_argument(
        "--listen", required=True, metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (all interfaces) or "
        "tcp/127.0.0.1:7447",
    )  # fmt: skip
    w.add_argument("--out", "-o", required=True, help="run directory to write")
    _common(w)
    _world_options(w)
    w.add_argument(
        "--budget", type=float, default=0.8,
        help="real time: fraction of the period robots have to answer (default 0.8)",
    )  # fmt: skip
    w.set_defaults(func=_cmd_world)

    la = sub.add_parser(
        "launch", help="run the world and one process per robot on loopback over Zenoh"
    )
    la.add_argument("scenario", help="scenario .toml file or preset name")
    la.add_argument("--out", "-o", required=True, help="run directory to write")
    la.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    la.add_argument("--mode", choices=MODES, default="lockstep")
    _add_rt_priority(la)
    _world_options(la)
    la.set_defaults(func=_cmd_launch)


def _world_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rate", type=_positive(float, "--rate"), default=100.0,
        help="real-time tick rate, Hz (default 100; one tick advances the scenario's dt)",
    )  # fmt: skip
    p.add_argument(
        "--timeout", type=_positive(float, "--timeout"), default=1.0,
        help="a robot silent this long is dead or hung: the run ends, s (default 1)",
    )  # fmt: skip
    p.add_argument(
        "--connect-timeout", type=_positive(float, "--connect-timeout"), default=60.0,
        help="how long to wait for every robot to connect, s (default 60)",
    )  # fmt: skip
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument(
        "--overwrite", action="store_true",
        help="replace a non-empty run directory (the old run stays until the new one is saved)",
    )  # fmt: skip
    p.add_argument(
        "--format", action="append", choices=("mcap", "parquet"), default=[],
        help="also write DIR/run.mcap (ROS 2) or DIR/run.parquet (repeatable)",
    )  # fmt: skip


def summary(stats: dict[str, Any]) -> str:
    """A few lines on the run's timing for the terminal."""
    lines = [
        f"{stats['ticks']} steps in {stats['wall_seconds']:.2f} s "
        f"({stats['ticks_per_second'] or 0:.0f} steps/s, {stats['mode']}"
        + (f" at {stats['rate_hz']:g} Hz" if stats["rate_hz"] else "")
        + (f", {stats['scheduling']}" if stats.get("scheduling") else "")
        + f"); missed deadlines: {stats['missed_total']} "
        f"({100 * stats['missed_fraction']:.3f} %), world overruns: {stats['world_overruns']}"
    ]
    for r in stats["robots"]:
        med = r["response_ms_median"]
        p99 = r["response_ms_p99"]
        age = r["msg_age_rounds_max"]
        lines.append(
            f"  robot {r['id']}: on time {r['on_time']}, missed {r['missed']}, late "
            f"{r['late']}, response median {med if med is None else round(med, 3)} ms, p99 "
            f"{p99 if p99 is None else round(p99, 3)} ms, max message age "
            f"{age if age is None else int(age)} rounds"
        )
    return "\n".join(lines)
