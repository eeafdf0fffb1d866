"""Networked runtime benchmark (issue 9): the team as one process per robot over Zenoh.

- lock-step ticks per second, n = 4 and n = 10 (``coopmanip launch``, estimator on,
  dt = 0.01 s; the rate is the world's ticks over the run's wall time, startup excluded);
- real time at 100 Hz, n = 10: missed deadlines (fraction of robot-ticks) over 60 s;
- per-message latency on loopback: half the round trip of a 300-byte packet (the size of
  an estimator message) world -> robot -> world through the same Transport and wire code,
  median and p99 over 5000 round trips;
- the transport's floor: the same processes and packets as a lock-step paper-n10 tick
  (world router, 10 peer robots on a line graph linked to their neighbours), doing nothing
  but the Zenoh traffic of each tick: ticks/s and CPU per tick of all processes;
- start-up: a launch of 11 ticks with the nodes forked from the launcher (the default on
  Linux) and executed afresh, wall and CPU of all processes (this process has the kernels
  loaded already, as a ``coopmanip launch`` process has after its first 1-2 s);
- scheduling (where this process may use ``SCHED_FIFO``): lock-step paper-n10 ticks/s
  under the ordinary scheduler and with ``--rt-priority 10``, alternated; real time at
  100 Hz with it; and both again with two busy processes beside the nodes (other jobs on
  the machine).

Run: ``.venv/bin/python benchmarks/bench_runtime.py [--quick]`` (quick: 10 s of real time,
shorter lock-step runs).
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _util import save  # noqa: I001
from coopmanip.errors import EXIT_ESTIMATION_FAILED, CoopmanipError
from coopmanip.runtime import spawn, wire
from coopmanip.runtime.common import warm_kernels
from coopmanip.runtime.launcher import free_port, launch
from coopmanip.runtime.priority import check_realtime
from coopmanip.runtime.transport import Transport
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario

ECHO = """
import sys, time
sys.setswitchinterval(1e-4)  # as the node processes do
from coopmanip.runtime.transport import Transport
t = Transport("peer", listen=[sys.argv[2]], connect=[sys.argv[1]])
t.subscribe("bench/ping")
t.publisher("bench/pong")
while (item := t.get(time.monotonic() + 5.0)) is not None:
    t.put("bench/pong", item[1])
t.close()
"""


def latency(n_msgs: int = 5000) -> dict:
    sys.setswitchinterval(1e-4)  # as the node processes do
    ep = f"tcp/127.0.0.1:{free_port()}"
    tr = Transport("router", listen=[ep])
    child = subprocess.Popen([sys.executable, "-c", ECHO, ep, f"tcp/127.0.0.1:{free_port()}"])
    try:
        tr.subscribe("bench/pong")
        payload = np.zeros(35)  # 44 + 280 bytes
        while True:  # until the echo is connected and matched
            tr.put("bench/ping", wire.encode(wire.K_MSG, 1, 2, 0, -1, payload))
            if tr.get(time.monotonic() + 0.1) is not None:
                break
        while tr.get(time.monotonic() + 0.2) is not None:
            pass
        rtt = np.empty(n_msgs)
        for k in range(n_msgs):
            t0 = time.perf_counter()
            tr.put("bench/ping", wire.encode(wire.K_MSG, 1, 2, 0, k, payload))
            item = tr.get(time.monotonic() + 1.0)
            rtt[k] = time.perf_counter() - t0
            if item is None or wire.decode(item[1]).tick != k:
                raise RuntimeError("echo lost a packet")
    finally:
        child.kill()
        child.wait()
        tr.close()
    one_way = rtt / 2 * 1e6
    return {
        "messages": n_msgs,
        "one_way_us_median": float(np.median(one_way)),
        "one_way_us_p99": float(np.quantile(one_way, 0.99)),
        "rtt_us_median": float(np.median(rtt) * 1e6),
    }


FLOOR_ROBOT = """
import json, sys, time
sys.setswitchinterval(1e-4)
from coopmanip.runtime.transport import Transport
i, n, world, eps = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], json.loads(sys.argv[4])
nb = [j for j in (i - 1, i + 1) if 0 <= j < n]
t = Transport("peer", listen=[eps[i]], connect=[world] + [eps[j] for j in nb if j < i])
for key in [f"floor/{i}/s"] + [f"floor/{j}/m" for j in nb]:
    t.subscribe(key)
