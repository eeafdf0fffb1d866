"""Core engine benchmarks: paper-n10 with the partial controller and with the full
pipeline (estimator + consensus + robust law), each against the *floor* (a minimal compiled
loop doing only the load dynamics and the Prop. III.1 force of the same scenario), numpy and
solve_ivp baselines, per-robot-step scaling on a ring and CLI cold start. The runs draw
their next block of random numbers on a thread where a CPU is spare (``sim.draws``); the
rows "on the run's thread" are the same runs on one CPU, like the floor, and the rows "the
random draws alone" time only those draws (the second CPU's share of a run: a run with the
draws on their thread takes at least as long).

Run: ``make bench`` (or ``.venv/bin/python benchmarks/bench_core.py``).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from _util import median_time, save  # noqa: I001
from coopmanip._jit import njit
from coopmanip.control.partial import partial_force, tracking_input
from coopmanip.model.geometry import anchored_cos_sin, new_anchors
from coopmanip.model.load import load_step
from coopmanip.robot import layout as L
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import EngineRun, simulate
from coopmanip.sim.reference import eval_reference, reference_anchors
from coopmanip.sim.team_threads import team_threads


@njit
def _floor_loop(
    q, rb, z_b, zc_b, m, J, S, kv, kw, dt, n_steps, substeps, terms, tt, tx, task, u, wrench,
    ref_anchors, anchors, load_anchors,
):  # fmt: skip
    """The floor: per step the task ``x^d(t_k)``, every robot's eq. (3) force from the exact
    load state (the attitude's cosine and sine from an anchor, as the engine's sensors get
    them), and the zero-order-hold load step; no sensors, noise, messages, records or
    logs. ``anchors``, ``load_anchors``: the floor's own and the physics' (3,)."""
    n = rb.shape[0]
    for k in range(n_steps):
        eval_reference(terms, tt, tx, k * dt, task, ref_anchors)
        tracking_input(task, q[3], q[4], q[5], kv, kw, u)
        c, s = anchored_cos_sin(anchors, 0, q[2])
        zcx = c * zc_b[0] - s * zc_b[1]
        zcy = s * zc_b[0] + c * zc_b[1]
        for i in range(n):
            zix = c * z_b[i, 0] - s * z_b[i, 1]
            ziy = s * z_b[i, 0] + c * z_b[i, 1]
            partial_force(n, m, J, S, zix, ziy, zcx, zcy, u, wrench[i])
        load_step(q, rb, wrench, m, J, dt, substeps, load_anchors)
    return q


def floor_run(spec, n_steps: int | None = None) -> np.ndarray:
    """Run the floor loop for ``spec`` (its load, gains, reference, dt); returns the final
    load state. ``n_steps`` defaults to the spec's."""
    ld = spec.load
    rb = np.ascontiguousarray(ld.contacts_body, dtype=np.float64)
    terms, tt, tx = spec.reference.to_arrays()
    kv = float(spec.cfg[0, L.C_KV])
    kw = float(spec.cfg[0, L.C_KW])
    return _floor_loop(
        np.array(spec.q0, dtype=np.float64), rb, np.ascontiguousarray(ld.z_body),
        np.ascontiguousarray(ld.z_C_body), float(ld.mass), float(ld.inertia), float(ld.S),
        kv, kw, float(spec.dt), int(spec.n_steps if n_steps is None else n_steps),
        int(spec.substeps), terms, tt, tx, np.zeros(6), np.zeros(3), np.zeros((ld.n, 3)),
        reference_anchors(terms), new_anchors(1), new_anchors(1),
    )  # fmt: skip


