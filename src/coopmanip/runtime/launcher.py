"""``coopmanip launch``: the world and n robot processes on loopback, started and stopped.

The launcher picks free ports, starts ``coopmanip world --listen tcp/127.0.0.1:PORT``
and ``coopmanip robot --id i --connect tcp/127.0.0.1:PORT --listen tcp/127.0.0.1:PORT_i
--neighbour j=tcp/127.0.0.1:PORT_j ...`` for every robot (messages go straight between
neighbours; each process in its own process group, each dying with the launcher through
``PR_SET_PDEATHSIG`` on Linux), shows the world's progress, and returns the world's exit
status. On Linux the nodes are forked from the launcher once it has loaded their code and
kernels, unless the launcher's process has opened a Zenoh session (``runtime.spawn``);
each is still a process of its own with its own Zenoh session. Whatever happens - a run
that ends, a robot that dies, Ctrl-C, SIGTERM - every process it started is stopped before
it returns.
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO

from coopmanip.errors import EXIT_ROBOT_FAULT
from coopmanip.runtime import spawn
from coopmanip.runtime.priority import check_realtime
from coopmanip.runtime.spawn import Node

__all__ = ["Launch", "free_port", "launch"]

PROGRESS_PREFIX = "@progress "


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _free_endpoints(n: int, taken: set[int]) -> list[str]:
    """``n`` loopback TCP endpoints on distinct free ports (none of ``taken``)."""
    eps: list[str] = []
    while len(eps) < n:
        p = free_port()
        if p not in taken:
            taken.add(p)
            eps.append(f"tcp/127.0.0.1:{p}")
    return eps


@dataclass
class Launch:
    """Processes of one launch: ``world`` and ``robots`` (``subprocess.Popen``, or
    :class:`~coopmanip.runtime.spawn.Forked` with the same interface)."""

    world: Node | None = None
    robots: list[Node] = field(default_factory=list)

    def pids(self) -> list[int]:
        """Process ids of every child started so far."""
        return [p.pid for p in ([self.world] if self.world else []) + self.robots]

    def stop_all(self, grace: float = 1.0) -> None:
        """SIGTERM every child still running, SIGKILL after ``grace`` s, reap them all."""
        procs = [p for p in ([*self.robots, self.world]) if p is not None]
        for p in procs:
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                except ProcessLookupError:  # pragma: no cover
                    pass
        end = time.monotonic() + grace
        for p in procs:
            try:
                p.wait(timeout=max(end - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _world_cmd(
    common: list[str],
    ep: str,
    out: str,
    *,
    rate: float,
    timeout: float,
    connect_timeout: float,
    quiet: bool,
    plots: bool,
    overwrite: bool,
    formats: Sequence[str],
) -> list[str]:
    """The world process's arguments to ``coopmanip`` (listening on ``ep``)."""
    world_cmd = [
        "world", *common, "--listen", ep, "--out", str(out), "--rate", str(rate),
        "--timeout", str(timeout), "--connect-timeout", str(connect_timeout),
        "--child",
    ]  # fmt: skip
    if quiet:
        world_cmd.append("--quiet")
    if not plots:
        world_cmd.append("--no-plots")
    if overwrite:
        world_cmd.append("--overwrite")
    for fmt in formats:
        world_cmd += ["--format", fmt]
    return world_cmd


def _robot_cmd(common: list[str], i: int, ep: str, robot_eps: list[str], g) -> list[str]:
    """Robot ``i``'s arguments to ``coopmanip``: the world at ``ep``, its own endpoint and
    its neighbours' on the communication graph ``g``."""
    return [
        "robot", *common, "--id", str(i), "--connect", ep, "--child", "--listen",
        robot_eps[i],
        *(f"--neighbour={j}={robot_eps[j]}" for j in g.indices[g.indptr[i] : g.indptr[i + 1]]),
    ]  # fmt: skip


def _pump(
    stream: IO[str], started: threading.Event, progress: Callable[[int, int], None] | None
) -> None:
    """Forward the world's stdout, turning its progress lines into ``progress`` calls
    (the first one sets ``started``)."""
    for line in stream:
        if line.startswith(PROGRESS_PREFIX):
            started.set()
            if progress is not None:
                done, total = line[len(PROGRESS_PREFIX) :].split()
                progress(int(done), int(total))
        else:
            sys.stdout.write(line)
            sys.stdout.flush()


def _load_and_compile(
    scenario: str, overrides: Sequence[str], quiet: bool, err: IO[str], fork: bool
):
    """The scenario's :class:`~coopmanip.sim.spec.SimSpec`. On a cold numba cache, first
    compile the nodes' kernels here, once (beside a helper process for the estimator's:
    ``sim.warm.compile_helper``), so that the world and the ``n`` robots load them
    instead of each compiling the same code at once. With ``fork`` (the nodes are forked
    from this process) also load the nodes' code and kernels here on a warm cache."""
    from coopmanip._jit import is_cached
    from coopmanip.robot.step import robot_step
    from coopmanip.runtime.common import warm_kernels
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.warm import compile_helper

    spec = build_spec(load_scenario(scenario, list(overrides)))
    cold = not is_cached(robot_step)
    if cold and not quiet:
        print("launch: compiling the kernels once (a cold numba cache)", file=err, flush=True)
    if cold or fork:
        with compile_helper(cold, cold=True):
            (spawn.preload if fork else warm_kernels)(spec)
    return spec