pm, pw = t.publisher(f"floor/{i}/m"), t.publisher(f"floor/{i}/w")
msg, wrench = bytes(44 + 8 * 54), bytes(44 + 8 * 20)  # an estimator message; a wrench
heard = set()
while True:  # hello + probe until the world's first tick
    pw.put(b"h")
    pm.put(b"p")
    if t.recv_bytes(f"floor/{i}/s", time.monotonic() + 0.05) is not None:
        break
k = 0
while True:
    if k:
        data = t.recv_bytes(f"floor/{i}/s", time.monotonic() + 10.0)
        if data is None or data == b"stop":
            break
    for j in nb:  # the neighbours' messages of the previous tick (latency 1)
        while k and len(t.recv_bytes(f"floor/{j}/m", time.monotonic() + 10.0) or b"") < 100:
            pass
    pm.put(msg)
    pw.put(wrench)
    k += 1
t.close()
"""


def _proc_cpu(pid: int) -> float:
    """CPU seconds (user + system, every thread) of a running process (Linux /proc)."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def floor(n: int = 10, ticks: int = 2000) -> dict:
    """The transport's floor for a lock-step tick of n robots (see the module docstring):
    no robot_step, no physics, no logging; world sensor packet of 44 + 8 x 30 bytes."""
    import json as _json

    sys.setswitchinterval(1e-4)
    ep = f"tcp/127.0.0.1:{free_port()}"
    eps = [f"tcp/127.0.0.1:{free_port()}" for _ in range(n)]
    tr = Transport("router", listen=[ep])
    tr.subscribe("floor/*/w")
    pubs = [tr.publisher(f"floor/{i}/s") for i in range(n)]
    kids = [
        subprocess.Popen(
            [sys.executable, "-c", FLOOR_ROBOT, str(i), str(n), ep, _json.dumps(eps)]
        )  # fmt: skip
        for i in range(n)
    ]
    try:
        seen: set[str] = set()
        end = time.monotonic() + 120.0
        while len(seen) < n:  # every robot's hello
            item = tr.get(end)
            if item is None:
                raise RuntimeError("floor: robots did not connect")
            seen.add(item[0])
        time.sleep(1.0)  # every neighbour link up (probes flowing)
        body = bytes(44 + 8 * 30)

        def tick() -> None:
            for p in pubs:
                p.put(body)
            got = 0
            while got < n:
                item = tr.get(time.monotonic() + 10.0)
                if item is None:
                    raise RuntimeError("floor: a robot stopped answering")
                got += len(item[1]) > 100

        for _ in range(50):
            tick()
        cpu0 = time.process_time() + sum(_proc_cpu(p.pid) for p in kids)
        t0 = time.perf_counter()
        for _ in range(ticks):
            tick()
        wall = time.perf_counter() - t0
        cpu = time.process_time() + sum(_proc_cpu(p.pid) for p in kids) - cpu0
        for p in pubs:
            p.put(b"stop")
        for p in kids:
            p.wait(timeout=10)
    finally:
        for p in kids:
            if p.poll() is None:
                p.kill()
                p.wait()
        tr.close()
    return {"n": n, "ticks": ticks, "ticks_per_second": ticks / wall,
            "cpu_ms_per_tick": cpu / ticks * 1e3}  # fmt: skip


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


#: launches of this process that ended with the estimation failed (status 3), of all
LAUNCHES = {"estimation_failed": 0, "all": 0}


@contextlib.contextmanager
def _stderr_into(path: str):
    """File descriptor 2 of this process, and so of the processes it starts, into the
    file ``path`` for the block."""
    sys.stderr.flush()
    saved = os.dup(2)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)