def draws_of(spec):
    """A callable that makes the random draws of a whole run of ``spec`` alone, as the
    engine makes them (``EngineRun._fill``, block by block, on the calling thread): the
    sensor noise of every step (and the packet-loss uniforms, when there is loss). What
    the run's second CPU spends, at best beside the loop."""
    run = EngineRun(spec)
    b = run._block_steps()
    noise = np.zeros((b, spec.n, 2))
    loss = np.ones((b, max(len(run.indices), 1)))
    blocks = -(-(spec.n_steps + 1) // b)

    def draw() -> None:
        for _ in range(blocks):
            run._fill(noise, loss)

    return draw


def paper_spec(duration: float = 200.0, n: int | None = None, graph: str | None = None):
    over = [f"duration={duration}", "dt=0.001", 'controller.type="partial"']
    if n is not None:
        over.append(f"team.n={n}")
    if graph is not None:
        over.append(f'graph.kind="{graph}"')
    return build_spec(load_scenario("paper-n10", over))


def numpy_loop(spec, n_steps: int) -> np.ndarray:
    """The same sampled closed loop as a plain per-step numpy loop (the baseline)."""
    ld = spec.load
    rb = ld.contacts_body
    n = ld.n
    m, J = ld.mass, ld.inertia
    z_b = rb - rb.mean(0)
    zc_b = rb.mean(0)
    S = float(np.sum(z_b**2))
    kv, kw = 5.0, 5.0
    q = spec.q0.astype(float).copy()
    ref = spec.reference
    rng = np.random.default_rng(0)
    dt = spec.dt
    for k in range(n_steps):
        t = k * dt
        c, s = np.cos(q[2]), np.sin(q[2])
        R = np.array([[c, -s], [s, c]])
        r = rb @ R.T
        v_meas = q[3:5] + q[5] * np.stack([-r[:, 1], r[:, 0]], 1)
        v_meas = v_meas + spec.sigma * rng.standard_normal((n, 2))
        x, xd = ref.evaluate(t)
        u_c = xd[:2] + kv * (x[:2] - q[3:5])
        u_w = xd[2] + kw * (x[2] - q[5])
        z = z_b @ R.T
        zc = R @ zc_b
        zcp = np.array([-zc[1], zc[0]])
        coef = (J * u_w - m * zcp @ u_c) / S
        f = m / n * u_c + coef * np.stack([-z[:, 1], z[:, 0]], 1)
        F = f.sum(0)
        tau = np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0])
        q[0:2] += q[3:5] * dt + 0.5 * F / m * dt**2
        q[3:5] += F / m * dt
        # same RK4 on the rotation
        a = np.sum(rb[:, 0] * f[:, 1] - rb[:, 1] * f[:, 0])
        b = np.sum(rb[:, 0] * f[:, 0] + rb[:, 1] * f[:, 1])

        def acc(th, a=a, b=b):
            return (a * np.cos(th) - b * np.sin(th)) / J

        th, om = q[2], q[5]
        k1t, k1w = om, acc(th)
        k2t, k2w = om + 0.5 * dt * k1w, acc(th + 0.5 * dt * k1t)
        k3t, k3w = om + 0.5 * dt * k2w, acc(th + 0.5 * dt * k2t)
        k4t, k4w = om + dt * k3w, acc(th + dt * k3t)
        q[2] = th + dt * (k1t + 2 * k2t + 2 * k3t + k4t) / 6
        q[5] = om + dt * (k1w + 2 * k2w + 2 * k3w + k4w) / 6
        del tau, v_meas
    return q


def scipy_ivp(spec, duration: float):
    """solve_ivp on the continuous closed loop, max_step = dt (the controller is sampled)."""
    ld = spec.load
    rb = ld.contacts_body
    n, m, J = ld.n, ld.mass, ld.inertia
    z_b = rb - rb.mean(0)
    zc_b = rb.mean(0)
    S = float(np.sum(z_b**2))
    ref = spec.reference

    def rhs(t, y):
        c, s = np.cos(y[2]), np.sin(y[2])
        R = np.array([[c, -s], [s, c]])
        x, xd = ref.evaluate(t)
        u_c = xd[:2] + 5.0 * (x[:2] - y[3:5])
        u_w = xd[2] + 5.0 * (x[2] - y[5])
        z = z_b @ R.T
        zc = R @ zc_b
        coef = (J * u_w - m * (-zc[1] * u_c[0] + zc[0] * u_c[1])) / S
        f = m / n * u_c + coef * np.stack([-z[:, 1], z[:, 0]], 1)
        r = rb @ R.T
        tau = np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0])
        F = f.sum(0)
        return [y[3], y[4], y[5], F[0] / m, F[1] / m, tau / J]

    return solve_ivp(rhs, (0, duration), spec.q0, max_step=spec.dt, rtol=1e-6, atol=1e-9)


