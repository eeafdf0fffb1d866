"""Compile (or load from the numba cache) every kernel entered from Python.

The built-in loop (``sim.engine._run_steps``) inlines the robot step, the sensors and the
network rounds, so running a simulation compiles none of them as functions of their
own. Everything else that Python calls directly is a compilation of its own: the
per-step entry point other physics backends use (``EngineRun.control``), the networked
nodes' kernels, MuJoCo's wrench reduction, and the standalone team step, sensors and
delivery that tools and tests call. :func:`warm_entry_points` calls each once on a
scratch run, so that later processes load them from the on-disk cache.
"""

from __future__ import annotations

import importlib.util

import numpy as np

from coopmanip.network.rounds import deliver
from coopmanip.robot.step import team_step
from coopmanip.sim.engine import EngineRun
from coopmanip.sim.sensors import sense
from coopmanip.sim.spec import SimSpec

__all__ = ["warm_entry_points"]


def warm_entry_points(spec: SimSpec) -> None:
    """Call once, on scratch arrays of a run of ``spec``, every compiled kernel that
    Python calls directly (see the module docstring); MuJoCo's only if it is installed."""
    from coopmanip.runtime.common import warm_kernels

    run = EngineRun(spec)
    run.control(0, run.q.copy())
    warm_kernels(spec)
    state, wrench, out = run.state.copy(), np.zeros_like(run.wrench), np.zeros_like(run.scratch)
    team_step(float(spec.t0), run.task, run.cfg, state, run.meas, run.inbox, run.n_in, wrench, out)
    sense(run.q, run.contacts_body, run.meas, True, float(spec.sigma), np.zeros((spec.n, 2)), False)
    u = np.ones(len(run.indices))
    deliver(1, run.hist, int(spec.latency), run.indptr, run.indices, run.inbox, 0.0, u)
    if importlib.util.find_spec("mujoco") is not None:
        from coopmanip.sim.mujoco_backend import MujocoOptions, MujocoRun

        for opt in (
            MujocoOptions(apply="xfrc"),
            MujocoOptions(apply="xfrc", actuator_lag=0.01),
            MujocoOptions(apply="actuators"),
        ):
            MujocoRun(spec, opt).advance(2)
