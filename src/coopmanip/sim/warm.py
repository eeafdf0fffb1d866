"""Compile (or load from the numba cache) every kernel entered from Python.

The built-in loop (``sim.loops.run_steps``) inlines the robot step, the sensors and the
network rounds, so running a simulation compiles none of them as functions of their
own. Everything else that Python calls directly is a compilation of its own: the
per-step entry point other physics backends use (``EngineRun.control``), the parts a
team stepped on threads calls once per step (``sim.team_threads``), the networked
nodes' kernels, MuJoCo's wrench reduction, and the standalone team step, sensors and
delivery that tools and tests call. :func:`warm_entry_points` calls each once on a
scratch run, so that later processes load them from the on-disk cache.

A large part of a cold compilation of the loop, and of the entry points, is the
estimator step's ordinary calls (the stage entries, Step 1's fit, the probes, the
samples: about 20 s of CPU, measured), which numba compiles as kernels of their own
while it types the step, one after the other. ``estimation.robot.step_kernels`` lists
them with the argument types the step passes, in the order numba reaches them; a second
process that compiles them in the opposite order (:func:`compile_estimator_kernels`)
meets the first in the middle, since each looks in the on-disk cache before it compiles
a kernel. :func:`compile_helper` starts such a process while the loop compiles on a cold
cache.
"""

from __future__ import annotations

import contextlib
import importlib.util
import subprocess
import sys
from collections.abc import Callable, Iterator

import numpy as np

from coopmanip.model.geometry import new_anchors
from coopmanip.network.rounds import deliver
from coopmanip.robot.step import team_step
from coopmanip.sim.engine import EngineRun
from coopmanip.sim.sensors import sense
from coopmanip.sim.spec import SimSpec

__all__ = [
    "compile_estimator_kernels",
    "compile_helper",
    "independent_entry_points",
    "stale_estimator_kernels",
    "warm_entry_points",
    "warm_team_threads",
]


def compile_estimator_kernels(*, reverse: bool = False) -> None:
    """Compile (or load from the cache) every kernel of
    ``estimation.robot.step_kernels``, last first with ``reverse``. Does nothing under
    ``NUMBA_DISABLE_JIT=1``."""
    from coopmanip.estimation.robot import step_kernels

    kernels = step_kernels()
    for kernel, sig in reversed(kernels) if reverse else kernels:
        if hasattr(kernel, "compile"):
            kernel.compile(sig)


def stale_estimator_kernels() -> list[str]:
    """The kernels of ``estimation.robot.step_kernels`` this process compiled (or loaded)
    for argument types other than the listed ones: after a cold compilation of the step,
    the list is out of date if this is not empty (the helper then compiles code no one
    uses). Empty where the step was loaded whole from the cache."""
    from coopmanip.estimation.robot import step_kernels

    out = []
    for kernel, sig in step_kernels():
        other = set(getattr(kernel, "overloads", {})) - {tuple(sig)}
        out += [f"{kernel.__name__}{tuple(map(str, o))}" for o in other]
    return out


@contextlib.contextmanager
def compile_helper(enabled: bool = True, *, cold: bool | None = None) -> Iterator[None]:
    """Around a first call of the engine's loop: on a cold cache, a second process
    compiles the estimator's kernels in reverse order meanwhile (see the module
    docstring), and is stopped when the block ends (whatever it compiled by then is in
    the cache). Nothing happens on a warm cache, or when not ``enabled``. ``cold``: whether
    the block compiles (default: whether the loop's code is missing from the cache)."""
    from coopmanip.sim.loops import loop_is_cached

    helper = None
    if enabled and (not loop_is_cached() if cold is None else cold):
        code = "from coopmanip.sim.warm import compile_estimator_kernels as c; c(reverse=True)"
        with contextlib.suppress(OSError):
            helper = subprocess.Popen(
                [sys.executable, "-c", code],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
    try:
        yield
    finally:
        if helper is not None:
            helper.terminate()
            helper.wait()


def warm_entry_points(spec: SimSpec) -> None:
    """Call once, on scratch arrays of a run of ``spec``, every compiled kernel that
    Python calls directly (see the module docstring); MuJoCo's only if it is installed.

    First the estimator's kernels in reverse order, the per-step entry point (which
    compiles the estimator's and the robot's steps as kernels of their own) and what
    calls them (the nodes' robot step, the standalone team step, MuJoCo), then
    :func:`independent_entry_points` in order: beside the loop's compilation in another
    process that goes through those last first once its loop is compiled (``make
    test``), the two compile each kernel once. Last, :func:`warm_team_threads`."""
    from coopmanip.runtime.common import warm_kernels

    run = EngineRun(spec)
    compile_estimator_kernels(reverse=True)
    run.control(0, run.q.copy())
    warm_kernels(spec)
    state, wrench, out = run.state.copy(), np.zeros_like(run.wrench), np.zeros_like(run.scratch)
    team_step(float(spec.t0), run.task, run.cfg, state, run.meas, run.inbox, run.n_in, wrench, out)
    if importlib.util.find_spec("mujoco") is not None:
        from coopmanip.sim.mujoco_backend import MujocoOptions, MujocoRun

        for opt in (
            MujocoOptions(apply="xfrc"),
            MujocoOptions(apply="xfrc", actuator_lag=0.01),
            MujocoOptions(apply="actuators"),
        ):
            MujocoRun(spec, opt).advance(2)
    for call in independent_entry_points(spec):
        call()
    warm_team_threads(spec)


def warm_team_threads(spec: SimSpec, *, if_ready: bool = False) -> None:
    """Call once the parts a team stepped on threads calls (``sim.team_threads``), on a
    scratch run of ``spec``. They call the robot's step as a kernel of its own: with
    ``if_ready``, only when that is in the cache already and they are not. (``make
    test``'s second process, whose loop inlines the robot's step, takes them this way
    once its loop is compiled, if the first has not reached them by then.)"""
    from coopmanip._jit import is_cached
    from coopmanip.robot.step import robot_step_paths
    from coopmanip.sim.control_step import sensed_robots_step

    if if_ready and (not is_cached(robot_step_paths) or is_cached(sensed_robots_step)):
        return
    run = EngineRun(spec)
    run.team_threads = 2
    run.advance(2)
    run.close_draws()


def independent_entry_points(spec: SimSpec) -> list[Callable[[], None]]:
    """The entry points of :func:`warm_entry_points` that need neither the robot's nor the
    estimator's step, each a call on scratch arrays of a run of ``spec``: the world
    node's kernels (sensing, logging, the load step, the reference), the sensors, the
    delivery."""
    from coopmanip.runtime.common import warm_kernels

    run = EngineRun(spec)

    def sensors() -> None:
        meas, noise = run.meas.copy(), np.zeros((spec.n, 2))
        sense(run.q, run.contacts_body, meas, True, float(spec.sigma), noise, False, new_anchors(1))

    def delivery() -> None:
        u = np.ones(len(run.indices))
        inbox = run.inbox.copy()
        deliver(1, run.hist.copy(), int(spec.latency), run.indptr, run.indices, inbox, 0.0, u)

    return [lambda: warm_kernels(spec, robot=False), sensors, delivery]
