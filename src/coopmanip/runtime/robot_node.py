"""``coopmanip robot``: one robot as its own process, running the unchanged ``robot_step``.

What the process knows: its own records (``cfg``, initial ``state``) and its neighbours'
ids, both taken from the scenario (the same ones the in-process engine gives robot i), the
task ``x^d(t)`` (evaluated from the scenario's reference, as every robot is given it),
the network model's latency and period (properties of its radio). Per control step it
receives only its own sensor record (key ``robot/<i>/sensor``) and its neighbours'
messages (``robot/<j>/msg``), and sends its message and its wrench.

Delivery (``network/rounds.py``): at round ``r`` inbox slot ``s`` is given neighbour
``indices[indptr[i] + s]``'s message of round ``r - latency`` unless the network model
drops it; the drop decisions are the seeded loss draws of the world, which stands in for
the radio channel and sends robot i its slots' flags inside its sensor packet. A dropped
message leaves the slot with the last one received (last value held).

- **lock-step**: the robot waits for the neighbour's message of exactly round
  ``r - latency`` (it was sent ``latency`` rounds ago), so the inbox is the in-process one;
- **real-time**: it uses the newest message it has with round ``<= r - latency`` and
  never waits; the age (rounds) of the oldest message in its inbox is reported.
"""

from __future__ import annotations

import time

import numpy as np

from coopmanip.errors import CoopmanipError
from coopmanip.robot import layout as L
from coopmanip.robot.step import robot_step
from coopmanip.runtime import keys, wire
from coopmanip.runtime.common import MODES, identity, log_index
from coopmanip.runtime.transport import Transport
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.models import Scenario
from coopmanip.sim.reference import eval_reference, reference_anchors

__all__ = ["RobotNode", "Refused"]

#: seconds between repeats of a handshake packet (hello, probe, ready)
HANDSHAKE_PERIOD = 0.05


class Refused(CoopmanipError):
    """The world refused this robot (hash mismatch or unknown id)."""


