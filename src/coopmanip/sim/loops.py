"""The engine's compiled loops: many control steps of an in-process team with the built-in
physics, in one call from Python (``sim.engine.EngineRun.advance``).

Per step ``k`` a loop runs ``sim.control_step.control_step`` (inlined: the sensors, the
network, every robot's ``robot_step``, the logs), then eq. (1) over ``[t_k, t_k+1)`` with the
wrenches held (``model.load``). It is compiled for the robot step's paths a team needs
(``robot.step.paths_needed``, :func:`loop_for`: three loops at most), those paths
constants of its code (:func:`loop_with`): numba leaves the others out of it.
:data:`run_steps` holds every path
(a team with the estimator on); the loop of a team without the estimator is a fraction of
its code and of its cold compilation, and runs the partial law about 10 % faster
(benchmarks/HISTORY.md), with the same results (``tests/sim/test_engine_modes.py``).
"""

from __future__ import annotations

from collections.abc import Callable

from coopmanip._jit import is_cached, njit, njit_inline
from coopmanip.model.load import load_step
from coopmanip.sim.control_step import cheap_mod, control_step, log_step

__all__ = [
    "finish_step",
    "loads_from_cache",
    "loop_for",
    "loop_is_cached",
    "loop_with",
    "run_steps",
]


def loads_from_cache(loop: Callable[..., None]) -> bool:
    """Whether the next call of the engine's loop ``loop`` loads its machine code from
    the numba cache: none is loaded in this process yet, and the cache holds it."""
    return getattr(loop, "overloads", None) == {} and loop_is_cached(loop)


def loop_is_cached(loop: Callable[..., None] | None = None) -> bool:
    """Whether the numba cache holds compiled code of the engine's loop ``loop`` (default:
    the one with every path of the robot step, ``run_steps``) for this package's
    sources; True under ``NUMBA_DISABLE_JIT=1``."""
    return is_cached(run_steps if loop is None else loop)


def loop_with(estimator: bool, sensed_twist: bool, robust: bool) -> Callable[..., None]:
    """The engine's compiled loop for robot steps with the paths ``estimator, sensed_twist,
    robust`` (``robot.step.robot_step_paths``, ``paths_needed``), constants of its code:
    numba leaves out of it the code of the paths they exclude, and the results are those
    of the loop with every path."""

    def loop(
        k0, k1, kb, clock, q, team, net, sensors, ref, logs, noise_buf, loss_buf,
        mass, inertia, substeps, anchors,
    ):  # fmt: skip
        """Steps ``k0 .. k1 - 1`` with the built-in physics: the control step, then eq.
        (1) over ``[t_k, t_k+1)`` (mass kg, inertia kg m^2, ``substeps`` RK4 substeps;
        ``anchors`` the physics' attitude cosine anchor, ``model.load.integrate_zoh``).
        The random draws of step ``k`` are ``noise_buf[k - kb]`` and ``loss_buf[k - kb]``
        (a single row of ones when there is no loss)."""
        nl = loss_buf.shape[0]
        for k in range(k0, k1):
            j = k - kb
            lossu = loss_buf[cheap_mod(j, nl)]
            control_step(
                k, clock, q, team, net, sensors, ref, logs, noise_buf[j], lossu,
                estimator, sensed_twist, robust,
            )  # fmt: skip
            load_after(k, clock, q, team, sensors, mass, inertia, substeps, anchors)

    # a name of its own per set of paths: numba's cache keeps one index file per name
    tag = "".join("1" if f else "0" for f in (estimator, sensed_twist, robust))
    loop.__name__ = loop.__qualname__ = f"run_steps_{tag}"
    return njit(loop)


#: the loop with every path of the robot step (a team with the estimator on)
run_steps = loop_with(True, True, True)
#: the loops without some of them, made on first use (:func:`loop_for`)
_LOOPS: dict[tuple[bool, bool, bool], Callable[..., None]] = {}


def loop_for(paths: tuple[bool, bool, bool]) -> Callable[..., None]:
    """The engine's loop for a team whose robots need the robot step's paths ``paths``
    (``robot.step.paths_needed``). With the estimator: the loop with every path. Without
    it, one of two loops: the partial law's of Sec. III (neither the twist from the sensors
    nor the robust law) when the team needs neither, else the loop with both. Each loop
    is a compilation of its own on a cold cache (8-33 s), so only these three are made."""
    estimator, sensed_twist, robust = paths
    if estimator:
        return run_steps
    either = sensed_twist or robust
    key = (False, either, either)
    if key not in _LOOPS:
        _LOOPS[key] = loop_with(*key)
    return _LOOPS[key]


@njit_inline
def load_after(k, clock, q, team, sensors, mass, inertia, substeps, anchors):
    """The built-in physics after step ``k``: eq. (1) over ``[t_k, t_k+1)`` with the team's
    wrenches held (none after the last step)."""
    if k < clock.n_steps:
        load_step(q, sensors.contacts_body, team.wrench, mass, inertia, clock.dt, substeps, anchors)


@njit
def finish_step(k, clock, q, team, sensors, ref, logs, mass, inertia, substeps, anchors):
    """The end of step ``k`` when the robots ran on threads (``EngineRun.advance``): the
    logs, then the built-in physics, as in ``run_steps``."""
    log_step(k, clock, q, team, ref, logs)
    load_after(k, clock, q, team, sensors, mass, inertia, substeps, anchors)