def run_launch(
    preset: str,
    over: list[str],
    mode: str = "lockstep",
    fork: bool | None = None,
    rt_priority: int | None = None,
) -> dict:
    """One ``launch``; adds ``cpu_s`` (CPU seconds of every process it started, startup
    included) and ``launch_wall_s``. What the launch's processes print is kept back, and
    shown only if the launch raises or exits with a status other than 0 or 3 (then this
    raises). Status 3, the estimation failed, is what the compressed schedule of
    :func:`main` gives; what is measured here is the run's pace, which that does not
    change (counted in :data:`LAUNCHES`)."""
    with tempfile.TemporaryDirectory() as d:
        cpu0 = _children_cpu()
        t0 = time.perf_counter()
        n = load_scenario(preset, over).team.n
        code = None
        try:
            with _stderr_into(f"{d}/stderr"):
                code = launch(preset, over, f"{d}/run", n=n, mode=mode, rate=100.0,
                              quiet=True, plots=False, connect_timeout=300.0, fork=fork,
                              rt_priority=rt_priority)  # fmt: skip
        finally:
            if code not in (0, EXIT_ESTIMATION_FAILED):
                sys.stderr.write(Path(f"{d}/stderr").read_text(errors="replace"))
        wall = time.perf_counter() - t0
        if code not in (0, EXIT_ESTIMATION_FAILED):
            raise RuntimeError(f"launch {preset} exited with {code}")
        LAUNCHES["all"] += 1
        LAUNCHES["estimation_failed"] += int(code == EXIT_ESTIMATION_FAILED)
        rt = json.loads(Path(f"{d}/run/metrics.json").read_text())["runtime"]
    rt["launch_wall_s"] = wall
    rt["cpu_s"] = _children_cpu() - cpu0
    return rt


def startup(preset: str, over: list[str], repeat: int = 3) -> dict:
    """Wall and CPU seconds of a launch of 11 ticks with the nodes forked from the launcher
    and executed afresh (``runtime.spawn``), alternated, medians of ``repeat``; the
    launcher's own CPU (loading the kernels it hands to forked nodes) is included."""
    rows: dict[str, list[tuple[float, float]]] = {"fork": [], "exec": []}
    for _ in range(repeat):
        for name in ("fork", "exec") if spawn.CAN_FORK else ("exec",):
            cpu0 = _children_cpu() + time.process_time()
            rt = run_launch(preset, [*over, "duration=0.1"], fork=name == "fork")
            cpu = _children_cpu() + time.process_time() - cpu0
            rows[name].append((rt["launch_wall_s"], cpu))
    return {
        f"{name}_{what}": float(np.median([r[i] for r in v]))
        for name, v in rows.items() if v
        for i, what in enumerate(("wall_s", "cpu_s"))
    }  # fmt: skip


def cpu_per_tick(preset: str, over: list[str], dur: float) -> dict:
    """CPU seconds per tick of all the launched processes (world + robots), from two
    launches that differ only in duration (the difference removes start-up). This does not
    depend on what else the machine runs; ``2 / cpu_per_tick`` bounds the ticks/s two idle
    cores could sustain."""
    short = run_launch(preset, [*over, "duration=0.05"])
    long = run_launch(preset, [*over, f"duration={dur}"])
    per = (long["cpu_s"] - short["cpu_s"]) / (long["ticks"] - short["ticks"])
    return {
        "cpu_ms_per_tick": per * 1e3,
        "bound_ticks_per_second_2_cores": 2.0 / per,
        "ticks_per_second_measured": long["ticks_per_second"],
        "ticks": long["ticks"],
        "startup_cpu_s": short["cpu_s"],
    }


#: the real-time priority the scheduling comparison gives every node
RT_PRIORITY = 10
BUSY = "import time\nend = time.time() + {s}\nwhile time.time() < end:\n    pass\n"


def _realtime_row(rt: dict) -> dict:
    resp = [r["response_ms_p99"] for r in rt["robots"]]
    return {
        **{
            k: rt[k]
            for k in ("ticks", "wall_seconds", "missed_total", "missed_fraction", "world_overruns")
        },  # fmt: skip
        "response_ms_median": float(np.median([r["response_ms_median"] for r in rt["robots"]])),
        "response_ms_p99_max": float(max(resp)),
        "late_total": int(sum(r["late"] for r in rt["robots"])),
        "scheduling": rt.get("scheduling"),
    }


