"""``coopmanip launch``: one OS process per robot plus the world, on loopback.

Every test is bounded in time and checks by pid that no child outlives it.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytestmark = pytest.mark.slow(40)  # each test starts 5 processes (about 3-6 s, forked)

from builders import preset_spec, simulate_preset  # noqa: E402
from coopmanip.errors import EXIT_ESTIMATION_FAILED  # noqa: E402
from coopmanip.results import load_run  # noqa: E402
from coopmanip.runtime.common import warm_kernels  # noqa: E402
from coopmanip.runtime.launcher import Launch, launch  # noqa: E402

# estimator on (Step 1 into Step 4), robust law, sensor noise, loss 0.1, latency 2 rounds
ESTIMATOR = ["estimator.enabled=true", 'controller.type="robust"', "dt=0.01", "duration=2.2",
             "estimator.t1=1.0", "estimator.window=0.1", "estimator.t2=1.5", "estimator.t3=1.8",
             "estimator.t4=2.05", "network.loss=0.1", "network.latency=2"]  # fmt: skip


@pytest.fixture(scope="module", autouse=True)
def _warm():
    """Compile (or load) the kernels in this process so every child finds them cached."""
    warm_kernels(preset_spec("paper-n4", ESTIMATOR))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped) does not count
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _launch(over, out, watch=None, **kw):
    procs: list[Launch] = []

    def on_start(p: Launch) -> None:
        procs.append(p)
        if watch is not None:
            watch(p)

    try:
        code = launch("paper-n4", over, str(out), n=4, quiet=True, plots=False,
                      connect_timeout=120.0, on_start=on_start, **kw)  # fmt: skip
    finally:
        pids = procs[0].pids() if procs else []
        assert pids and not [p for p in pids if _alive(p)], "a child process outlived launch"
    return code


def test_lockstep_processes_equal_the_in_process_engine_with_the_estimator(tmp_path):
    code = _launch(ESTIMATOR, tmp_path / "run", formats=["mcap"])
    # so short a schedule fails Step 1 in the processes as in this one: launch says so
    # with the status of coopmanip run (3), and everything is written
    assert code == EXIT_ESTIMATION_FAILED
    run = load_run(tmp_path / "run")
    assert run.metrics["completed"] is True
    assert run.metrics["estimation"]["ok"] is False
    assert "Step 1" in run.metrics["estimation"]["reason"]
    assert (tmp_path / "run" / "run.mcap").stat().st_size > 0  # launch --format mcap
    ref, _ = simulate_preset("paper-n4", ESTIMATOR)
    got = np.load(tmp_path / "run" / "trajectory.npz")
    for k in ("p_C", "theta", "v_C", "omega", "forces", "torques", "v_meas", "m_hat",
              "z_i_hat", "omega_hat", "phase"):  # fmt: skip
        np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=1e-9, err_msg=k)
    assert np.abs(ref["torques"]).max() > 0 and ref["phase"].max() >= 3  # estimator ran
    assert run.metrics["runtime"]["missed_total"] == 0


def test_killing_a_robot_ends_the_run_naming_it_and_keeps_the_partial_run(tmp_path, capfd):
    over = ['controller.type="partial"', "dt=0.01", "duration=600"]
    killed: dict[str, float] = {}

    def on_start(procs: Launch) -> None:
        def killer() -> None:
            # wait until the run is under way (the world has logged samples), then kill
            end = time.monotonic() + 120
            while time.monotonic() < end and not killed:
                if progress_seen and progress_seen[-1] > 100:
                    os.kill(procs.robots[2].pid, signal.SIGKILL)
                    killed["t"] = time.monotonic()
                time.sleep(0.01)

        threading.Thread(target=killer, daemon=True).start()

    progress_seen: list[int] = []
    procs: list[Launch] = []

    def start(p: Launch) -> None:
        procs.append(p)
        on_start(p)

    code = launch("paper-n4", over, str(tmp_path / "run"), n=4, quiet=True, plots=False,
                  connect_timeout=120.0, on_start=start,
                  progress=lambda d, t: progress_seen.append(d))  # fmt: skip
    t_exit = time.monotonic()
    assert "t" in killed
    assert code == 5  # EXIT_ROBOT_FAULT
    assert t_exit - killed["t"] < 2.0
    assert not [p for p in procs[0].pids() if _alive(p)]
    err = capfd.readouterr().err
    assert "robot 2 did not answer" in err
    run = load_run(tmp_path / "run")
    assert run.metrics["completed"] is False and 2 <= run.K and run.t[-1] < 100.0
    assert "robot 2" in run.metrics["runtime"]["fault"]


def _rt_allowed() -> bool:
    from coopmanip.errors import CoopmanipError
    from coopmanip.runtime.priority import check_realtime

    try:
        check_realtime(1)
    except CoopmanipError:
        return False
    return True


def _policies(pid: int) -> list[tuple[int, int]]:
    """(policy, real-time priority) of every thread of ``pid`` (``/proc``: fields 41, 40)."""
    out = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()  # fields[0] is field 3
        out.append((int(fields[38]), int(fields[37])))
    return out


def test_realtime_100hz_counts_every_tick_misses_and_ages(tmp_path):
    """5 s at 100 Hz: paced by the wall clock, so long in wall time but light on CPU.
    Where this process may use real-time scheduling, with ``rt_priority=1``: every thread
    of every node is seen under SCHED_FIFO 1 during the run (read from ``/proc``)."""
    over = ['controller.type="partial"', 'controller.twist_source="sensors"', "dt=0.01",
            "duration=5", "network.latency=1"]  # fmt: skip
    rt_priority = 1 if _rt_allowed() else None
    fifo_seen: dict[int, bool] = {}
    done = threading.Event()

    def watch(procs: Launch) -> None:
        pids = procs.pids()
        fifo_seen.update({p: False for p in pids})
        while not done.wait(0.2):
            for p in pids:
                try:
                    pol = _policies(p)
                except (OSError, IndexError):  # ended meanwhile
                    continue
                if pol and all(x == (os.SCHED_FIFO, 1) for x in pol):
                    fifo_seen[p] = True

    def on_start(procs: Launch) -> None:
        threading.Thread(target=watch, args=(procs,), daemon=True).start()

    try:
        code = _launch(over, tmp_path / "run", mode="realtime", rate=100.0,
                       rt_priority=rt_priority, watch=on_start)  # fmt: skip
    finally:
        done.set()
    assert code == 0
    rt = load_run(tmp_path / "run").metrics["runtime"]
    assert rt["mode"] == "realtime" and rt["rate_hz"] == 100.0
    assert rt["ticks"] == 501
    assert 4.95 < rt["wall_seconds"] < 8.0  # paced by the wall clock (500 periods of 10 ms)
    for r in rt["robots"]:
        assert r["on_time"] + r["missed"] == 501  # every tick accounted for
        assert r["msg_age_rounds_median"] >= 1  # latency 1 round at least
        assert r["response_ms_median"] is not None
    assert rt["missed_total"] == sum(r["missed"] for r in rt["robots"])
    if rt_priority is None:
        assert rt["scheduling"] == "SCHED_OTHER"
        assert not any(fifo_seen.values())
    else:
        assert rt["scheduling"] == "SCHED_FIFO 1"
        assert len(fifo_seen) == 5 and all(fifo_seen.values()), fifo_seen


def test_a_refused_rt_priority_is_one_line_before_any_process_starts(tmp_path, capsys, monkeypatch):
    from coopmanip.cli import main

    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    started = []
    monkeypatch.setattr("coopmanip.runtime.spawn.start_node", lambda *a, **k: started.append(a))
    out = tmp_path / "run"
    assert main(["launch", "paper-n4", "--out", str(out), "-q", "--rt-priority", "20"]) == 2
    err = capsys.readouterr().err
    assert "--rt-priority 20" in err and "SCHED_FIFO" in err and "ulimit -r" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not started and not out.exists()
    with pytest.raises(SystemExit) as exc:  # (argparse) out of range
        main(["launch", "paper-n4", "--out", str(out), "--rt-priority", "100"])
    assert exc.value.code == 2 and not out.exists()
    assert "--rt-priority: expected an integer 1..99, got '100'" in capsys.readouterr().err


def test_sigterm_to_the_launcher_writes_the_partial_run_and_stops_every_child(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "coopmanip.cli", "launch", "paper-n4", "--out", str(out),
           "--set", 'controller.type="partial"', "--set", "dt=0.01", "--set", "duration=600",
           "--no-plots", "--connect-timeout", "120"]  # fmt: skip
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    children: set[int] = set()
    try:
        assert p.stderr is not None
        for line in p.stderr:  # the world logs when the run starts
            for task in os.listdir(f"/proc/{p.pid}/task"):
                with open(f"/proc/{p.pid}/task/{task}/children") as f:
                    children.update(int(c) for c in f.read().split())
            if "robots ready" in line:
                break
        time.sleep(0.5)
        p.send_signal(signal.SIGTERM)
        code = p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert code == 130
    assert len(children) == 5 and not [c for c in children if _alive(c)]
    run = load_run(out)
    assert run.metrics["completed"] is False and run.K >= 2


def test_launch_refuses_a_non_empty_run_directory_before_starting_anything(tmp_path, capsys):
    from coopmanip.cli import main

    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("a week of results")
    assert main(["launch", "paper-n4", "--out", str(out), "-q"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]


@pytest.mark.parametrize("fork", [True, False])
@pytest.mark.parametrize("cold", [True, False])
def test_on_a_cold_cache_the_launcher_compiles_once_before_starting_any_node(
    tmp_path, monkeypatch, cold, fork
):
    """Every node would otherwise compile the same kernels at once (measured: a cold
    `launch paper-n4` took 104 s of wall and 185 s of CPU on 2 cores). Nodes forked from
    the launcher get its loaded kernels, so it loads them also on a warm cache; executed
    nodes load their own."""
    import io
    import subprocess
    import sys

    import coopmanip._jit as jit
    import coopmanip.runtime.common as common
    import coopmanip.runtime.spawn as spawn

    events: list[str] = []
    monkeypatch.setattr(jit, "is_cached", lambda kernel: not cold)
    monkeypatch.setattr(common, "warm_kernels", lambda spec: events.append(f"warm n={spec.n}"))
    monkeypatch.setattr(spawn, "preload", lambda spec: events.append(f"preload n={spec.n}"))

    class Started(Exception):
        pass

    class Helper:
        def terminate(self):
            events.append("helper stopped")

        def wait(self):
            pass

    def popen(args, **kw):
        if "compile_estimator_kernels" in args[-1]:
            events.append("helper")
            return Helper()
        assert args[:4] == [sys.executable, "-m", "coopmanip.cli", "world"]
        events.append("process")
        raise Started

    def os_fork():
        events.append("process")
        raise Started

    monkeypatch.setattr(subprocess, "Popen", popen)
    monkeypatch.setattr(os, "fork", os_fork)
    err = io.StringIO()
    with pytest.raises(Started):
        launch("paper-n4", ['controller.type="partial"'], str(tmp_path / "run"), n=4, err=err,
               fork=fork)  # fmt: skip
    load = ["preload n=4"] if fork else (["warm n=4"] if cold else [])
    assert events == (["helper", *load, "helper stopped"] if cold else load) + ["process"]
    assert ("compiling the kernels once" in err.getvalue()) == cold


def test_nodes_are_forked_only_from_a_process_without_a_zenoh_session(monkeypatch):
    """A forked node's session waits forever for the parent's Zenoh runtime threads, which
    a fork does not copy (measured: such a launch hung), so after a session the nodes are
    executed afresh. A fresh process: this one may have opened sessions in other tests."""
    import subprocess
    import sys

    import coopmanip.runtime.spawn as spawn
    import coopmanip.runtime.transport as transport

    code = (
        "from coopmanip.runtime import spawn; import zenoh\n"
        "print(spawn.fork_is_safe())\n"
        "c = zenoh.Config(); c.insert_json5('scouting/multicast/enabled', 'false')\n"
        "c.insert_json5('listen/endpoints', '[\"tcp/127.0.0.1:0\"]')\n"
        "zenoh.open(c).close(); print(spawn.fork_is_safe())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert out.stdout.split() == ["True", "False"], out.stderr
    # a session opened through the runtime's own transport is recorded
    monkeypatch.setattr(spawn, "_thread_names", lambda: ["python"])
    monkeypatch.setattr(transport, "SESSION_OPENED", False)
    assert spawn.fork_is_safe() == spawn.CAN_FORK
    monkeypatch.setattr(transport, "SESSION_OPENED", True)
    assert not spawn.fork_is_safe()
