"""One control step of an in-process team, everything but the physics, in compiled parts.

Per control step ``k`` (time ``t_k = t0 + k dt``) of Fig. 2, for every robot:

1. **sense** (:func:`sense_step`) - every robot's own measurement record from the load
   state (``sim.sensors``), and the task ``x^d(t_k)`` (``sim.reference``);
2. **robots** (:func:`robots_step`) - on round steps each robot receives the messages of
   ``latency`` rounds ago (``network.rounds.deliver_to``), then runs ``robot_step`` from
   its own records only (``robot.step``);
3. **log** (:func:`log_step`) - every ``log_every`` steps (and the last one).

:func:`control_step` is the three in order. The engine's compiled loop
(``sim.loops``) inlines it and integrates the load after it; physics backends
other than the built-in one call it once per step (``EngineRun.control``); a team split
over threads (``sim.team_threads``) calls :func:`task_step` and then, on each thread,
:func:`sensed_robots_step` for its range of robots. The networked runtime
(``coopmanip.runtime``) runs the same parts, with step 2 split across the robot
processes.

Step 2 is a loop over the robots with no order between them: robot ``i`` reads only row
``i`` of the team's arrays (its inbox, records and outbox) and the outboxes of a past
round, which no robot writes in this one (``network.rounds.history_depth``). So robot
``i``'s delivery can come right before its step (its inbox is then still in cache), and
ranges of robots can run at once.
"""

from __future__ import annotations

from coopmanip._jit import njit, njit_inline
from coopmanip.model.geometry import anchored_cos_sin
from coopmanip.model.load import NQ, TH
from coopmanip.network.rounds import deliver_to
from coopmanip.robot import layout as L
from coopmanip.robot.step import robot_step_paths
from coopmanip.sim.reference import eval_reference
from coopmanip.sim.sensors import sense_robots

__all__ = [
    "cheap_mod", "control_step", "control_step_all_paths", "log_step", "robots_step",
    "sense_step", "task_step", "sensed_robots_step",
]  # fmt: skip


@njit_inline
def cheap_mod(a: int, b: int) -> int:
    """``a % b`` for ``a >= 0``, ``b >= 1``, skipping the integer division (tens of cycles,
    several per step) when the answer is known: ``b == 1`` or ``a < b``."""
    if a < b:
        return a
    if b == 1:
        return 0
    return a % b


@njit_inline
def _task_and_attitude(k, clock, q, sensors, ref):
    """The task record (``ref.task``) at ``t_k``; returns the cosine and sine of the load's
    attitude ``q[2]`` from the sensors' anchor (``model.geometry.anchored_cos_sin``)."""
    eval_reference(
        ref.terms, ref.table_t, ref.table_x, clock.t0 + k * clock.dt, ref.task, ref.anchors
    )
    return anchored_cos_sin(sensors.anchors, 0, q[TH])


@njit_inline
def _sense_range(k, q, c, s, sensors, team, noise, a, b):
    """The measurement records of robots ``a .. b-1`` at step ``k`` (``sim.sensors``)."""
    fresh = cheap_mod(k, sensors.sensor_period) == 0
    sense_robots(
        q, c, s, sensors.contacts_body, team.meas, fresh, sensors.sigma, noise,
        sensors.oracle, a, b,
    )  # fmt: skip


@njit_inline
def sense_step(k, clock, q, sensors, team, ref, noise):
    """Step 1 at step ``k`` for load state ``q`` (6,): every robot's sensor record
    (``team.meas``) from ``noise`` (n, 2) standard normals, and the task record
    (``ref.task``) at ``t_k``."""
    c, s = _task_and_attitude(k, clock, q, sensors, ref)
    _sense_range(k, q, c, s, sensors, team, noise, 0, team.meas.shape[0])


@njit_inline
def robots_step(k, clock, team, net, ref, lossu, a, b, estimator, sensed_twist, robust):
    """Step 2 at step ``k`` for robots ``a .. b-1``: on a round step each receives the
    round's messages (``lossu``: one uniform draw per delivery, in CSR order), then runs
    its ``robot_step`` (with the paths ``estimator, sensed_twist, robust`` of
    ``robot.step.robot_step_paths``); its message goes to its row of the round's
    outboxes."""
    t = clock.t0 + k * clock.dt
    tm = team
    depth = tm.hist.shape[0]
    if cheap_mod(k, net.comm_period) == 0:
        r = k if net.comm_period == 1 else k // net.comm_period
        out = tm.hist[cheap_mod(r, depth)]
        q = r - net.latency  # the round delivered (none before the first)
    else:
        out = tm.scratch
        q = -1
    src = tm.hist[cheap_mod(max(q, 0), depth)]
    # (one call site of robot_step: the loop inlines it, and each site is compiled anew)
    for i in range(a, b):
        if q >= 0:
            deliver_to(i, src, net.indptr, net.indices, tm.inbox[i], net.loss, lossu)
        robot_step_paths(
            estimator, sensed_twist, robust, t, ref.task, tm.cfg[i], tm.state[i], tm.meas[i],
            tm.inbox[i], tm.n_in[i], tm.wrench[i], out[i],
        )  # fmt: skip