def scheduling(est: list[str], pairs: int, rt_dur: float, busy: int = 0) -> dict | None:
    """Lock-step paper-n10 (1001 ticks) ticks/s under the ordinary scheduler and with
    every node under SCHED_FIFO (``--rt-priority``), ``pairs`` alternated pairs, then real
    time paper-n10 at 100 Hz for ``rt_dur`` s (SCHED_FIFO; with ``busy`` the ordinary
    scheduler too), with ``busy`` spinning processes beside them. None where this process
    may not use SCHED_FIFO."""
    try:
        check_realtime(RT_PRIORITY)
    except CoopmanipError:
        return None
    total = pairs * 12.0 + rt_dur * (2 if busy else 1) + 60.0
    spin = [subprocess.Popen([sys.executable, "-c", BUSY.format(s=total)]) for _ in range(busy)]
    try:
        rows: dict[str, list[float]] = {"plain": [], "fifo": []}
        for _ in range(pairs):
            for name, prio in (("plain", None), ("fifo", RT_PRIORITY)):
                rt = run_launch("paper-n10", [*est, "duration=10"], rt_priority=prio)
                rows[name].append(rt["ticks_per_second"])
        rt_over = [*est, f"duration={rt_dur}", 'controller.type="robust"']
        out: dict = {"busy": busy, "lockstep_ticks_per_second": rows}
        out["realtime_fifo"] = _realtime_row(
            run_launch("paper-n10", rt_over, mode="realtime", rt_priority=RT_PRIORITY)
        )
        if busy:
            out["realtime_plain"] = _realtime_row(run_launch("paper-n10", rt_over, "realtime"))
        out["load_avg_1min_end"] = os.getloadavg()[0]
        return out
    finally:
        for p in spin:
            p.kill()
            p.wait()


def main(quick: bool = False) -> dict:
    est = ["dt=0.01", "estimator.t1=1.0", "estimator.window=0.1", "estimator.t2=1.5",
           "estimator.t3=1.8", "estimator.t4=2.05"]  # fmt: skip
    warm_kernels(build_spec(load_scenario("paper-n10", est + ["duration=1"])))
    LAUNCHES.update(estimation_failed=0, all=0)  # (this call's launches)
    out: dict = {"load_avg_1min_start": os.getloadavg()[0]}
    # the launches first: their nodes are forked only from a process that has not opened
    # a Zenoh session (runtime.spawn.fork_is_safe), and latency() and floor() open
    # sessions here; executed nodes' start-up CPU (seconds, varying) would also swamp
    # cpu_per_tick's difference of two launches
    for preset in ("paper-n4", "paper-n10"):
        out[f"startup_{preset}"] = startup(preset, est, 2 if quick else 3)
    dur = 3.0 if quick else 10.0
    for preset in ("paper-n4", "paper-n10"):
        out[f"lockstep_{preset}"] = cpu_per_tick(preset, est, dur)
    rt_dur = 10.0 if quick else 60.0
    rt = run_launch(
        "paper-n10", [*est, f"duration={rt_dur}", 'controller.type="robust"'], mode="realtime"
    )
    out["realtime_paper-n10"] = _realtime_row(rt)
    out["scheduling"] = scheduling(est, 2 if quick else 3, rt_dur)
    out["scheduling_busy"] = scheduling(est, 1 if quick else 2, 10.0 if quick else 20.0, busy=2)
    out["latency"] = latency(2000 if quick else 5000)
    out["floor_n10"] = floor(10, 1000 if quick else 2000)
    out["launches"] = dict(LAUNCHES)
    out["load_avg_1min_end"] = os.getloadavg()[0]
    save("runtime_quick" if quick else "runtime", out)
    return out


