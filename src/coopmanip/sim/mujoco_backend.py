"""MuJoCo physics backend: coopmanip's robots on an independent rigid-body engine.

Select it with ``physics.engine = "mujoco"`` in a scenario (``coopmanip run`` and
:func:`coopmanip.runner.run_scenario` dispatch here); the results schema, the metrics and
the plots are unchanged. ``import mujoco`` happens only in this module and in
:mod:`coopmanip.sim.mjcf`, lazily.

The model
---------
The load is the MJCF body of :func:`coopmanip.sim.mjcf.load_mjcf` (``coopmanip
export-mjcf`` writes the same file): a body on a floor plane with joints slide-x, slide-y,
hinge-z (in that order: the slide axes stay world-fixed), the scenario's mass, inertia
``J/2 J/2 J`` and CoM at the body origin, so that ``qpos = [p_Cx, p_Cy, theta]`` and
``qvel = [v_Cx, v_Cy, omega]``.

The loop
--------
Robot code is written once: at every control step ``k`` the backend reads
``q = [qpos, qvel]`` (the state at ``t_k``) and calls
:meth:`coopmanip.sim.engine.EngineRun.control` ``(k, q)`` -- the same sensors, network,
per-robot step and logs as the built-in engine, compiled, once for the whole team. The
returned wrench ``(n, 3)`` (world frame, held over ``[t_k, t_k+1)``) reaches MuJoCo in one
of two ways (``physics.mujoco.apply``):

- ``"xfrc"`` (default): one ``xfrc_applied`` force and torque about the CoM for the whole
  team, ``F = sum f_i`` and ``tau_C = a cos(theta) - b sin(theta) + T`` with ``(a, b, T)``
  from :func:`coopmanip.model.load.wrench_moments`. A world-fixed force at a body-fixed
  point has a torque about the CoM that changes as the load turns, while MuJoCo holds
  ``xfrc_applied`` constant over an ``mj_step``; so the control step is split into
  ``physics.substeps`` ``mj_step`` calls (model timestep ``dt / substeps``) and the torque
  is re-evaluated before each, at the predicted mid-substep attitude
  ``theta + omega h / 2`` (a midpoint quadrature of the torque impulse, error O(h^2); the
  plain ``theta`` at the substep start is first order -- both are measured below). Cost per
  step: one ``wrench_moments`` call, a few scalar writes, ``substeps`` ``mj_step`` calls.
- ``"actuators"``: three MuJoCo actuators per robot (``robot{i}_fx``, ``robot{i}_fy``:
  site transmission at the contact site with ``refsite="world"``, i.e. a world-frame force
  at the contact point; ``robot{i}_tau``: hinge torque), ``data.ctrl = wrench.ravel()``.
  MuJoCo then computes every moment arm itself at every RK4 stage -- an independent check
  of coopmanip's torque reduction -- at 2-3x the cost of an ``mj_step`` here (n = 10).

Unmodelled effects (physics side only: the robots are never told)
------------------------------------------------------------------
- floor friction, ``[physics.mujoco.friction]``: ``viscous`` (N s/m) and ``viscous_rot``
  (N m s) as joint ``damping``, ``coulomb`` (N, per world axis) and ``coulomb_rot`` (N m)
  as joint ``frictionloss`` (MuJoCo's soft-constraint dry friction; per axis, so a
  diagonal slide meets up to sqrt(2) x ``coulomb``);
- ``actuator_lag`` (s, one value or one per robot): each robot's applied wrench follows its
  command through a first-order lag ``T w' = w_cmd - w``, starting from zero. ``"xfrc"``
  integrates it exactly over each substep (and applies the substep's mean wrench);
  ``"actuators"`` uses MuJoCo's own filter actuators (``dyntype="filter"`` with RK4, which
  then integrates the activation in its stages; ``"filterexact"`` is updated outside them,
  first order, measured). The two agree to 1e-10 (``test_mujoco.py``);
- ``payload_change`` ``{time, mass, inertia}``: at the first control step at or after
  ``time`` the body's mass and/or inertia step to the new values (velocities are
  continuous: the added payload moves with the load). The run's ``mass``/``inertia`` stay
  the initial values; the extras ``mass_true``/``inertia_true`` (K,) log the truth.

Measured agreement with the built-in engine
-------------------------------------------
paper-n4, partial controller, 20 s at 1 kHz, no friction, mujoco 4.0.1: max over the run
of ``|v_C|``/``|omega|`` differences (and of ``|p_C|``/``|theta|``) for 1, 2, 4 substeps::

    integrator    apply      torque rule  velocity error            position error
    RK4           xfrc       midpoint     1.0e-10 2.6e-11 6.5e-12   8.5e-10 2.1e-10 5.3e-11
    RK4           xfrc       start        8.2e-08 4.1e-08 2.0e-08   4.5e-07 2.3e-07 1.1e-07
    RK4           actuators  (MuJoCo)     5.6e-17 6.7e-16 1.6e-15   4.4e-16 2.7e-14 1.5e-14
    Euler         xfrc       midpoint     1.0e-10 1.3e-11 2.3e-11   1.5e-04 7.5e-05 3.8e-05
    implicitfast  xfrc       midpoint     1.0e-10 1.3e-11 2.3e-11   1.5e-04 7.5e-05 3.8e-05

So the default (RK4, xfrc, 1 substep) agrees to 1e-10, far inside the 1e-6 acceptance
bound, and the error falls at the rule's order in h = dt / substeps (x4 per halving for
the midpoint rule, x2 for the start rule: ``tests/sim/test_mujoco.py::test_convergence_in_dt``).
With actuators MuJoCo's RK4 integrates the very ODE the built-in engine integrates (RK4 is
exact for the constant translational force), hence round-off agreement. The Euler-type
integrators keep velocities exact but move positions at first order (semi-implicit Euler:
``x += v_new h``), 1.5e-4 m over 20 s at 1 kHz.

Unmodelled effects measured on paper-n4 (partial law, ``t`` in [10, 20] s, max ``|e|``):
viscous c = 20 N s/m and c_rot = 30 N m s give (0.0143 m/s, 0.0071 m/s, 0.0041 rad/s),
the peak of ``e' = -(k_v + c/m) e + (c/m) x^d`` to 0.2 % (5e-6 without friction); Coulomb
5 N per axis gives 0.0125 m/s = F_c / (m k_v).

Per-step cost
-------------
``benchmarks/bench_mujoco.py`` (paper-n10, 200 s at 1 kHz) reports the wall time beside
the built-in engine and the split between ``mj_step``, ``EngineRun.control`` and this
loop's own glue.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from coopmanip._jit import njit
from coopmanip.model.load import wrench_moments
from coopmanip.sim.engine import EngineRun, Progress, SimSpec, run_in_chunks
from coopmanip.sim.mjcf import BODY, MujocoOptions, load_mjcf, require_mujoco
from coopmanip.sim.physics import Team

__all__ = ["MujocoRun", "simulate_mujoco"]


@njit
def _lagged_moments(contacts_body, w_cmd, w_act, c_new, c_avg):
    """Advance every robot's first-order actuator over one substep, command held.

    ``w_act`` (n, 3) is the applied wrench at the substep start (updated in place to its
    value at the end: ``u + (w - u) e^(-h/T)``); the substep's mean wrench
    ``u + (w - u) (T/h)(1 - e^(-h/T))`` is reduced like
    :func:`coopmanip.model.load.wrench_moments`. ``c_new``/``c_avg`` (n,) hold the two
    coefficients per robot (0 for no lag). Returns ``(Fx, Fy, a, b, T)``.
    """
    fx = 0.0
    fy = 0.0
    a = 0.0
    b = 0.0
    tt = 0.0
    for i in range(contacts_body.shape[0]):
        cn = c_new[i]
        ca = c_avg[i]
        m0 = w_cmd[i, 0] + (w_act[i, 0] - w_cmd[i, 0]) * ca
        m1 = w_cmd[i, 1] + (w_act[i, 1] - w_cmd[i, 1]) * ca
        m2 = w_cmd[i, 2] + (w_act[i, 2] - w_cmd[i, 2]) * ca
        for j in range(3):
            w_act[i, j] = w_cmd[i, j] + (w_act[i, j] - w_cmd[i, j]) * cn
        rx = contacts_body[i, 0]
        ry = contacts_body[i, 1]
        fx += m0
        fy += m1
        a += rx * m1 - ry * m0
        b += rx * m0 + ry * m1
        tt += m2
    return fx, fy, a, b, tt


class MujocoRun:
    """One MuJoCo-backed run: the MuJoCo model and data plus the :class:`EngineRun`.

    A :class:`coopmanip.sim.physics.Physics`. Attributes: ``xml`` (the MJCF text),
    ``model``/``data`` (``mujoco.MjModel``/``MjData``), ``run`` (the team: an
    :class:`EngineRun` holding robots, network and logs, or the networked world's
    ``RemoteTeamRun``), ``k`` (next step).
    """

    def __init__(self, spec: SimSpec, options: MujocoOptions | None = None) -> None:
        mujoco = require_mujoco()
        self.mujoco = mujoco
        self.spec = spec
        self.options = opt = options or MujocoOptions()
        if opt.apply not in ("xfrc", "actuators"):
            raise ValueError(f"apply must be 'xfrc' or 'actuators', got {opt.apply!r}")
        if opt.torque_rule not in ("midpoint", "start"):
            raise ValueError(f"torque_rule must be 'midpoint' or 'start', got {opt.torque_rule!r}")
        n = spec.n
        self.substeps = int(spec.substeps)
        self.xml = load_mjcf(spec.load, spec.q0, spec.dt, opt, substeps=self.substeps)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        # The load never touches anything (it rides on its planar joints): skip collision
        # detection at run time. Physically a no-op; the exported file keeps contacts on.
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        self.bid = int(self.model.body(BODY).id)
        #: the robots (a :class:`coopmanip.sim.physics.Team`): in process, or a networked team
        self.run: Team = EngineRun(spec)
        self.q = np.zeros(6)
        self.k = 0
        h = float(spec.dt) / self.substeps
        self.h = h
        lag = opt.lag(n)
        if lag.shape != (n,) or np.any(lag < 0):
            raise ValueError(f"actuator_lag must be >= 0, one value or {n}, got {lag}")
        self.lagged = bool(np.any(lag > 0)) and opt.apply == "xfrc"
        safe = np.where(lag > 0, lag, 1.0)
        self.c_new = np.where(lag > 0, np.exp(-h / safe), 0.0)
        self.c_avg = np.where(lag > 0, safe / h * -np.expm1(-h / safe), 0.0)
        self.w_act = np.zeros((n, 3))
        self.k_payload = -1
        if opt.payload_time is not None:  # opt.has_payload_change
            steps = (float(opt.payload_time) - float(spec.t0)) / float(spec.dt)
            self.k_payload = max(0, math.ceil(steps - 1e-9))

    # -- physics-side events ----------------------------------------------------------

    def _change_payload(self) -> None:
        opt, m = self.options, self.model
        if opt.payload_mass is not None:
            m.body_mass[self.bid] = float(opt.payload_mass)
        if opt.payload_inertia is not None:
            J = float(opt.payload_inertia)
            m.body_inertia[self.bid] = [J / 2, J / 2, J]
        # derived constants (e.g. the constraint solver's dof_invweight0), on scratch data
        self.mujoco.mj_setConst(m, self.mujoco.MjData(m))

    # -- the loop ------------------------------------------------------------------------

    def advance(self, k1: int, timings: dict[str, float] | None = None) -> None:
        """Run control steps ``self.k .. k1 - 1`` (the last, ``n_steps``, only logs).

        With ``timings`` (a dict), accumulate seconds into it: ``control`` (in
        ``EngineRun.control``: sensors, network, robots, logs), ``mj_step`` (in MuJoCo) and
        ``total`` (the whole loop; the rest is this loop's own glue: state reads, the wrench
        reduction, ``xfrc_applied``/``ctrl`` writes). Timing adds ~0.2 us per call.
        """
        mj_step = self.mujoco.mj_step
        m, d = self.model, self.data
        qpos, qvel = d.qpos, d.qvel
        xf = d.xfrc_applied[self.bid]
        ctrl = d.ctrl
        q = self.q
        control = self.run.control
        cb = self.run.contacts_body
        n_steps = self.spec.n_steps
        sub = self.substeps
        hh = 0.5 * self.h if self.options.torque_rule == "midpoint" else 0.0
        actuators = self.options.apply == "actuators"
        lagged = self.lagged
        w_act, c_new, c_avg = self.w_act, self.c_new, self.c_avg
        cos, sin = math.cos, math.sin
        timed = timings is not None
        pc = time.perf_counter
        t_ctrl = t_mj = 0.0
        t_start = pc()
        for k in range(self.k, k1):
            q[0:3] = qpos
            q[3:6] = qvel
            if timed:
                t0 = pc()
                w = control(k, q)
                t_ctrl += pc() - t0
            else:
                w = control(k, q)
            self.k = k + 1
            if k >= n_steps:
                continue
            if k == self.k_payload:
                self._change_payload()
            if actuators:
                ctrl[:] = w.ravel()
                if timed:
                    t0 = pc()
                    mj_step(m, d, sub)
                    t_mj += pc() - t0
                else:
                    mj_step(m, d, sub)
                continue
            if not lagged:
                fx, fy, a, b, tt = wrench_moments(cb, w)
                xf[0] = fx
                xf[1] = fy
            for _ in range(sub):
                if lagged:
                    fx, fy, a, b, tt = _lagged_moments(cb, w, w_act, c_new, c_avg)
                    xf[0] = fx
                    xf[1] = fy
                th = qpos[2] + hh * qvel[2]
                xf[5] = a * cos(th) - b * sin(th) + tt
                if timed:
                    t0 = pc()
                    mj_step(m, d)
                    t_mj += pc() - t0
                else:
                    mj_step(m, d)
        if timings is not None:
            timings["control"] = timings.get("control", 0.0) + t_ctrl
            timings["mj_step"] = timings.get("mj_step", 0.0) + t_mj
            timings["total"] = timings.get("total", 0.0) + pc() - t_start

    def check_divergence(self) -> bool:
        """See :meth:`coopmanip.sim.engine.EngineRun.check_divergence`."""
        return self.run.check_divergence()

    def arrays(self) -> dict[str, np.ndarray]:
        """The trajectory so far in the results schema (plus payload extras)."""
        out = self.run.arrays()
        opt, s = self.options, self.spec
        if opt.has_payload_change:
            t_change = float(s.t0) + self.k_payload * float(s.dt)
            after = out["t"] >= t_change - 0.5 * float(s.dt)
            m2 = s.load.mass if opt.payload_mass is None else opt.payload_mass
            J2 = s.load.inertia if opt.payload_inertia is None else opt.payload_inertia
            out["mass_true"] = np.where(after, float(m2), float(s.load.mass))
            out["inertia_true"] = np.where(after, float(J2), float(s.load.inertia))
        return out


def simulate_mujoco(
    spec: SimSpec,
    mj_options: MujocoOptions | None = None,
    progress: Progress | None = None,
    *,
    chunk_seconds: float = 0.1,
    timings: dict[str, float] | None = None,
) -> tuple[dict[str, Any], bool]:
    """Run ``spec`` on MuJoCo and return ``(arrays, completed)`` like
    :func:`coopmanip.sim.engine.simulate`.

    ``arrays`` follows the results schema; ``completed`` is False after a
    ``KeyboardInterrupt`` (``arrays`` then holds every sample logged before it).
    ``progress(done, total)`` is called after every chunk (chunks adapt to take about
    ``chunk_seconds``). ``timings``: see :meth:`MujocoRun.advance`.
    """
    mr = MujocoRun(spec, mj_options)
    try:
        completed = run_in_chunks(
            mr, spec.n_steps + 1, lambda k1: mr.advance(k1, timings), progress, chunk_seconds,
            first=500, bounds=(50, 1_000_000),
        )  # fmt: skip
    finally:
        mr.run.close_draws()
    return mr.arrays(), completed
