"""The in-process simulation engine: a compiled, fixed-step loop over Fig. 2.

Per control step ``k`` (time ``t_k = t0 + k dt``): the control step of
``sim.control_step`` (every robot's measurement and the task, each robot's messages and
``robot_step``, the logs), then the load: eq. (1) integrated over ``[t_k, t_k+1)`` with the
wrenches held (``model.load``). Large teams can run their robots' steps on several threads
(``sim.team_threads``).

The loop runs in chunks so that a progress bar can advance and an interrupt (Ctrl-C)
returns everything computed so far. Deterministic for a seed: sensor noise and packet loss
use two independent numpy ``Generator`` streams spawned from it, drawn in blocks of
steps outside the compiled loop (so the per-step entry point for other physics backends
passes only arrays), the next block on a thread where a CPU is spare (``sim.draws``).

The loop (``sim.loops``) is compiled for the robot step's paths the team's records ask for.

The compiled parts take the run's working arrays grouped into typed bundles
(``sim.bundles``: the clock, the team's records, the network, the sensors, the task and
the logs), built once per run by :class:`EngineRun`.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable

import numpy as np

from coopmanip._jit import FixedTypesCall, compiling_the_loop, njit
from coopmanip.model.geometry import centroid_offsets, new_anchors, world_points
from coopmanip.robot.step import left_out, paths_needed
from coopmanip.signals import deferred
from coopmanip.sim.bundles import bundles, log_slots, state_arg
from coopmanip.sim.control_step import control_step_all_paths, sensed_robots_step, task_step
from coopmanip.sim.divergence import bad_quantities, divergence_before, first_bad_row
from coopmanip.sim.draws import Prefetch, thread_wanted
from coopmanip.sim.loops import finish_step, loads_from_cache, loop_for
from coopmanip.sim.physics import Physics
from coopmanip.sim.spec import DIVERGED, Divergence, Progress, RunArrays, SimSpec
from coopmanip.sim.team_threads import Crew, ranges, team_threads

__all__ = [
    "DIVERGED",
    "Divergence",
    "EngineRun",
    "RunArrays",
    "SimSpec",
    "simulate",
    "run_in_chunks",
    "Progress",
]


@njit
def _fill_normal(rng: np.random.Generator, out: np.ndarray) -> None:
    """Standard normals into ``out`` (the same stream as ``rng.standard_normal``)."""
    for i in range(out.shape[0]):
        out[i] = rng.standard_normal()


@njit
def _fill_uniform(rng: np.random.Generator, out: np.ndarray) -> None:
    """Uniforms in [0, 1) into ``out`` (the same stream as ``rng.random``)."""
    for i in range(out.shape[0]):
        out[i] = rng.random()


class EngineRun:
    """Working arrays of one run: robots, network, sensors and logs.

    The built-in physics advances it with :meth:`advance` (compiled, many steps per call);
    other physics backends call :meth:`control` once per step and integrate the load
    themselves, so the robots, the network and the logs are the same code everywhere.

    Its arrays are held as bundles (``clock``, ``team``, ``net``, ``sensors``, ``ref``,
    ``logs``; see :mod:`coopmanip.sim.bundles`) and, for callers in Python, under their
    own names (``state``, ``wrench``, ``log_q``, ...): the same arrays, changed in place.
    """

    def __init__(self, spec: SimSpec) -> None:
        n = spec.n
        g = spec.graph
        if g.n != n:
            raise ValueError(f"graph has {g.n} nodes but the load has {n} contact points")
        self.spec = spec
        self.q = np.array(spec.q0, dtype=np.float64).copy()
        self.clock, self.team, self.net, self.sensors, self.ref, self.logs = bundles(spec)
        self.field_slices: dict[str, slice] = log_slots(spec.log_fields)[1]
        # the bundles' arrays under their own names (the same arrays: changed in place)
        self.contacts_body = self.sensors.contacts_body
        tm = self.team
        self.cfg, self.state, self.meas, self.inbox = tm.cfg, tm.state, tm.meas, tm.inbox
        self.n_in, self.wrench, self.scratch, self.hist = tm.n_in, tm.wrench, tm.scratch, tm.hist
        self.indptr, self.indices = self.net.indptr, self.net.indices
        self.ref_terms, self.ref_tt, self.ref_tx, self.task, self.ref_anchors = self.ref
        self.load_anchors = new_anchors(1)  # the built-in physics' (integrate_zoh)
        lg = self.logs
        self.log_pos, self.log_t, self.log_q, self.log_wrench = lg.pos, lg.t, lg.q, lg.wrench
        self.log_task, self.log_vmeas, self.log_idx, self.log_state = (
            lg.task, lg.vmeas, lg.idx, lg.state,
        )  # fmt: skip
        ss = np.random.SeedSequence(int(spec.seed))
        s_sense, s_net = ss.spawn(2)
        self.rng_sense = np.random.default_rng(s_sense)
        self.rng_net = np.random.default_rng(s_net)
        self.noise_block = -1  # index of the block of random draws in the buffers
        self.noise_k0 = -1
        self.noise_buf = np.zeros((0, n, 2))
        self.loss_buf = np.ones((1, max(len(self.indices), 1)))
        self._step = FixedTypesCall(control_step_all_paths)
        self._task_step = FixedTypesCall(task_step)
        self._finish_step = FixedTypesCall(finish_step)
        # (a Generator argument's type is found in Python at every call: 70 us a block)
        self._fill_normal = FixedTypesCall(_fill_normal)
        self._fill_uniform = FixedTypesCall(_fill_uniform)
        # the next block drawn on a thread while the loop runs this one (sim.draws)
        random = spec.sigma > 0.0 or spec.loss > 0.0
        self._prefetch = Prefetch(self._fill) if random and thread_wanted() else None
        #: threads the robots' steps run on in :meth:`advance` (``sim.team_threads``)
        estimator = paths_needed(self.cfg)[0]
        self.team_threads = team_threads(n, estimator, self._prefetch is not None)
        self.k = 0  # next step to run
        self.divergence: Divergence | None = None
        self._checked = 0  # logged samples already checked for finiteness

    def check_divergence(self) -> bool:
        """Check the load state, wrenches and task logged since the last call, and the
        current load state (:mod:`coopmanip.sim.divergence`): on the first non-finite
        value, drop that sample and everything after it, record a :class:`Divergence` in
        ``self.divergence`` and return True."""
        j1 = int(self.log_pos[0])
        j = first_bad_row(self._checked, j1, self.log_q, self.log_wrench, self.log_task, DIVERGED)
        self._checked = j1
        if j >= 0:
            names = bad_quantities(self.logs, j, DIVERGED) or ("state",)
            self._stop(names, float(self.log_t[j]), j)
            return True
        if not (np.abs(self.q) <= DIVERGED).all():  # went bad after the last logged sample
            k = max(self.k - 1, 0)
            self._stop(("load state",), float(self.spec.t0 + k * self.spec.dt), j1)
            return True
        return False

    def _stop(self, names: tuple[str, ...], t_bad: float, j: int) -> None:
        self.log_pos[0] = j
        self._checked = j
        self.divergence = divergence_before(self.logs, names, t_bad, j)

    #: steps of random draws made at a time (sensor noise, packet-loss uniforms)
    BLOCK_STEPS = 4096

    def _draws(self, k: int) -> None:
        """Make the random draws of block ``[k, k + B)`` (a fixed stream for a seed: the
        draws of step k are the same however the run is chunked)."""
        if self.noise_k0 <= k < self.noise_k0 + self.noise_buf.shape[0]:
            return
        b = k // self._block_steps()
        while self.noise_block < b:  # later blocks are drawn in order: same stream
            self._next_block()

    def _block_steps(self) -> int:
        """Steps per block: at most ``BLOCK_STEPS``, and about 2^19 draws per block."""
        # (ints, not np.clip: that costs 50 us a call, twice per block)
        return min(max((1 << 19) // max(2 * self.spec.n, 1), 8), self.BLOCK_STEPS)

    def _next_block(self) -> None:
        n = self.spec.n
        B = self._block_steps()
        if self.noise_buf.shape[0] != B:
            self.noise_buf = np.zeros((B, n, 2))
        m = max(len(self.indices), 1)
        if self.spec.loss > 0.0 and self.loss_buf.shape[0] != B:
            self.loss_buf = np.zeros((B, m))
        elif self.spec.loss <= 0.0 and self.loss_buf.shape[0] != 1:
            self.loss_buf = np.ones((1, m))
        # The fills are held apart from SIGINT/SIGTERM (signals.deferred, about 30 us):
        # numba converts a Generator argument by calling ctypes.cast in Python, where a
        # signal handler can raise, and then reads the result without checking it, which
        # crashes the interpreter (SIGSEGV). Held, the interrupt comes once the block is
        # drawn and counted, so an interrupted run's draws stay the seed's stream. (The
        # thread of sim.draws runs no signal handler: Python runs them in the main thread;
        # its start is held too, so a block is never half handed to it.)
        with deferred():
            spare = None
            if self._prefetch is not None and self._prefetch.pending:
                spare = (self.noise_buf, self.loss_buf)
                self.noise_buf, self.loss_buf = self._prefetch.take()
            else:
                self._fill(self.noise_buf, self.loss_buf)
            self.noise_block += 1
            self.noise_k0 = self.noise_block * B
            if self._prefetch is not None and self.noise_k0 + B <= self.spec.n_steps:
                if spare is None:  # (the first block: buffers for the thread)
                    loss = self.loss_buf.copy() if self.spec.loss > 0.0 else self.loss_buf
                    spare = (np.zeros_like(self.noise_buf), loss)
                self._prefetch.start(*spare)

    def _fill(self, noise: np.ndarray, loss: np.ndarray) -> None:
        """The draws of one block into ``noise`` (B, n, 2) and ``loss`` (B, m)."""
        if self.spec.sigma > 0.0:
            self._fill_normal(self.rng_sense, noise.reshape(-1))
        if self.spec.loss > 0.0:
            self._fill_uniform(self.rng_net, loss.reshape(-1))

    def close_draws(self) -> None:
        """Wait for a block of draws still being made by :mod:`coopmanip.sim.draws`'s
        thread (a run that stopped before it needed it). The run can go on afterwards:
        that block is its next one."""
        if self._prefetch is not None:
            self._prefetch.close()

    def advance(self, k1: int) -> None:
        """Run steps ``self.k .. k1 - 1`` with the built-in physics (compiled; the robots'
        steps on :attr:`team_threads` threads when there are more than one).

        The first call in a process that loads the loop's machine code from the numba
        cache holds SIGINT, SIGTERM and SIGHUP until that call returns (about a second):
        an interrupt raised inside numba's loading of it could leave the library's
        half-loaded code to be freed as the process exits. A compilation (a cold cache)
        stays interruptible."""
        if self.team_threads > 1:
            self._advance_on_threads(k1)
            return
        s = self.spec
        # (from the records at each call: a caller may change them between calls)
        paths = paths_needed(self.cfg)
        loop = loop_for(paths)
        while self.k < k1:
            self._draws(self.k)
            kend = min(k1, self.noise_k0 + self.noise_buf.shape[0])
            hold = deferred() if loads_from_cache(loop) else contextlib.nullcontext()
            # (the estimator is inlined into the loops that hold it, and only there)
            with compiling_the_loop(left_out(paths)), hold:
                loop(
                    self.k, kend, self.noise_k0, self.clock, self.q, self.team, self.net,
                    self.sensors, self.ref, self.logs, self.noise_buf, self.loss_buf,
                    float(s.load.mass), float(s.load.inertia), int(s.substeps),
                    self.load_anchors,
                )  # fmt: skip
                self.k = kend

    def _advance_on_threads(self, k1: int) -> None:
        """:meth:`advance` with each step's robots split into :attr:`team_threads` ranges,
        run at once (``sim.team_threads``), each range sensing its own robots; the task,
        the logs and the physics stay on this thread. The same compiled parts as the
        loop, called once per step. SIGINT and SIGTERM are held until ``k1`` (a chunk),
        so a run stops between whole steps."""
        s = self.spec
        args = (self.sensors, self.team, self.net, self.ref)

        def part(a: int, b: int) -> Callable[[object], None]:
            call = FixedTypesCall(sensed_robots_step)
            return lambda x: call(*x[:5], *args, x[5], x[6], a, b)  # type: ignore[index]

        calls = [part(a, b) for a, b in ranges(s.n, self.team_threads)]
        task, finish = self._task_step, self._finish_step
        phys = (float(s.load.mass), float(s.load.inertia), int(s.substeps), self.load_anchors)
        with deferred(), Crew(calls[1:]) as crew:
            while self.k < k1:
                self._draws(self.k)
                kend = min(k1, self.noise_k0 + self.noise_buf.shape[0])
                nl = self.loss_buf.shape[0]
                for k in range(self.k, kend):
                    j = k - self.noise_k0
                    c, sn = task(k, self.clock, self.q, self.sensors, self.ref)
                    x = (k, self.clock, self.q, c, sn, self.noise_buf[j], self.loss_buf[j % nl])
                    crew.step(x, calls[0])
                    finish(
                        k, self.clock, self.q, self.team, self.sensors, self.ref, self.logs, *phys
                    )
                    self.k = k + 1

    def control(self, k: int, q: np.ndarray) -> np.ndarray:
        """Sense, communicate, run every robot and log at step ``k`` for load state ``q``.

        For backends that own the physics: returns the team's wrench ``(n, 3)`` (world
        frame, N and N m) to apply at the contact points over ``[t_k, t_k+1)``. ``q`` is
        ``[p_Cx, p_Cy, theta, v_Cx, v_Cy, omega]`` at ``t_k`` as the backend sees it.
        Random draws are made in blocks, so this call passes only the run's bundles and
        arrays to the compiled step (``sim.control_step.control_step`` with every path of
        the robot step, which the built-in loops inline).
        """
        self._draws(k)
        j = k - self.noise_k0
        self._step(
            int(k), self.clock, state_arg(q), self.team, self.net, self.sensors, self.ref,
            self.logs, self.noise_buf[j], self.loss_buf[j % self.loss_buf.shape[0]],
        )  # fmt: skip
        self.k = k + 1
        return self.wrench

    def arrays(self) -> RunArrays:
        """The trajectory so far in the results schema (``coopmanip.results``); its
        ``divergence`` says where the run stopped if its state went non-finite.

        The logged arrays are views of the run's log buffers, not copies (their rows are
        final once logged: later steps write only later rows); the copies were 4 % of a
        paper-n4 trial (cProfile: 13 of 313 ms)."""
        K = int(self.log_pos[0])
        s = self.spec
        q = self.log_q[:K]
        rb = self.contacts_body
        contacts = np.empty((K, s.n, 2))  # (compiled: numpy's temporaries took 2-3 ms)
        world_points(q, np.cos(q[:, 2]), np.sin(q[:, 2]), rb, contacts)
        out = RunArrays()
        out.divergence = self.divergence
        out |= {
            "t": self.log_t[:K],
            "p_C": q[:, 0:2],
            "theta": q[:, 2],
            "v_C": q[:, 3:5],
            "omega": q[:, 5],
            "contacts": contacts,
            "forces": self.log_wrench[:K, :, 0:2],
            "torques": self.log_wrench[:K, :, 2],
            "v_C_ref": self.log_task[:K, 0:2],
            "omega_ref": self.log_task[:K, 2],
            "v_meas": self.log_vmeas[:K],
            "mass": np.float64(s.load.mass),
            "inertia": np.float64(s.load.inertia),
            "outline_body": np.asarray(s.load.outline_body, dtype=np.float64),
            "contacts_body": rb.copy(),
            "edges": np.asarray(s.graph.edges, dtype=np.int64),
            "dt": np.float64(s.dt),
            "log_every": np.int64(s.log_every),
            "seed": np.int64(s.seed),
        }
        for name, sl in self.field_slices.items():
            a = self.log_state[:K, :, sl]
            out[name] = a[:, :, 0] if a.shape[2] == 1 else a
        if "phase" in out:
            out["phase"] = out["phase"].astype(np.int64)
        if "est_diag" in out:
            out["est_diag"] = out["est_diag"].astype(np.int64)
        if "saturated" in out:
            out["saturated"] = out["saturated"] > 0.0
        if "m_hat" in out:  # truths beside the estimates
            out["z_i"], out["z_C"] = np.empty_like(contacts), np.empty((K, 2))
            centroid_offsets(contacts, q[:, 0:2], out["z_i"], out["z_C"])
        t_c = float(s.t_control)
        out["t_control"] = np.float64(t_c if t_c > float(s.t0) else np.nan)
        return out


def simulate(
    spec: SimSpec,
    *,
    progress: Progress | None = None,
    chunk_seconds: float = 0.1,
) -> tuple[dict[str, np.ndarray], bool]:
    """Run ``spec`` and return ``(arrays, completed)``.

    ``arrays`` follows the results schema (``coopmanip.results``); ``completed`` is False
    when the run was interrupted (``KeyboardInterrupt``), in which case ``arrays`` holds
    every sample computed before the interrupt, or when its state became non-finite
    (``arrays.divergence`` says where; ``arrays`` holds the samples before it). Chunks are
    sized adaptively to take about ``chunk_seconds`` each so that ``progress`` advances
    smoothly.
    """
    run = EngineRun(spec)
    try:
        completed = run_in_chunks(run, spec.n_steps + 1, run.advance, progress, chunk_seconds)
    finally:
        run.close_draws()
    return run.arrays(), completed


def run_in_chunks(
    run: Physics,
    total: int,
    advance: Callable[[int], None],
    progress: Progress | None,
    chunk_seconds: float,
    first: int = 2000,
    bounds: tuple[int, int] = (100, 10_000_000),
) -> bool:
    """Call ``advance(k1)`` until ``run.k == total`` in chunks sized to take about
    ``chunk_seconds`` each, reporting ``progress(done, total)`` after each; return False
    if interrupted (``KeyboardInterrupt``, or a signal recorded by
    :mod:`coopmanip.signals`, also when the interrupt surfaced as another exception),
    keeping what was computed, or if
    ``run.check_divergence()`` reports a non-finite state after a chunk. Shared by every
    physics backend (:class:`coopmanip.sim.physics.Physics`); ``advance`` is
    ``run.advance`` or a wrapper of it."""
    from coopmanip.signals import pending

    chunk = min(total, first)
    try:
        while run.k < total:
            k1 = min(total, run.k + chunk)
            t_start = time.perf_counter()
            advance(k1)
            if run.check_divergence():
                return False
            if pending():
                # a signal whose interrupt was swallowed (raised inside a finalizer, e.g.
                # while numba compiles) still stops the run at the next chunk
                return False
            elapsed = time.perf_counter() - t_start
            if progress is not None:
                progress(run.k, total)
            if elapsed > 0:
                chunk = int(np.clip(chunk * chunk_seconds / elapsed, *bounds))
    except KeyboardInterrupt:
        return False
    except Exception:
        if pending():
            # the interrupt, turned into another error by a library it was raised inside
            # (numpy does so in some of its calls): stopped by the signal, not by a fault
            return False
        raise
    return True
