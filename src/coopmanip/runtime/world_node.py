"""``coopmanip world``: the load (physics + sensors) as its own process.

The world owns what the physical world owns: the load state, the sensors and their noise,
and the radio channel's packet-loss draws (the network model of ``network/rounds.py``,
seeded as in the in-process engine). Per control step ``k`` it

1. senses (``sim.control_step.sense_step``: the same sensor records and noise draws) and
   sends robot i its own record, with the delivery flags of robot i's inbox slots for this
   step;
2. collects every robot's wrench for step ``k`` (lock-step: waits for all, at most
   ``timeout``; real time: until the step's deadline, holding a late robot's last wrench);
3. logs (``sim.control_step.log_step``) and integrates the load over ``[t_k, t_k+1)`` with
   the built-in RK4 (``model.load``) or MuJoCo (``physics.engine = "mujoco"``, through
   ``MujocoRun`` exactly as ``coopmanip run`` does).

Everything runs through :class:`coopmanip.sim.engine.EngineRun` (working arrays, random
draws, logs, ``arrays()``), so the run directory is the one ``coopmanip run`` writes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip._jit import FixedTypesCall
from coopmanip.errors import EXIT_ROBOT_FAULT, CoopmanipError
from coopmanip.model.geometry import new_anchors
from coopmanip.model.load import load_step
from coopmanip.robot import layout as L
from coopmanip.runtime import keys, priority, wire
from coopmanip.runtime.common import (
    MODES,
    Identity,
    RobotFault,
    identity,
    log_index,
    warm_kernels,
)
from coopmanip.runtime.transport import Transport, zenoh_version
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.models import Scenario
from coopmanip.sim.bundles import state_arg
from coopmanip.sim.control_step import log_step, sense_step
from coopmanip.sim.engine import EngineRun, SimSpec, run_in_chunks
from coopmanip.sim.physics import Physics

__all__ = ["RemoteTeamRun", "WorldResult", "run_world"]


class RemoteTeamRun(EngineRun):
    """An :class:`EngineRun` whose robots are remote processes.

    :meth:`control` keeps the engine's contract (sense, communicate, run the robots, log at
    step ``k`` for load state ``q``; return the wrenches), so every physics backend drives
    it unchanged. ``mode``: ``"lockstep"`` or ``"realtime"``; ``rate`` (Hz): real-time
    tick rate; ``timeout`` (s): a robot silent for that long (from the first tick on) is a
    fault; ``budget``: fraction of the real-time period robots have to answer.
    """

    def __init__(
        self,
        spec: SimSpec,
        transport: Transport,
        ident: Identity,
        *,
        session: str = "default",
        mode: str = "lockstep",
        rate: float = 100.0,
        timeout: float = 1.0,
        budget: float = 0.8,
    ) -> None:
        super().__init__(spec)
        if mode not in MODES:
            raise CoopmanipError(f"--mode {mode!r}: use one of {', '.join(MODES)}")
        if not rate > 0:
            raise CoopmanipError(f"--rate {rate}: must be > 0 Hz")
        if not timeout > 0:
            raise CoopmanipError(f"--timeout {timeout}: must be > 0 s")
        if not 0 < budget < 1:
            raise CoopmanipError(f"--budget {budget}: must be in (0, 1)")
        n = spec.n
        self.tr = transport
        self.ident = ident
        self.mode = mode
        self.rate = float(rate)
        self.period_s = 1.0 / self.rate
        self.timeout = float(timeout)
        self.budget = float(budget)
        self.session = keys.valid_session(session)
        self.log_idx_np = log_index(spec)
        self.k_sensor = [keys.sensor(session, i) for i in range(n)]
        self.k_wrench = {keys.wrench(session, i): i for i in range(n)}
        self.k_control = keys.control(session)
        # one subscription for every robot's wrench key: one channel to wait on
        transport.subscribe(f"{keys.prefix(session)}/robot/*/wrench")
        self.pub_sensor = [transport.publisher(key) for key in self.k_sensor]
        transport.publisher(self.k_control)
        deg = np.diff(self.indptr)
        self.slots = [(int(self.indptr[i]), int(deg[i])) for i in range(n)]
        # robot i's sensor packet, built once: meas, then its inbox slots' delivery flags
        lay, scn = ident.layout_int, ident.scenario_int
        self.pk_sensor = [
            wire.PacketBuffer(wire.K_SENSOR, lay, scn, i, L.NMEAS + int(deg[i])) for i in range(n)
        ]
        self.out = [pk.values for pk in self.pk_sensor]
        for o in self.out:
            o[L.NMEAS :] = 1.0
        total = spec.n_steps + 1
        self.resp = np.full((total, n), np.nan, dtype=np.float32)  # s, on-time answers
        self.age = np.full((total, n), np.nan, dtype=np.float32)  # rounds
        self.on_time = np.zeros(n, dtype=np.int64)
        self.missed = np.zeros(n, dtype=np.int64)
        self.late = np.zeros(n, dtype=np.int64)
        self.last_tick = np.full(n, -1, dtype=np.int64)
        self.last_seen = np.zeros(n)
        self.overruns = 0
        self.ticks = 0
        self.t_start: float | None = None
        self.k_first = 0
        self.refusals: list[str] = []
        # the engine's sensing and logging parts, called once per tick with the run's bundles
        self._sense = FixedTypesCall(sense_step)
        self._log = FixedTypesCall(log_step)
        self.wall = 0.0

    # -- handshake -----------------------------------------------------------------------

    def _reply(self, i: int, kind: int, flags: int = 0, tick: int = -1, payload=None) -> None:
        self.tr.put(
            self.k_sensor[i],
            wire.encode(
                kind, self.ident.layout_int, self.ident.scenario_int, i, tick, payload, flags
            ),
        )

    def connect(self, timeout: float = 60.0, log: Callable[[str], None] | None = None) -> None:
        """Wait until every robot said hello with matching hashes and is ready (heard all
        its neighbours). Refuses a robot whose hashes differ, naming both."""
        n = self.spec.n
        end = time.monotonic() + timeout
        acked: set[int] = set()
        ready: set[int] = set()
        while len(ready) < n:
            item = self.tr.get(end)
            if item is None:
                missing = sorted(set(range(n)) - ready)
                extra = f"; refused: {self.refusals[-1]}" if self.refusals else ""
                raise CoopmanipError(
                    f"world: robots {missing} not connected and ready within {timeout:g} s" + extra
                )
            key, data = item
            i = self.k_wrench.get(key)
            try:
                p = wire.decode(data)
            except wire.WireError as exc:
                if log:
                    log(f"world: ignored a packet on {key}: {exc}")
                continue
            if i is None or p.robot != i:
                continue
            if p.kind == wire.K_HELLO:
                if p.layout == self.ident.layout_int and p.scenario == self.ident.scenario_int:
                    self._reply(i, wire.K_ACK, flags=1)
                    if i not in acked and log:
                        log(f"world: robot {i} connected")
                    acked.add(i)
                else:
                    msg = (
                        f"refused robot {i}: robot has layout hash {wire.int_to_hash(p.layout)}, "
                        f"scenario hash {wire.int_to_hash(p.scenario)}; world has layout hash "
                        f"{self.ident.layout}, scenario hash {self.ident.scenario}"
                    )
                    if not self.refusals or self.refusals[-1] != msg:
                        self.refusals.append(msg)
                        if log:
                            log(f"world: {msg}")
                    self._reply(i, wire.K_ACK, flags=0)
            elif p.kind == wire.K_READY and i in acked:
                ready.add(i)
        self.last_seen[:] = time.monotonic()

    def stop(self, code: int) -> None:
        """Tell every robot the run is over (``code``: the world's exit status), on the
        control key and on each robot's sensor key (where a robot waits between ticks)."""
        data = wire.encode(
            wire.K_STOP, self.ident.layout_int, self.ident.scenario_int, -1, self.k,
            np.array([float(code)]),
        )  # fmt: skip
        for key in (self.k_control, *self.k_sensor):
            self.tr.put(key, data)

    # -- one control step ----------------------------------------------------------------

    def control(self, k: int, q: np.ndarray) -> np.ndarray:
        """Sense, exchange with the robots, log at step ``k``; returns the wrenches."""
        s = self.spec
        n = s.n
        now = time.monotonic()
        if self.t_start is None:
            self.t_start = now
            self.k_first = k
            # a robot's silence is counted from the first tick, not from the handshake:
            # the world's own start (draws, callbacks, a loaded machine) is not the robot's
            self.last_seen[:] = now
        if self.mode == "realtime":
            t_tick = self.t_start + (k - self.k_first) * self.period_s
            if now < t_tick:
                time.sleep(t_tick - now)
            elif now > t_tick + self.period_s:
                self.overruns += 1
            deadline = max(t_tick, now) + self.budget * self.period_s
        else:
            deadline = 0.0
        self._draws(k)
        j = k - self.noise_k0
        q = state_arg(q)
        self._sense(int(k), self.clock, q, self.sensors, self.team, self.ref, self.noise_buf[j])
        is_round = k % s.round_period == 0
        if is_round and s.loss > 0.0:
            delivered = (self.loss_buf[j % self.loss_buf.shape[0]] >= s.loss).astype(np.float64)
        else:
            delivered = None
        t_sent = time.monotonic()
        meas, out, pks, pubs = self.meas, self.out, self.pk_sensor, self.pub_sensor
        for i in range(n):
            o = out[i]
            o[: L.NMEAS] = meas[i]
            if delivered is not None:
                a, d = self.slots[i]
                o[L.NMEAS :] = delivered[a : a + d]  # else: all 1.0 since __init__
            pubs[i].put(pks[i].at(k))
        self._collect(k, t_sent, deadline)
        self._log(int(k), self.clock, q, self.team, self.ref, self.logs)
        self.ticks += 1
        self.k = k + 1
        self.wall = time.monotonic() - self.t_start
        return self.wrench

    def _collect(self, k: int, t_sent: float, deadline: float) -> None:
        n = self.spec.n
        got = np.zeros(n, dtype=bool)
        remaining = n
        lockstep = self.mode == "lockstep"
        if lockstep:
            deadline = t_sent + self.timeout
        idx = self.log_idx_np
        while remaining:
            item = self.tr.get(deadline)
            if item is None:
                break
            key, data = item
            i = self.k_wrench.get(key)
            if i is None:
                continue
            kind, robot, _, tick = wire.peek(data)
            if kind != wire.K_WRENCH or robot != i:
                continue
            now = time.monotonic()
            self.last_seen[i] = now
            if tick <= self.last_tick[i]:
                continue
            pl = wire.payload(data)
            if tick != k:  # an answer to an earlier step: late, but newer than held
                self.late[i] += 1
            else:
                got[i] = True
                remaining -= 1
                self.resp[k, i] = now - t_sent
                self.age[k, i] = pl[3] if pl[3] >= 0 else np.nan
            self.last_tick[i] = tick
            self.wrench[i, :] = pl[0:3]
            self.state[i, idx] = pl[4:]
        self.on_time += got
        self.missed += ~got
        if remaining:
            now = time.monotonic()
            if lockstep:
                bad = [int(i) for i in np.flatnonzero(~got)]
            else:
                bad = [int(i) for i in np.flatnonzero(now - self.last_seen > self.timeout)]
            if bad:
                names = ", ".join(f"robot {i}" for i in bad)
                raise RobotFault(
                    bad,
                    f"{names} did not answer step {k} within {self.timeout:g} s "
                    "(dead, hung or disconnected)",
                )

    # -- report --------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        """Per-robot counts and distributions of the run (for ``metrics.json``)."""
        K = self.ticks
        robots = []
        for i in range(self.spec.n):
            r = self.resp[self.k_first : self.k_first + K, i]
            r = r[np.isfinite(r)].astype(np.float64)
            a = self.age[self.k_first : self.k_first + K, i]
            a = a[np.isfinite(a)].astype(np.float64)
            robots.append(
                {
                    "id": i,
                    "on_time": int(self.on_time[i]),
                    "missed": int(self.missed[i]),
                    "late": int(self.late[i]),
                    "response_ms_median": float(np.median(r) * 1e3) if r.size else None,
                    "response_ms_p99": float(np.quantile(r, 0.99) * 1e3) if r.size else None,
                    "response_ms_max": float(r.max() * 1e3) if r.size else None,
                    "msg_age_rounds_median": float(np.median(a)) if a.size else None,
                    "msg_age_rounds_max": float(a.max()) if a.size else None,
                }
            )
        missed = int(self.missed.sum())
        return {
            "mode": self.mode,
            "rate_hz": self.rate if self.mode == "realtime" else None,
            "transport": f"zenoh {zenoh_version()}",
            "ticks": int(K),
            "wall_seconds": float(self.wall),
            "ticks_per_second": float(K / self.wall) if self.wall > 0 else None,
            "missed_total": missed,
            "missed_fraction": missed / max(K * self.spec.n, 1),
            "world_overruns": int(self.overruns),
            "robots": robots,
        }


class _BuiltinPhysics:
    """The built-in RK4 load driven step by step through ``run.control`` (the same
    sequence as the engine's compiled loop: control at ``t_k``, then integrate); a
    :class:`coopmanip.sim.physics.Physics`."""

    def __init__(self, run: RemoteTeamRun) -> None:
        self.run = run
        self.k = 0
        self.anchors = new_anchors(1)  # integrate_zoh's, kept from step to step

    def advance(self, k1: int) -> None:
        run, s = self.run, self.run.spec
        q, cb = run.q, run.contacts_body
        m, J, dt, sub = float(s.load.mass), float(s.load.inertia), float(s.dt), int(s.substeps)
        for k in range(self.k, k1):
            w = run.control(k, q)
            self.k = k + 1
            if k < s.n_steps:
                load_step(q, cb, w, m, J, dt, sub, self.anchors)

    def check_divergence(self) -> bool:
        """See :meth:`coopmanip.sim.engine.EngineRun.check_divergence`."""
        return self.run.check_divergence()

    def arrays(self) -> dict[str, np.ndarray]:
        return self.run.arrays()


@dataclass
class WorldResult:
    """Outcome of a world run: ``status`` is the exit code (0 done, 5 robot fault,
    130 interrupted), ``message`` a one-line account, ``run`` the results."""

    status: int
    message: str
    run: Any = None
    stats: dict[str, Any] = field(default_factory=dict)


def run_world(
    scenario: Scenario,
    transport: Transport,
    out_dir: str | Path | None,
    *,
    session: str = "default",
    mode: str = "lockstep",
    rate: float = 100.0,
    timeout: float = 1.0,
    budget: float = 0.8,
    connect_timeout: float = 60.0,
    progress: Callable[[int, int], None] | None = None,
    plots: bool = True,
    overwrite: bool = False,
    log: Callable[[str], None] | None = None,
    on_ready: Callable[[], None] | None = None,
    rt_priority: int | None = None,
) -> WorldResult:
    """Connect the robots, run the scenario, write the run directory, stop the robots.

    ``out_dir`` is checked before any robot connects (a non-empty directory is refused
    unless ``overwrite``) and written through a staging sibling, as by ``coopmanip run``.
    A robot fault or an interrupt ends the run early: the partial results are written
    (``metrics["completed"] = False``; figures only for completed runs) and the status
    says why. ``on_ready()`` is called once every robot is connected, before the first
    step. ``rt_priority``: the steps (not the saving) run under ``SCHED_FIFO`` at it,
    ``stats["scheduling"]`` names the policy they ran under (``runtime.priority``).
    """
    from coopmanip.runner import finish_run  # noqa: F401  (imported now: a fault must write fast)

    if out_dir is not None:
        from coopmanip.io.rundir import check_output_dir

        check_output_dir(out_dir, overwrite=overwrite)  # before anyone waits on us
    priority.check_realtime(rt_priority)
    spec = build_spec(scenario)
    ident = identity(scenario, spec)
    warm_kernels(spec)
    remote = RemoteTeamRun(
        spec, transport, ident, session=session, mode=mode, rate=rate, timeout=timeout,
        budget=budget,
    )  # fmt: skip
    driver, first, bounds = _physics(scenario, spec, remote)
    status, message = 0, ""
    try:
        remote.connect(connect_timeout, log=log)
    except KeyboardInterrupt:
        remote.stop(130)
        return WorldResult(130, "world: interrupted before the run started")
    except CoopmanipError:
        remote.stop(2)
        raise
    if on_ready is not None:
        on_ready()
    if progress is not None:
        progress(0, spec.n_steps + 1)
    if log:
        log(f"world: {spec.n} robots ready; running {spec.n_steps + 1} steps ({mode})")
    with priority.realtime(rt_priority) as scheduling:
        try:
            completed = run_in_chunks(
                driver, spec.n_steps + 1, driver.advance, progress, 0.1, first=first, bounds=bounds
            )
            if not completed:
                status, message = 130, "world: interrupted"
        except RobotFault as exc:
            completed = False
            status, message = EXIT_ROBOT_FAULT, f"world: {exc}"
    remote.stop(status)
    remote.close_draws()
    stats = remote.stats() | {"scheduling": scheduling} | ({"fault": message} if message else {})
    arrays = driver.arrays()
    run = None
    if len(arrays["t"]) > 0:
        run = _save(scenario, arrays, completed, stats, out_dir, plots, overwrite)
    else:  # stopped at the first tick: nothing to save, the stop's cause is the news
        message = f"{message or 'world: stopped'}; no sample was logged, no run directory written"
        status = status or EXIT_ROBOT_FAULT
    time.sleep(0.05)  # let the stop packet leave before the session closes
    return WorldResult(status, message, run, stats)


def _physics(
    scenario: Scenario, spec, remote: RemoteTeamRun
) -> tuple[Physics, int, tuple[int, int]]:
    """(driver, first chunk, chunk bounds) of the physics the world integrates: MuJoCo
    or the built-in load model, the remote team controlling either."""
    if scenario.physics.engine == "mujoco":
        from coopmanip.runner import mujoco_options
        from coopmanip.sim.mujoco_backend import MujocoRun

        driver = MujocoRun(spec, mujoco_options(scenario))
        driver.run = remote  # MuJoCo integrates, the remote team controls
        return driver, 500, (50, 1_000_000)
    return _BuiltinPhysics(remote), 200, (50, 1_000_000)


def _save(
    scenario: Scenario,
    arrays: dict[str, Any],
    completed: bool,
    stats: dict[str, Any],
    out_dir: str | Path | None,
    plots: bool,
    overwrite: bool,
) -> Any:
    """The run's results (metrics with the runtime ``stats``); written to ``out_dir``
    through a staging sibling and swapped in whole, as for ``coopmanip run``."""
    from coopmanip.runner import finish_run, write_errors_named

    if out_dir is None:
        return finish_run(scenario, arrays, completed, None, extra_metrics={"runtime": stats})
    from coopmanip.io.rundir import staged_run_dir

    with staged_run_dir(out_dir, overwrite) as tmp, write_errors_named(out_dir):
        run = finish_run(
            scenario, arrays, completed, tmp, plots=plots and completed,
            extra_metrics={"runtime": stats},
        )  # fmt: skip
    run.directory = Path(out_dir).absolute()
    return run