def interleaved(fns: dict, repeat: int) -> dict:
    """Median/min/max seconds of each callable, run alternately (one warm-up call each), so
    a change in machine load hits every figure alike."""
    for f in fns.values():
        f()
    times: dict = {k: [] for k in fns}
    for _ in range(repeat):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {
        k: {"median_s": float(np.median(v)), "min_s": min(v), "max_s": max(v), "repeat": repeat}
        for k, v in times.items()
    }


def full_spec(duration: float = 200.0, n: int | None = None, graph: str | None = None):
    """The preset as is: estimator + consensus, then the robust law (the two-phase run)."""
    over = [f"duration={duration}"]
    if n is not None:
        over.append(f"team.n={n}")
    if graph is not None:
        over.append(f'graph.kind="{graph}"')
    return build_spec(load_scenario("paper-n10", over))


def one_cpu(spec):
    """``simulate(spec)`` with the random draws on the run's own thread
    (``sim.draws.no_thread``): the run on one CPU, like the floor."""
    from coopmanip.sim.draws import no_thread

    with no_thread():
        return simulate(spec)


def robots_on(threads: int, spec):
    """``simulate(spec)`` with the robots' steps on ``threads`` threads
    (``COOPMANIP_TEAM_THREADS``), the random draws on a thread of their own."""
    old = os.environ.get("COOPMANIP_TEAM_THREADS")
    os.environ["COOPMANIP_TEAM_THREADS"] = str(threads)
    try:
        return simulate(spec)
    finally:
        if old is None:
            del os.environ["COOPMANIP_TEAM_THREADS"]
        else:
            os.environ["COOPMANIP_TEAM_THREADS"] = old


def team_thread_rows(rep: int) -> dict:
    """The full pipeline of large ring teams (Step 1, 0.2 s) with the robots' steps on
    several threads (``sim.team_threads``: its default number, and at least 2) against
    one thread, alternated."""
    rows = {}
    for n in (4096, 10000):
        sf = dataclasses.replace(full_spec(0.2, n=n, graph="ring"), log_every=20)
        k = max(2, team_threads(n, estimator=True, draw_thread=True))
        t = interleaved(
            {"threads": lambda sf=sf, k=k: robots_on(k, sf), "one": lambda sf=sf: robots_on(1, sf)},
            rep,
        )
        rows[str(n)] = {
            "threads": k,
            "median_s_threads": t["threads"]["median_s"],
            "median_s_one_thread": t["one"]["median_s"],
            "ratio": t["threads"]["median_s"] / t["one"]["median_s"],
        }
    return rows