class RobotNode:
    """Robot ``robot_id`` of a resolved ``scenario`` on a :class:`Transport`.

    ``mode`` is ``"lockstep"`` or ``"realtime"``; ``timeout`` (s) is how long the robot
    waits for the world during a run before it gives up (the world has gone). The
    transport may be attached later (``node.t``), before :meth:`subscribe`.
    """

    def __init__(
        self,
        scenario: Scenario,
        robot_id: int,
        transport: Transport | None,
        *,
        session: str = "default",
        mode: str = "lockstep",
        timeout: float = 10.0,
    ) -> None:
        spec = build_spec(scenario)
        n = spec.n
        if not 0 <= int(robot_id) < n:
            raise CoopmanipError(f"--id {robot_id}: the scenario has robots 0..{n - 1}")
        if mode not in MODES:
            raise CoopmanipError(f"--mode {mode!r}: use one of {', '.join(MODES)}")
        i = int(robot_id)
        self.i = i
        self.n = n
        self.mode = mode
        self.timeout = float(timeout)
        self.session = keys.valid_session(session)
        self.ident = identity(scenario, spec)
        g = spec.graph
        a, b = int(g.indptr[i]), int(g.indptr[i + 1])
        self.neighbours = [int(j) for j in g.indices[a:b]]
        self.slot_of = {j: s for s, j in enumerate(self.neighbours)}
        self.deg = b - a
        w = int(spec.msg_width)
        # this robot's records, exactly as the engine hands them to robot_step
        self.cfg = np.ascontiguousarray(spec.cfg[i], dtype=np.float64).copy()
        self.state = np.ascontiguousarray(spec.state0[i], dtype=np.float64).copy()
        self.meas = np.zeros(L.NMEAS)
        self.inbox = np.zeros((max(g.max_degree, 1), w))
        self.n_in = int(self.deg)
        self.wrench = np.zeros(3)
        self.msg = np.zeros(w)
        self.scratch = np.zeros(w)
        self.task = np.zeros(L.NTASK)
        self.ref_terms, self.ref_tt, self.ref_tx = spec.reference.to_arrays()
        self.ref_anchors = reference_anchors(self.ref_terms)
        self.log_idx = log_index(spec)
        lay, scn = self.ident.layout_int, self.ident.scenario_int
        # the two packets sent every step, built once; the wrench packet's values are
        # the wrench, the age, then the logged fields
        self.pk_msg = wire.PacketBuffer(wire.K_MSG, lay, scn, i, w)
        self.pk_wrench = wire.PacketBuffer(wire.K_WRENCH, lay, scn, i, 4 + len(self.log_idx))
        self.out = self.pk_wrench.values
        self.logged = np.zeros(len(self.log_idx))
        self.t0 = float(spec.t0)
        self.dt = float(spec.dt)
        self.n_steps = int(spec.n_steps)
        self.latency = int(spec.latency)
        self.period = int(spec.round_period)
        # received, not yet used: per slot, round -> message packet (bytes)
        self.pending: list[dict[int, bytes]] = [{} for _ in range(self.deg)]
        self.slot_round = [-1] * self.deg  # round held in each slot
        self.sensors: dict[int, np.ndarray] = {}  # tick -> sensor payload
        self.stop_code: int | None = None
        self.acked = False
        self.refusal: str | None = None
        self.heard: set[int] = set()  # neighbours whose probe arrived
        self._t = transport
        self.k_sensor = keys.sensor(self.session, i)
        self.k_msg = keys.msg(self.session, i)
        self.k_wrench = keys.wrench(self.session, i)
        self.k_control = keys.control(self.session)
        self.k_neigh = {keys.msg(self.session, j): j for j in self.neighbours}
        self.k_slot = [keys.msg(self.session, j) for j in self.neighbours]
        self.steps = 0

    # -- set-up --------------------------------------------------------------------------

    def neighbour_links(self, items: list[str]) -> list[str]:
        """Endpoints this robot connects to, from ``--neighbour J=ENDPOINT`` items: those
        of the neighbours with a lower id (a higher one connects to this robot). Raises
        CoopmanipError for a malformed item or a robot that is not a neighbour."""
        from coopmanip.runtime.transport import check_endpoint

        links = []
        for item in items:
            j_text, sep, ep = item.partition("=")
            try:
                j = int(j_text)
            except ValueError:
                j = -1
            if not sep or j < 0:
                raise CoopmanipError(
                    f"--neighbour {item!r}: expected J=ENDPOINT, e.g. 3=tcp/192.168.1.13:7448"
                )
            if j not in self.slot_of:
                raise CoopmanipError(
                    f"--neighbour {item!r}: robot {j} is not a neighbour of robot {self.i} "
                    f"(its neighbours: {self.neighbours})"
                )
            check_endpoint(ep, "--neighbour")
            if j < self.i:
                links.append(ep)
        return links

    @property
    def t(self) -> Transport:
        """The attached transport (raises a one-line error if none is attached yet)."""
        if self._t is None:
            raise CoopmanipError(f"robot {self.i}: no transport attached")
        return self._t

    @t.setter
    def t(self, transport: Transport) -> None:
        self._t = transport

    def subscribe(self) -> None:
        """Subscribe to exactly: own sensor key, each neighbour's message key, control."""
        self.t.subscribe(self.k_sensor)
        for key in self.k_neigh:
            self.t.subscribe(key)
        self.t.subscribe(self.k_control)
        self.pub_msg = self.t.publisher(self.k_msg)
        self.pub_wrench = self.t.publisher(self.k_wrench)

    def warm(self) -> None:
        """Call the compiled kernels once on copies (load them from the on-disk cache)."""
        eval_reference(
            self.ref_terms, self.ref_tt, self.ref_tx, self.t0, self.task.copy(),
            reference_anchors(self.ref_terms),
        )  # fmt: skip
        robot_step(
            self.t0, self.task.copy(), self.cfg.copy(), self.state.copy(), self.meas.copy(),
            self.inbox.copy(), self.n_in, self.wrench.copy(), self.msg.copy(),
        )  # fmt: skip

    def _send(self, key: str, kind: int, tick: int, payload: np.ndarray | None = None) -> None:
        self.t.put(
            key,
            wire.encode(
                kind, self.ident.layout_int, self.ident.scenario_int, self.i, tick, payload
            ),
        )

    def _on_sensor(self, data: bytes) -> None:
        """A packet received on the own sensor key."""
        kind, _, _, tick = wire.peek(data)
        if kind == wire.K_SENSOR:
            self.sensors[tick] = wire.payload(data)
        else:
            self._dispatch(self.k_sensor, data)

    def _on_msg(self, s: int, data: bytes) -> None:
        """A packet received on the message key of inbox slot ``s``'s neighbour."""
        kind, robot, _, tick = wire.peek(data)
        j = self.neighbours[s]
        if robot != j:  # the id field must match the key it came on
            return
        if kind == wire.K_MSG:
            self.pending[s][tick] = data
        elif kind == wire.K_PROBE:
            self.heard.add(j)

    def _dispatch(self, key: str, data: bytes) -> None:
        if key in self.k_neigh:
            self._on_msg(self.slot_of[self.k_neigh[key]], data)
            return
        p = wire.decode(data)
        if key == self.k_sensor:
            if p.kind == wire.K_SENSOR:
                self.sensors[p.tick] = p.payload
            elif p.kind == wire.K_STOP:
                self.stop_code = int(p.payload[0]) if p.payload.size else 0
            elif p.kind == wire.K_ACK:
                if p.flags == 1:
                    self.acked = True
                else:
                    self.refusal = (
                        f"robot {self.i} refused by the world: robot has layout hash "
                        f"{self.ident.layout}, scenario hash {self.ident.scenario}; world has "
                        f"layout hash {wire.int_to_hash(p.layout)}, scenario hash "
                        f"{wire.int_to_hash(p.scenario)}"
                    )
        elif key == self.k_control and p.kind == wire.K_STOP:
            self.stop_code = int(p.payload[0]) if p.payload.size else 0

    def _pump(self, deadline: float, key: str | None = None) -> bool:
        """Handle one received packet (on subscription ``key``; None: any); False if
        none came before ``deadline``."""
        item = self.t.get(deadline) if key is None else self.t.recv(key, deadline)
        if item is None:
            return False
        self._dispatch(*item)
        return True

    def _drain(self, key: str) -> None:
        """Handle every packet already received on subscription ``key``."""
        poll = self.t.poll
        while (item := poll(key)) is not None:
            self._dispatch(*item)

    def _drain_slot(self, s: int) -> None:
        """Take every packet already received from inbox slot ``s``'s neighbour."""
        poll = self.t.poll_bytes
        key = self.k_slot[s]
        while (data := poll(key)) is not None:
            self._on_msg(s, data)

    def _drain_sensor(self) -> None:
        poll = self.t.poll_bytes
        while (data := poll(self.k_sensor)) is not None:
            self._on_sensor(data)

    def handshake(self, timeout: float = 60.0) -> None:
        """Hello until acked, probe neighbours until the first sensor record; ready once
        every neighbour's probe was heard. Raises :class:`Refused` or CoopmanipError."""
        end = time.monotonic() + timeout
        next_send = 0.0
        while 0 not in self.sensors and self.stop_code is None:
            now = time.monotonic()
            if now > end:
                missing = sorted(set(self.neighbours) - self.heard)
                what = (
                    "no answer from the world"
                    if not self.acked
                    else (f"never heard neighbours {missing}" if missing else "world did not start")
                )
                raise CoopmanipError(f"robot {self.i}: handshake timed out ({what})")
            if now >= next_send:
                next_send = now + HANDSHAKE_PERIOD
                if not self.acked:
                    self._send(self.k_wrench, wire.K_HELLO, -1)
                else:
                    self._send(self.k_msg, wire.K_PROBE, -1)
                    if self.heard >= set(self.neighbours):
                        self._send(self.k_wrench, wire.K_READY, -1)
            self._pump(min(next_send, end))
            if self.refusal is not None:
                raise Refused(self.refusal)

    # -- the run -------------------------------------------------------------------------

    def _wait_sensor(self, k: int) -> int | None:
        """Tick to run next (``k`` in lock-step; the newest received in real time), or
        None once the world says stop."""
        deadline = -1.0
        lockstep = self.mode == "lockstep"
        while True:
            if self.stop_code is not None:
                return None
            if lockstep:
                if k in self.sensors:
                    return k
            else:
                self._drain_sensor()  # real time: the newest record received
                if self.stop_code is not None:  # (the drain may have taken the stop)
                    return None
                if self.sensors:
                    return max(self.sensors)
            if deadline < 0.0:
                deadline = time.monotonic() + self.timeout
            data = self.t.recv_bytes(self.k_sensor, deadline)
            if data is not None:
                self._on_sensor(data)
            elif time.monotonic() >= deadline:
                raise CoopmanipError(
                    f"robot {self.i}: no sensor record from the world for {self.timeout:g} s "
                    f"(waiting for tick {k})"
                )

    def _fill_inbox(self, r: int, flags: np.ndarray) -> None:
        """Inbox of round ``r`` (see the module docstring)."""
        q = r - self.latency
        if q < 0:
            return
        lockstep = self.mode == "lockstep"
        if not lockstep:
            for s in range(self.deg):
                self._drain_slot(s)
        for s in range(self.deg):
            pend = self.pending[s]
            if flags[s] > 0.0:
                if lockstep:
                    if q not in pend:
                        self._drain_slot(s)
                        if q not in pend and not self._wait_msg(s, q):
                            return  # the world stopped the run
                    use = q
                else:
                    ready = [x for x in pend if x <= q]
                    use = max(ready) if ready else -1
                if use >= 0:
                    self.inbox[s, :] = wire.payload(pend[use])
                    self.slot_round[s] = use
            if pend:
                for x in [x for x in pend if x <= q]:
                    del pend[x]

    def _wait_msg(self, s: int, q: int) -> bool:
        """Lock-step: wait for slot ``s``'s message of round ``q`` (in slices of 0.1 s,
        looking for the world's stop in between); False if the world stopped the run."""
        pend = self.pending[s]
        deadline = time.monotonic() + self.timeout
        key = self.k_slot[s]
        while q not in pend:
            now = time.monotonic()
            data = self.t.recv_bytes(key, min(deadline, now + 0.1))
            if data is not None:
                self._on_msg(s, data)
            else:
                self._drain_sensor()
                if time.monotonic() >= deadline:
                    raise CoopmanipError(
                        f"robot {self.i}: no message of round {q} from robot "
                        f"{self.neighbours[s]} within {self.timeout:g} s"
                    )
            if self.stop_code is not None:
                return False
        return True

    def step(self, k: int, payload: np.ndarray) -> None:
        """Control step ``k`` with the world's sensor payload (``meas`` + slot flags)."""
        self.meas[:] = payload[: L.NMEAS]
        t = self.t0 + k * self.dt
        eval_reference(self.ref_terms, self.ref_tt, self.ref_tx, t, self.task, self.ref_anchors)
        is_round = k % self.period == 0
        if is_round:
            r = k // self.period
            self._fill_inbox(r, payload[L.NMEAS :])
            out = self.msg
        else:
            out = self.scratch
        robot_step(
            t, self.task, self.cfg, self.state, self.meas, self.inbox, self.n_in,
            self.wrench, out,
        )  # fmt: skip
        o = self.out
        if is_round:
            pk = self.pk_msg
            pk.values[:] = out
            self.pub_msg.put(pk.at(r))
            if self.deg:
                held = min(self.slot_round)
                o[3] = float(r - held) if held >= 0 else -1.0
            else:
                o[3] = -1.0
        o[0:3] = self.wrench
        np.take(self.state, self.log_idx, out=self.logged)
        o[4:] = self.logged
        self.pub_wrench.put(self.pk_wrench.at(k))
        self.steps += 1

    def run(self) -> int:
        """Run until the world stops the run; returns the world's stop code."""
        k = 0
        sensors = self.sensors
        while True:
            kk = self._wait_sensor(k)
            if kk is None:
                return int(self.stop_code or 0)
            payload = sensors.pop(kk)
            if sensors:  # real time: older records are stale, skipped
                for old in [x for x in sensors if x < kk]:
                    del sensors[old]
            self.step(kk, payload)
            k = kk + 1
