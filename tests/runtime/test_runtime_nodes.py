"""Robot and world nodes over real Zenoh sessions on loopback, in one test process
(threads): structural decentralization, the handshake, and lock-step equivalence; the
world's fault timing against a stand-in link that answers for the robots."""

from __future__ import annotations

import secrets
import threading
import time

import numpy as np
import pytest

pytest.importorskip("zenoh")

from coopmanip.runtime import keys, wire  # noqa: E402
from coopmanip.runtime.common import RobotFault, identity, log_index, warm_kernels  # noqa: E402
from coopmanip.runtime.launcher import free_port  # noqa: E402
from coopmanip.runtime.robot_node import Refused, RobotNode  # noqa: E402
from coopmanip.runtime.transport import Transport  # noqa: E402
from coopmanip.runtime.world_node import RemoteTeamRun, run_world  # noqa: E402
from coopmanip.scenario.build import build_spec  # noqa: E402
from coopmanip.scenario.loader import load_scenario  # noqa: E402
from coopmanip.sim.engine import simulate  # noqa: E402

PARTIAL = ['controller.type="partial"', "dt=0.01", "duration=1.5", "network.loss=0.2",
           "network.latency=2", 'controller.twist_source="sensors"']  # fmt: skip


@pytest.fixture
def net():
    """A router (the world's session) and a factory of client sessions (``peer=True``: a
    peer session with its own endpoint, linked to the router); all closed after."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    opened = [Transport("router", listen=[ep])]

    def client(peer: bool = False) -> Transport:
        if peer:
            own = f"tcp/127.0.0.1:{free_port()}"
            opened.append(Transport("peer", listen=[own], connect=[ep]))
        else:
            opened.append(Transport("client", connect=[ep]))
        return opened[-1]

    yield opened[0], client, "t" + secrets.token_hex(4)
    for t in reversed(opened):
        t.close()


@pytest.mark.parametrize("peer", [False, True], ids=["client", "peer"])
def test_robot_subscribes_only_to_its_neighbours_and_never_sees_another(net, peer):
    router, client, session = net
    sc = load_scenario("paper-n4", ["dt=0.01", "duration=0.1"])  # line graph 0-1-2-3
    node = RobotNode(sc, 1, client(peer), session=session)
    node.subscribe()
    assert set(node.t.subscribed) == {
        keys.sensor(session, 1), keys.msg(session, 0), keys.msg(session, 2),
        keys.control(session),
    }  # fmt: skip
    ident = node.ident
    inject = client()
    payload = np.arange(float(node.msg.size))

    def put(j: int, sender: int, tick: int) -> None:
        data = wire.encode(wire.K_MSG, ident.layout_int, ident.scenario_int, sender, tick, payload)
        inject.put(keys.msg(session, j), data)

    seen: list[str] = []
    end = time.monotonic() + 10.0
    while 7 not in node.pending[0] and time.monotonic() < end:
        put(3, 3, 7)  # robot 3 is not robot 1's neighbour
        put(2, 3, 7)  # robot 3's id on neighbour 2's key: not from robot 2
        put(0, 0, 7)  # neighbour 0: must arrive
        t_next = time.monotonic() + 0.05
        while (item := node.t.get(t_next)) is not None:
            seen.append(item[0])
            node._dispatch(*item)
    assert 7 in node.pending[0], "the neighbour's message never arrived"
    for _ in range(5):
        put(3, 3, 8)
    t_end = time.monotonic() + 0.3
    while (item := node.t.get(t_end)) is not None:
        seen.append(item[0])
        node._dispatch(*item)
    assert keys.msg(session, 3) not in seen  # never delivered to this process
    assert node.pending[1] == {}  # the spoofed id on a neighbour's key is dropped


def test_neighbour_endpoints_are_checked_and_only_lower_ids_are_dialled():
    sc = load_scenario("paper-n4", ["dt=0.01", "duration=0.1"])  # line graph 0-1-2-3
    node = RobotNode(sc, 1, None)
    a, b = "tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"
    assert node.neighbour_links([f"0={a}", f"2={b}"]) == [a]  # 2 dials robot 1
    with pytest.raises(ValueError, match="robot 3 is not a neighbour of robot 1"):
        node.neighbour_links([f"3={a}"])
    with pytest.raises(ValueError, match="expected J=ENDPOINT"):
        node.neighbour_links([a])
    with pytest.raises(ValueError, match="--neighbour"):
        node.neighbour_links(["0=localhost"])


def test_a_robot_with_another_scenario_is_refused_naming_both_hashes(net):
    router, client, session = net
    sc = load_scenario("paper-n4", ["dt=0.01", "duration=0.1"])
    other = load_scenario("paper-n4", ["dt=0.01", "duration=0.1", "seed=7"])
    spec = build_spec(sc)
    world = RemoteTeamRun(spec, router, identity(sc, spec), session=session)
    errors: list[str] = []

    def world_thread() -> None:
        try:
            world.connect(1.5)
        except ValueError as exc:
            errors.append(str(exc))

    th = threading.Thread(target=world_thread)
    th.start()
    node = RobotNode(other, 0, client(), session=session)
    node.subscribe()
    with pytest.raises(Refused) as info:
        node.handshake(10.0)
    th.join(10.0)
    h_world, h_robot = identity(sc, spec).scenario, node.ident.scenario
    assert h_world != h_robot
    assert h_world in str(info.value) and h_robot in str(info.value)
    assert world.refusals and h_world in world.refusals[0] and h_robot in world.refusals[0]
    assert errors and "not connected" in errors[0]


def _team_in_threads(sc, client, router, session, out):
    n = sc.team.n
    nodes = [RobotNode(sc, i, client(), session=session) for i in range(n)]
    errors: list[BaseException] = []

    def robot(node: RobotNode) -> None:
        try:
            node.subscribe()
            node.handshake(30.0)
            node.run()
        except BaseException as exc:  # reported by the test
            errors.append(exc)

    threads = [threading.Thread(target=robot, args=(nd,), daemon=True) for nd in nodes]
    for th in threads:
        th.start()
    res = run_world(sc, router, out, session=session, timeout=10.0, connect_timeout=30.0,
                    plots=False)  # fmt: skip
    for th in threads:
        th.join(10.0)
    assert not errors, errors
    return res


def test_partial_law_lockstep_over_zenoh_equals_in_process(net, tmp_path):
    router, client, session = net
    sc = load_scenario("paper-n4", PARTIAL)
    warm_kernels(build_spec(sc))
    res = _team_in_threads(sc, client, router, session, tmp_path / "run")
    assert res.status == 0 and res.run.metrics["completed"]
    ref, ok = simulate(build_spec(sc))
    got = np.load(tmp_path / "run" / "trajectory.npz")
    for k in ("p_C", "theta", "v_C", "omega", "forces", "x_hat", "v_meas"):
        np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=1e-9, err_msg=k)
    assert np.abs(ref["forces"]).max() > 0.1  # the law really acted
    rt = res.run.metrics["runtime"]
    assert rt["ticks"] == 151 and rt["missed_total"] == 0
    assert all(r["msg_age_rounds_max"] >= 2 for r in rt["robots"])  # latency 2 + losses


def test_mujoco_world_lockstep_equals_the_in_process_mujoco_run(net, tmp_path):
    pytest.importorskip("mujoco")
    from coopmanip.runner import mujoco_options
    from coopmanip.sim.mujoco_backend import simulate_mujoco

    router, client, session = net
    sc = load_scenario("paper-n4", ['physics.engine="mujoco"', *PARTIAL[:2], "duration=0.5",
                                    *PARTIAL[3:]])  # fmt: skip
    warm_kernels(build_spec(sc))
    res = _team_in_threads(sc, client, router, session, tmp_path / "run")
    assert res.status == 0
    ref, _ = simulate_mujoco(build_spec(sc), mujoco_options(sc))
    got = np.load(tmp_path / "run" / "trajectory.npz")
    for k in ("p_C", "theta", "v_C", "omega", "forces"):
        np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=1e-9, err_msg=k)


class _AnsweringWorldLink:
    """Stands in for the world's Transport: every robot answers each sensor packet at once
    with a zero wrench, except on the (robot, tick) pairs in ``silent``."""

    def __init__(self, spec, ident, session: str, silent) -> None:
        self.silent = silent
        self.width = 4 + len(log_index(spec))
        self.ident = ident
        self.session = session
        self.queue: list[tuple[str, bytes]] = []

    def subscribe(self, key: str) -> None:
        pass

    def publisher(self, key: str):
        link = self

        class _Pub:
            def put(self, data) -> None:
                link.put(key, data)

        return _Pub()

    def put(self, key: str, data) -> None:
        kind, robot, _, tick = wire.peek(bytes(data))
        if kind == wire.K_SENSOR and (robot, tick) not in self.silent:
            payload = np.zeros(self.width)
            payload[3] = -1.0  # (no message age)
            answer = wire.encode(wire.K_WRENCH, self.ident.layout_int, self.ident.scenario_int,
                                 robot, tick, payload)  # fmt: skip
            self.queue.append((keys.wrench(self.session, robot), answer))

    def get(self, deadline: float):
        if self.queue:
            return self.queue.pop(0)
        time.sleep(max(0.0, deadline - time.monotonic()))
        return None


def _world_with_answering_robots(silent, timeout: float) -> RemoteTeamRun:
    sc = load_scenario("paper-n4", [*PARTIAL[:3], "duration=1"])
    spec = build_spec(sc)
    warm_kernels(spec)
    ident = identity(sc, spec)
    link = _AnsweringWorldLink(spec, ident, "t0", silent)
    return RemoteTeamRun(spec, link, ident, session="t0", mode="realtime", rate=100.0,
                         timeout=timeout)  # fmt: skip


def test_real_time_counts_a_robots_silence_from_the_first_tick():
    """A world whose first tick comes later than the fault timeout after the handshake (a
    slow start on a loaded machine) does not call a robot that misses that tick's
    deadline dead: it is late. Silent for longer than the timeout from then on, it is."""
    world = _world_with_answering_robots({(0, 0)}, timeout=0.3)
    world.last_seen[:] = time.monotonic() - 1.0  # the handshake ended 1 s ago
    world.control(0, world.q.copy())
    world.control(1, world.q.copy())
    assert world.missed.tolist() == [1, 0, 0, 0]
    assert world.on_time.tolist() == [1, 2, 2, 2]

    world = _world_with_answering_robots({(0, k) for k in range(100)}, timeout=0.3)
    with pytest.raises(RobotFault, match="robot 0 did not answer step") as info:
        for k in range(100):
            world.control(k, world.q.copy())
    assert 0.25 <= k * 0.01 <= 0.45, k  # about the timeout (0.3 s) after the first tick
    assert info.value.robots == [0]  # the robot at fault, and only it


class _StopThenSilence:
    """Stands in for a robot's Transport after a real-time run's last tick: the world's
    stop is already queued on the sensor key, and nothing more will come."""

    def __init__(self, stop: bytes) -> None:
        self.queued = [stop]
        self.waited = 0.0

    def poll_bytes(self, key: str):
        return self.queued.pop(0) if self.queued else None

    def recv_bytes(self, key: str, deadline: float):
        if self.queued:
            return self.queued.pop(0)
        self.waited += max(0.0, deadline - time.monotonic())
        time.sleep(max(0.0, deadline - time.monotonic()))
        return None


def test_real_time_robot_stops_on_a_stop_taken_with_the_newest_records():
    """In real time a robot drains its sensor key for the newest record; when that drain
    takes the world's stop (and no record), the robot stops at once instead of waiting
    for a record that never comes (it waited out its timeout and failed: 5 of 40 short
    real-time runs of four robot threads on loopback)."""
    sc = load_scenario("paper-n4", [*PARTIAL[:3], "duration=0.3"])
    node = RobotNode(sc, 1, None, session="t0", mode="realtime", timeout=0.5)
    ident = node.ident
    stop = wire.encode(wire.K_STOP, ident.layout_int, ident.scenario_int, -1, 31,
                       np.array([0.0]))  # fmt: skip
    link = _StopThenSilence(stop)
    node.t = link
    assert node._wait_sensor(31) is None
    assert node.stop_code == 0 and link.waited == 0.0