def main(quick: bool = False) -> dict:
    rep = 3 if quick else 5
    out: dict = {}
    spec = paper_spec(200.0)
    two = full_spec(200.0)
    t = interleaved(
        {
            "floor": lambda: floor_run(spec),
            "partial": lambda: simulate(spec),
            "partial_1cpu": lambda: one_cpu(spec),
            "full": lambda: simulate(two),
            "full_1cpu": lambda: one_cpu(two),
            "draws": draws_of(spec),
        },
        rep,
    )
    r = t["partial"]
    r["realtime_factor"] = 200.0 / r["median_s"]
    out["floor_n10_200s"] = t["floor"]
    out["paper_n10_partial_200s"] = r
    out["paper_n10_full_200s"] = t["full"]
    out["partial_over_floor"] = r["median_s"] / t["floor"]["median_s"]
    out["full_over_floor"] = t["full"]["median_s"] / t["floor"]["median_s"]
    for k in ("partial_1cpu", "full_1cpu", "draws"):  # (the draws on the run's thread)
        out[f"paper_n10_{k}_200s"] = t[k]
        out[f"{k}_over_floor"] = t[k]["median_s"] / t["floor"]["median_s"]

    short = 2.0 if quick else 5.0
    steps = int(short / spec.dt)
    rn = median_time(lambda: numpy_loop(spec, steps), repeat=3, warmup=0)
    rn["horizon_s"] = short
    rn["per_sim_second_s"] = rn["median_s"] / short
    out["numpy_loop"] = rn
    ivp_h = 1.0 if quick else 2.0
    ri = median_time(lambda: scipy_ivp(spec, ivp_h), repeat=3, warmup=0)
    ri["horizon_s"] = ivp_h
    ri["per_sim_second_s"] = ri["median_s"] / ivp_h
    out["scipy_solve_ivp"] = ri
    per_sim_s = r["median_s"] / 200.0
    out["speedup_vs_numpy"] = rn["per_sim_second_s"] / per_sim_s
    out["speedup_vs_solve_ivp"] = ri["per_sim_second_s"] / per_sim_s

    scaling = {}
    for n in (10, 100, 1000, 10000):
        steps_n = max(200, int(2_000_000 / n))
        dur = steps_n * 1e-3
        log_every = max(10, steps_n // 50)
        sp = dataclasses.replace(paper_spec(dur, n=n, graph="ring"), log_every=log_every)
        fns = {
            "floor": lambda sp=sp: floor_run(sp),
            "partial": lambda sp=sp: simulate(sp),
            "draws": draws_of(sp),
        }
        if n == 10000:  # the full pipeline over the same steps (Step 1 of the estimator)
            sf = dataclasses.replace(full_spec(dur, n=n, graph="ring"), log_every=log_every)
            fns["full"] = lambda sf=sf: simulate(sf)  # (its robots on threads: sim.team_threads)
            fns["full_1cpu"] = lambda sf=sf: one_cpu(sf)
            fns["partial_1cpu"] = lambda sp=sp: one_cpu(sp)
        tn = interleaved(fns, rep)
        rs = {"steps": steps_n}
        for k, v in tn.items():
            rs[k] = v
            rs[f"ns_per_robot_step_{k}"] = v["median_s"] / (steps_n * n) * 1e9
        rs["ns_per_robot_step"] = rs["ns_per_robot_step_partial"]
        rs["partial_over_floor"] = tn["partial"]["median_s"] / tn["floor"]["median_s"]
        rs["draws_over_floor"] = tn["draws"]["median_s"] / tn["floor"]["median_s"]
        if "partial_1cpu" in tn:
            rs["partial_1cpu_over_floor"] = tn["partial_1cpu"]["median_s"] / tn["floor"]["median_s"]
        if "full" in tn:
            rs["full_over_floor"] = tn["full"]["median_s"] / tn["floor"]["median_s"]
            rs["full_1cpu_over_floor"] = tn["full_1cpu"]["median_s"] / tn["floor"]["median_s"]
            rs["full_team_threads"] = team_threads(n, estimator=True, draw_thread=True)
        scaling[str(n)] = rs
    out["per_robot_step_ring"] = scaling
    out["team_threads_full"] = team_thread_rows(rep)

    with tempfile.TemporaryDirectory() as d:
        exe = Path(sys.executable).parent / "coopmanip"
        cmd = [str(exe), "run", "paper-n10", "--out", d, "-q", "--overwrite"]
        subprocess.run(cmd, check=True, env={**os.environ})  # warm the cache
        times = []
        times_np = []
        for _ in range(rep):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True)
            times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            subprocess.run(cmd + ["--no-plots"], check=True)
            times_np.append(time.perf_counter() - t0)
        out["cli_cold_start_cache_warm"] = {
            "median_s_with_plots": float(np.median(times)),
            "median_s_no_plots": float(np.median(times_np)),
            "command": " ".join(cmd[1:]),
        }
    save("core", out)
    return out


def _mark(value: float, target: float) -> str:
    return f"<= {target:g}x" + ("" if value <= target else " (missed)")