@njit
def task_step(k, clock, q, sensors, ref):
    """Step 1's shared part at step ``k``, for a team whose robots sense and step in ranges
    (:func:`sensed_robots_step`): the task record at ``t_k``, and the cosine and sine of
    the attitude ``q[2]`` (returned)."""
    return _task_and_attitude(k, clock, q, sensors, ref)


@njit_inline
def sensed_robots_step(k, clock, q, c, s, sensors, team, net, ref, noise, lossu, a, b):
    """Steps 1-2 at step ``k`` for robots ``a .. b-1`` after :func:`task_step` (``(c, s)``
    its result): their measurement records, then :func:`robots_step`."""
    _sense_range(k, q, c, s, sensors, team, noise, a, b)
    robots_step(k, clock, team, net, ref, lossu, a, b, True, True, True)


@njit_inline
def log_step(k, clock, q, team, ref, logs):
    """Step 3 at step ``k``: log the load state ``q``, the task, the wrenches, the
    measurements and the robots' logged state slots (every ``logs.every`` steps and at
    the last step)."""
    if cheap_mod(k, logs.every) == 0 or k == clock.n_steps:
        # a call of its own, not inlined: on the other steps the loop carries only this
        # test (inlined, the sample's copies cost the loop registers at every step; out
        # of line, the partial law's run is about 6 % faster, benchmarks/HISTORY.md)
        _log_sample(clock.t0 + k * clock.dt, q, team.wrench, team.meas, team.state, ref.task, logs)


@njit
def _log_sample(t, q, wrench, meas, state, x, logs):
    """One logged sample at time ``t`` (s): ``logs.t``, ``logs.q``, ``logs.task``, and each
    robot's wrench, measured velocity and logged state slots (``logs.idx``)."""
    n = wrench.shape[0]
    idx = logs.idx
    nf = idx.shape[0]
    j = logs.pos[0]
    logs.t[j] = t
    for a in range(NQ):
        logs.q[j, a] = q[a]
    for a in range(6):
        logs.task[j, a] = x[a]
    for i in range(n):
        logs.wrench[j, i, 0] = wrench[i, 0]
        logs.wrench[j, i, 1] = wrench[i, 1]
        logs.wrench[j, i, 2] = wrench[i, 2]
        logs.vmeas[j, i, 0] = meas[i, L.M_VX]
        logs.vmeas[j, i, 1] = meas[i, L.M_VY]
        for f in range(nf):
            logs.state[j, i, f] = state[i, idx[f]]
    logs.pos[0] = j + 1


@njit_inline
def control_step(
    k, clock, q, team, net, sensors, ref, logs, noise, lossu, estimator, sensed_twist, robust
):  # fmt: skip
    """Steps 1-3 at step ``k`` for load state ``q`` (6,): everything but physics.
    ``noise`` (n, 2): this step's standard normals; ``lossu`` (E2,): its uniform draws
    for the deliveries; ``estimator, sensed_twist, robust``: the robot step's paths
    (``robot.step.robot_step_paths``). Leaves the team's wrench (to hold over the next
    step) in ``team.wrench`` (n, 3)."""
    sense_step(k, clock, q, sensors, team, ref, noise)
    robots_step(
        k, clock, team, net, ref, lossu, 0, team.cfg.shape[0], estimator, sensed_twist, robust
    )  # fmt: skip
    log_step(k, clock, q, team, ref, logs)


@njit_inline
def control_step_all_paths(k, clock, q, team, net, sensors, ref, logs, noise, lossu):
    """:func:`control_step` with every path of the robot step, for a caller in Python
    (``EngineRun.control``): the flags are constants here, as in the robot's own step
    (``robot.step.robot_step``), so both share one compilation of the step."""
    control_step(k, clock, q, team, net, sensors, ref, logs, noise, lossu, True, True, True)