def launch(
    scenario: str,
    overrides: Sequence[str],
    out: str,
    *,
    n: int,
    mode: str = "lockstep",
    rate: float = 100.0,
    timeout: float = 1.0,
    connect_timeout: float = 60.0,
    quiet: bool = False,
    plots: bool = True,
    overwrite: bool = False,
    formats: Sequence[str] = (),
    progress: Callable[[int, int], None] | None = None,
    on_start: Callable[[Launch], None] | None = None,
    err: IO[str] | None = None,
    fork: bool | None = None,
    rt_priority: int | None = None,
) -> int:
    """Run ``scenario`` (file or preset, with ``--set`` overrides) as a world and ``n``
    robot processes on loopback; write the run directory ``out``; return the exit status
    (the world's: 0 done, 3 done but the estimation failed, 5 robot fault, 130
    interrupted; 2 if a robot failed to start).

    ``overwrite`` and ``formats`` are the world's ``--overwrite`` and ``--format``.
    ``on_start(launch)`` is called once every process is started (tests use it to find
    the pids). ``fork``: fork the nodes from this process instead of executing each
    afresh (``runtime.spawn``); by default, where that is safe
    (:func:`~coopmanip.runtime.spawn.fork_is_safe`: Linux, and no Zenoh session opened in
    this process). ``rt_priority``: every node runs its steps under ``SCHED_FIFO`` at that
    priority (:mod:`coopmanip.runtime.priority`; a refusal is a ``CoopmanipError`` raised
    before any process starts). Every child is stopped before this returns.
    """
    check_realtime(rt_priority)
    fork = spawn.fork_is_safe() if fork is None else fork
    err = err or sys.stderr
    session = f"launch-{os.getpid()}-{secrets.token_hex(4)}"
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    g = _load_and_compile(scenario, overrides, quiet, err, fork).graph
    robot_eps = _free_endpoints(n, {port})
    common = ["--scenario", scenario, "--session", session, "--mode", mode]
    common += [] if rt_priority is None else ["--rt-priority", str(int(rt_priority))]
    for item in overrides:
        common += ["--set", item]
    world_cmd = _world_cmd(
        common, ep, out, rate=rate, timeout=timeout, connect_timeout=connect_timeout,
        quiet=quiet, plots=plots, overwrite=overwrite, formats=formats,
    )  # fmt: skip
    procs = Launch()
    started = threading.Event()
    previous = signal.getsignal(signal.SIGTERM)

    def on_term(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        signal.signal(signal.SIGTERM, on_term)
    try:
        procs.world = spawn.start_node(world_cmd, stdout=True, fork=fork)
        for i in range(n):
            argv = _robot_cmd(common, i, ep, robot_eps, g)
            procs.robots.append(spawn.start_node(argv, stdout=False, fork=fork))
        # (after the forks: a forked node gets no copy of a thread)
        reader = threading.Thread(
            target=_pump, args=(procs.world.stdout, started, progress), daemon=True
        )
        reader.start()
        if on_start is not None:
            on_start(procs)
        return _supervise(procs, started, timeout, err, reader)
    except KeyboardInterrupt:
        _interrupt_world(procs, err)
        return 130
    finally:
        procs.stop_all()
        if in_main:
            signal.signal(signal.SIGTERM, previous)


def _interrupt_world(procs: Launch, err: IO[str]) -> None:
    """Ctrl-C / SIGTERM: let the world write the partial run (SIGINT, 10 s), then say so."""
    w = procs.world
    if w is not None and w.poll() is None:
        w.send_signal(signal.SIGINT)  # the world writes the partial run
        try:
            w.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            pass
    print("launch: interrupted; every process stopped", file=err, flush=True)


def _supervise(
    procs: Launch, started: threading.Event, timeout: float, err: IO[str], reader: threading.Thread
) -> int:
    world = procs.world
    assert world is not None
    dead_at: float | None = None
    while True:
        code = world.poll()
        if code is not None:
            reader.join(timeout=1.0)
            return int(code)
        for i, p in enumerate(procs.robots):
            rc = p.poll()
            if rc is None:
                continue
            if not started.is_set():
                print(
                    f"launch: robot {i} exited with status {rc} before the run started",
                    file=err,
                    flush=True,
                )
                return 2
            if dead_at is None:  # the world detects it, writes the partial run and exits
                dead_at = time.monotonic()
        if dead_at is not None and time.monotonic() - dead_at > timeout + 10.0:
            print("launch: the world did not end after a robot died; stopping", file=err)
            return EXIT_ROBOT_FAULT
        time.sleep(0.02)