def report(out: dict) -> str:
    r = out["paper_n10_partial_200s"]
    fl = out["floor_n10_200s"]
    fu = out["paper_n10_full_200s"]
    po, fo = out["partial_over_floor"], out["full_over_floor"]
    lines = [
        "| benchmark | median | ratio to the floor | target |",
        "|---|---|---|---|",
        f"| floor: paper-n10 200 s @ 1 kHz, load dynamics + Prop. III.1 force only | "
        f"{fl['median_s'] * 1e3:.1f} ms | 1 | - |",
        f"| paper-n10, partial, 200 s @ 1 kHz, warm | {r['median_s'] * 1e3:.1f} ms "
        f"({r['realtime_factor']:.0f}x real time) | {po:.2f}x | {_mark(po, 2)} |",
        f"| paper-n10, full pipeline (estimator + consensus + robust law), 200 s | "
        f"{fu['median_s'] * 1e3:.1f} ms | {fo:.2f}x | {_mark(fo, 5)} |",
        f"| same two, the random draws on the run's thread (one CPU): partial / full | "
        f"{out['paper_n10_partial_1cpu_200s']['median_s'] * 1e3:.1f} / "
        f"{out['paper_n10_full_1cpu_200s']['median_s'] * 1e3:.1f} ms | "
        f"{out['partial_1cpu_over_floor']:.2f}x / {out['full_1cpu_over_floor']:.2f}x | - |",
        f"| paper-n10: the run's random draws alone (4M normals, the second CPU's share) | "
        f"{out['paper_n10_draws_200s']['median_s'] * 1e3:.1f} ms | "
        f"{out['draws_over_floor']:.2f}x | - |",
        f"| numpy per-step loop (same loop) | {out['numpy_loop']['per_sim_second_s']:.3f} s "
        f"per simulated s | - | - |",
        f"| scipy solve_ivp (max_step = dt) | {out['scipy_solve_ivp']['per_sim_second_s']:.3f} s"
        f" per simulated s | - | - |",
        f"| partial: speed-up vs numpy loop | {out['speedup_vs_numpy']:.0f}x | - | - |",
        f"| partial: speed-up vs solve_ivp | {out['speedup_vs_solve_ivp']:.0f}x | - | - |",
    ]
    for n, rs in out["per_robot_step_ring"].items():
        big = n == "10000"
        tgt = _mark(rs["partial_over_floor"], 3) if big else "-"
        lines.append(
            f"| per robot-step, ring, n = {n}: floor / partial | "
            f"{rs['ns_per_robot_step_floor']:.1f} / {rs['ns_per_robot_step_partial']:.1f} ns | "
            f"{rs['partial_over_floor']:.2f}x | {tgt} |"
        )
        lines.append(
            f"| per robot-step, ring, n = {n}: the random draws alone | "
            f"{rs['ns_per_robot_step_draws']:.1f} ns | {rs['draws_over_floor']:.2f}x | - |"
        )
        if "partial_1cpu_over_floor" in rs:
            lines.append(
                f"| per robot-step, ring, n = {n}: partial, the draws on the run's thread | "
                f"{rs['ns_per_robot_step_partial_1cpu']:.1f} ns | "
                f"{rs['partial_1cpu_over_floor']:.2f}x | - |"
            )
        if "full_over_floor" in rs:
            lines.append(
                f"| per robot-step, ring, n = {n}: full pipeline (estimator Step 1), robots on "
                f"{rs['full_team_threads']} thread(s) | "
                f"{rs['ns_per_robot_step_full']:.1f} ns | {rs['full_over_floor']:.2f}x | "
                f"{_mark(rs['full_over_floor'], 10)} |"
            )
            lines.append(
                f"| per robot-step, ring, n = {n}: full pipeline on one CPU | "
                f"{rs['ns_per_robot_step_full_1cpu']:.1f} ns | "
                f"{rs['full_1cpu_over_floor']:.2f}x | - |"
            )
    for n, row in out.get("team_threads_full", {}).items():
        lines.append(
            f"| full pipeline, ring, n = {n}, 0.2 s: robots on {row['threads']} thread(s) / "
            f"on one | {row['median_s_threads'] * 1e3:.0f} / "
            f"{row['median_s_one_thread'] * 1e3:.0f} ms | {row['ratio']:.2f}x of one | - |"
        )
    c = out["cli_cold_start_cache_warm"]
    lines.append(
        f"| `coopmanip run paper-n10` cold start, cache warm | {c['median_s_with_plots']:.2f} s"
        f" (no plots: {c['median_s_no_plots']:.2f} s) | - | - |"
    )
    return "\n".join(lines)


if __name__ == "__main__":
    res = main(quick="--quick" in sys.argv)
    print(report(res))