def report(out: dict) -> str:
    lat = out["latency"]
    lines = [
        "| measurement | value | target |",
        "|---|---|---|",
        f"| one-way latency, 300-byte packet, median | {lat['one_way_us_median']:.0f} us | |",
        f"| one-way latency, p99 | {lat['one_way_us_p99']:.0f} us | |",
    ]
    fl = out["floor_n10"]
    lines.append(
        f"| transport floor, n = 10 ({fl['ticks']} ticks, no computation): ticks/s / CPU "
        f"per tick | {fl['ticks_per_second']:.0f} / {fl['cpu_ms_per_tick']:.2f} ms | |"
    )
    for preset in ("paper-n4", "paper-n10"):
        r = out[f"lockstep_{preset}"]
        target = ">= 500" if preset == "paper-n10" else ""
        miss = " (MISS)" if preset == "paper-n10" and r["ticks_per_second_measured"] < 500 else ""
        lines.append(
            f"| lock-step {preset}: ticks/s measured ({r['ticks']} ticks) | "
            f"{r['ticks_per_second_measured']:.0f}{miss} | {target} |"
        )
        lines.append(
            f"| lock-step {preset}: CPU per tick, all processes / 2 cores' worth | "
            f"{r['cpu_ms_per_tick']:.2f} ms / {r['bound_ticks_per_second_2_cores']:.0f} "
            "ticks/s | |"
        )
    for preset in ("paper-n4", "paper-n10"):
        su = out[f"startup_{preset}"]
        if "fork_wall_s" in su:
            lines.append(
                f"| launch {preset}, 11 ticks: wall / CPU, nodes forked vs executed | "
                f"{su['fork_wall_s']:.2f} / {su['fork_cpu_s']:.2f} s vs {su['exec_wall_s']:.2f}"
                f" / {su['exec_cpu_s']:.2f} s | |"
            )
    rt = out["realtime_paper-n10"]
    miss = " (MISS)" if rt["missed_fraction"] >= 1e-3 else ""
    lines.append(
        f"| real time paper-n10 at 100 Hz, {rt['ticks']} ticks: missed deadlines | "
        f"{100 * rt['missed_fraction']:.3f} % ({rt['missed_total']}){miss} | < 0.1 % |"
    )
    lines.append(
        f"| real time: robot response median / worst p99 | {rt['response_ms_median']:.2f} / "
        f"{rt['response_ms_p99_max']:.2f} ms | < 8 ms (budget) |"
    )
    for key, what in (("scheduling", "quiet"), ("scheduling_busy", "2 busy processes beside")):
        sc = out.get(key)
        if sc is None:
            lines.append(f"| scheduling ({what}) | not measured: SCHED_FIFO refused | |")
            continue
        ls = sc["lockstep_ticks_per_second"]
        lines.append(
            f"| lock-step paper-n10 ({what}): ticks/s, ordinary / SCHED_FIFO {RT_PRIORITY}, "
            f"alternated | {' '.join(f'{x:.0f}' for x in ls['plain'])} / "
            f"{' '.join(f'{x:.0f}' for x in ls['fifo'])} | >= 500 |"
        )
        for name in ("realtime_plain", "realtime_fifo"):
            if name in sc:
                r = sc[name]
                lines.append(
                    f"| real time paper-n10 ({what}), {r['scheduling']}, {r['ticks']} ticks: "
                    f"missed / response median, worst p99 | {100 * r['missed_fraction']:.3f} % "
                    f"({r['missed_total']}) / {r['response_ms_median']:.2f}, "
                    f"{r['response_ms_p99_max']:.2f} ms | < 0.1 % |"
                )
    if "launches" in out:
        lo = out["launches"]
        lines.append(
            f"\n{lo['estimation_failed']} of the {lo['all']} launches ended with the estimation "
            "failed (exit status 3), as expected: the schedule is compressed to a few seconds, "
            "too short for Step 1; the rate of the runs is what is measured"
        )
    lines.append(
        f"\nload average (1 min) {out['load_avg_1min_start']:.1f} at the start, "
        f"{out['load_avg_1min_end']:.1f} at the end (2 CPUs)"
    )
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(main(quick="--quick" in sys.argv)))
