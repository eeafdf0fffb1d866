"""Estimation accuracy against the Cramér–Rao bound (issue: estimation at the bound).

For each scenario (the two paper presets and one that is not a preset), runs the
estimator alone over ``S`` seeds (controller off, stopped just after ``estimator.t4``),
and prints, per quantity, the bias and std of the estimates over seeds (robot 0; the
team agrees to consensus precision), the bound (``coopmanip.estimation.bound``) of the
estimator's own window and of the whole schedule, and the **efficiency** = std / bound
of the window. Quantities: m (Step 4 window), J (Step 2.3 window, geometry re-fitted),
the median edge length of Step 1's fit window, z_C (Step 3, per component) and the worst
z_i error. The last column gives the Part B targets (``TARGETS``), marked MISS when not met.

Part C: the same preset with loads of 5-5,000 kg and J over the same range (``LOADS``),
the default schedule, and the estimator's efficiency against the bound of each load
(target ``PART_C_EFF``); a load whose estimation fails is counted with its flags.

Run: ``.venv/bin/python benchmarks/bench_bound.py [--quick] [--loads] [--seeds N]
[--case NAME]`` (quick: 8 seeds instead of 32 for Part B, 4 instead of 8 for Part C;
``--loads``: Part C alone; ``--seeds``/``--case``: Part B alone, N seeds, one case).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from _util import save  # noqa: I001
from coopmanip.estimation.bound import bound_for_scenario
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario, resolve_table
from coopmanip.sim.engine import simulate

CASES = {
    "paper-n10": ("paper-n10", []),
    "paper-n4": ("paper-n4", []),
    # not a preset: another n, graph and shape
    "n6-ring-3x1.5": ("paper-n10", ["team.n=6", 'graph.kind="ring"', "load.length=3.0",
                                     "load.width=1.5", "load.mass=30", "load.inertia=30",
                                     "load.com=[0.2, -0.1]"]),
}  # fmt: skip
EST = ["estimator.enabled=true", 'controller.type="none"', "log.every=1000"]
#: Part B targets (issue: estimation at the bound): per case and quantity, the largest
#: allowed std, |bias| (relative) and efficiency; worst z_i error (m)
TARGETS = {
    "paper-n10": {"m": {"std": 0.00075, "bias": 0.0003, "eff": 1.5},
                  "J": {"std": 0.0011, "bias": 0.0003, "eff": 1.5}, "z_i": 0.03},
    "paper-n4": {"m": {"std": 0.0033, "eff": 1.5}, "J": {"std": 0.0056, "eff": 1.5}},
    "n6-ring-3x1.5": {"m": {"eff": 1.5}, "J": {"eff": 1.5}},
}  # fmt: skip


def _target_text(case: str, q: str, bias: float, sd: float, eff: float) -> str:
    """The targets of ``q`` as text, each marked MISS when not met."""
    t = TARGETS.get(case, {}).get(q)
    if not t:
        return "-"
    out = []
    if "std" in t:
        out.append(f"std <= {100 * t['std']:.3g} %" + (" MISS" if sd > t["std"] else ""))
    if "bias" in t:
        out.append(f"abs(bias) <= {100 * t['bias']:.3g} %"
                   + (" MISS" if abs(bias) > t["bias"] else ""))  # fmt: skip
    if "eff" in t:
        out.append(f"eff <= {t['eff']:g}" + (" MISS" if eff > t["eff"] else ""))
    return "; ".join(out)


def _run(preset: str, over: list[str], seed: int) -> dict[str, np.ndarray]:
    s = load_scenario(preset, [*EST, *over, f"seed={seed}"])
    s = resolve_table({**s.as_dict(), "duration": s.estimator.t4 + 0.5})
    a, _ = simulate(build_spec(s))
    return a


def _edge_lengths(z_i: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.linalg.norm(z_i[edges[:, 0]] - z_i[edges[:, 1]], axis=-1)


def part_b(quick: bool = False, n_seeds: int | None = None, only: str | None = None) -> dict:
    """The presets and one other scenario against the bound (the Part B table): seeds
    ``0..n_seeds-1`` (default 32, 8 when ``quick``), every case or ``only`` that one."""
    seeds = range(n_seeds or (8 if quick else 32))
    rows = []
    out: dict = {"seeds": len(seeds), "cases": {}}
    for name, (preset, over) in CASES.items():
        if only is not None and name != only:
            continue
        t0 = time.perf_counter()
        scen = load_scenario(preset, [*EST, *over])
        b = bound_for_scenario(scen)
        edges = np.asarray(b["edges"])
        m_err, J_err, e_err, zc_err, zi_worst, failed = [], [], [], [], [], 0
        for sd in seeds:
            a = _run(preset, over, sd)
            if np.any(a["est_diag"][-1] != 0):
                failed += 1
                continue
            m, J = float(a["mass"]), float(a["inertia"])
            m_err.append((a["m_hat"][-1, 0] - m) / m)
            J_err.append((a["J_hat"][-1, 0] - J) / J)
            zt = a["z_i"][-1]
            Lt = _edge_lengths(zt, edges)
            Lh = _edge_lengths(a["z_i_hat"][-1], edges)
            e_err.append(np.median(np.abs(Lh - Lt) / Lt))
            zi_worst.append(float(np.max(np.linalg.norm(a["z_i_hat"][-1] - zt, axis=-1))))
            # z_C in the body frame: rotate the error back with the true attitude
            th = a["theta"][-1]
            c, s = np.cos(th), np.sin(th)
            d = a["z_C_hat"][-1, 0] - a["z_C"][-1]
            zc_err.append([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        W = b["windows"]
        med_edge_bound = float(np.median(W["step1_edges"]["edges"]["rel"]))
        zc_err = np.asarray(zc_err)
        stats = {
            "m": (np.mean(m_err), np.std(m_err, ddof=1), W["step4_m"]["m"]["rel"],
                  W["schedule"]["m"]["rel"]),
            "J": (np.mean(J_err), np.std(J_err, ddof=1), W["step2_J"]["J"]["rel"],
                  W["schedule"]["J"]["rel"]),
            # |error| of the median edge: its RMS over seeds stands for the std
            "edge (median)": (np.nan, float(np.sqrt(np.mean(np.square(e_err)))),
                              med_edge_bound,
                              float(np.median(W["schedule"]["edges"]["rel"]))),
            "z_C,x (m)": (np.mean(zc_err[:, 0]), np.std(zc_err[:, 0], ddof=1),
                          W["step3_zC"]["z_C"]["abs"][0], W["schedule"]["z_C"]["abs"][0]),
            "z_C,y (m)": (np.mean(zc_err[:, 1]), np.std(zc_err[:, 1], ddof=1),
                          W["step3_zC"]["z_C"]["abs"][1], W["schedule"]["z_C"]["abs"][1]),
        }  # fmt: skip
        out["cases"][name] = {
            "failed": failed,
            "seconds": time.perf_counter() - t0,
            "z_i_worst_max": float(np.max(zi_worst)) if zi_worst else float("nan"),
            "z_i_worst_median": float(np.median(zi_worst)) if zi_worst else float("nan"),
            **{k: {"bias": float(v[0]), "std": float(v[1]), "bound_window": float(v[2]),
                   "bound_schedule": float(v[3]), "efficiency": float(v[1] / v[2])}
               for k, v in stats.items()},
        }  # fmt: skip
        known = {"m": W["step4_m"]["m_geometry_known"]["rel"],
                 "J": W["step2_J"]["J_geometry_known"]["rel"]}  # fmt: skip
        for k, (bias, sd, bw, bs) in stats.items():
            rel = "(m)" not in k
            f = (lambda x: f"{100 * x:.3f} %") if rel else (lambda x: f"{x:.4f}")
            kn = f"{f(known[k])} ({sd / known[k]:.2f})" if k in known else "-"
            rows.append(
                f"| {name} | {k} | {'-' if np.isnan(bias) else f(bias)} | {f(sd)} | {f(bw)} | "
                f"{f(bs)} | {sd / bw:.2f} | {kn} | {_target_text(name, k, bias, sd, sd / bw)} |"
            )
        zt_ = TARGETS.get(name, {}).get("z_i")
        zw = out["cases"][name]["z_i_worst_median"]
        zmax = out["cases"][name]["z_i_worst_max"]
        rows.append(
            f"| {name} | worst z_i error (m): median (max) over seeds | - | {zw:.4f} "
            f"({zmax:.4f}) | - | - | - | - | "
            + (f"median <= {zt_:g}" + (" MISS" if zw > zt_ else "") if zt_ else "-")
            + " |"
        )
        print(f"{name}: {len(seeds) - failed}/{len(seeds)} seeds estimated", file=sys.stderr)
    table = [
        f"sigma = 0.2 m/s, {len(seeds)} seeds, robot 0's estimates at t4; efficiency = std / "
        "bound of the estimator's window",
        "",
        "| scenario | quantity | bias | std | bound (window) | bound (schedule) | efficiency "
        "| bound (window, geometry known) (efficiency) | target |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    out["table"] = table
    save("bench_bound", out)
    return out


#: Part C (the estimator adapts to the load): paper-n10 with other loads, default schedule
#: and excitation; (m kg, J kg m^2). J scales with m (the preset's 86.91 kg m^2 at 50 kg),
#: and two loads mix a heavy m with the preset J and the reverse.
LOADS = [(5.0, 8.691), (50.0, 86.91), (500.0, 869.1), (5000.0, 8691.0), (5000.0, 86.91),
         (50.0, 8691.0)]  # fmt: skip
PART_C_EFF = 2.0  #: Part C target: efficiency (std / window bound) at most this
BOUND_SEEDS = 3  #: the bound depends on the seed only through the probe's adapted gain


def part_c(quick: bool = False) -> dict:
    """Estimate loads of 5-5,000 kg and J alike with the preset's schedule; per load the
    failed runs, the adapted gain, and m and J: bias, std, window bound, efficiency."""
    seeds = range(4 if quick else 8)
    rows, out = [], {"seeds": len(seeds), "loads": []}
    for m, J in LOADS:
        over = [f"load.mass={m:g}", f"load.inertia={J:g}"]
        bounds = []
        for sd in range(BOUND_SEEDS):
            b = bound_for_scenario(load_scenario("paper-n10", [*EST, *over, f"seed={sd}"]))
            W = b["windows"]
            bounds.append((W["step4_m"]["m"]["rel"], W["step2_J"]["J"]["rel"]))
        bm, bJ = np.median(np.asarray(bounds), axis=0)
        m_err, J_err, gains, failed, reasons = [], [], [], 0, set()
        for sd in seeds:
            a = _run("paper-n10", over, sd)
            gains.append(float(a["est_gain"][-1, 0]))
            if np.any(a["est_diag"][-1] != 0):
                failed += 1
                reasons.add(int(np.max(a["est_diag"][-1])))
                continue
            m_err.append((a["m_hat"][-1, 0] - m) / m)
            J_err.append((a["J_hat"][-1, 0] - J) / J)
        ok = len(m_err) >= 2
        sm = float(np.std(m_err, ddof=1)) if ok else float("nan")
        sJ = float(np.std(J_err, ddof=1)) if ok else float("nan")
        rec = {"m": m, "J": J, "failed": failed, "diag_flags": sorted(reasons),
               "gain_median": float(np.median(gains)),
               "m_bias": float(np.mean(m_err)) if ok else float("nan"), "m_std": sm,
               "m_bound": float(bm), "m_eff": sm / bm,
               "J_bias": float(np.mean(J_err)) if ok else float("nan"), "J_std": sJ,
               "J_bound": float(bJ), "J_eff": sJ / bJ}  # fmt: skip
        out["loads"].append(rec)
        miss = lambda e: "" if e <= PART_C_EFF else " MISS"  # noqa: E731
        rows.append(
            f"| {m:g} | {J:g} | {failed}/{len(seeds)} | {rec['gain_median']:.3g} | "
            f"{100 * rec['m_bias']:+.3f} % | {100 * sm:.3f} % | {100 * bm:.3f} % | "
            f"{rec['m_eff']:.2f}{miss(rec['m_eff'])} | {100 * rec['J_bias']:+.3f} % | "
            f"{100 * sJ:.3f} % | {100 * bJ:.3f} % | {rec['J_eff']:.2f}{miss(rec['J_eff'])} |"
        )
        print(f"part C m={m:g} J={J:g}: {len(seeds) - failed}/{len(seeds)} estimated",
              file=sys.stderr)  # fmt: skip
    out["table"] = [
        f"paper-n10 with other loads, sigma = 0.2 m/s, default schedule, {len(seeds)} seeds; "
        f"bound: median over seeds 0-{BOUND_SEEDS - 1}; target efficiency <= {PART_C_EFF:g}",
        "",
        "| m (kg) | J (kg m^2) | failed | gain | m bias | m std | m bound | m efficiency "
        "| J bias | J std | J bound | J efficiency |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    save("bench_bound_loads", out)
    return out


def report(res: dict) -> str:
    """The Part B table (markdown) of :func:`main`'s result, then Part C's if present."""
    return "\n".join([*res["table"], "", *res.get("part_c", {}).get("table", [])])


def main(quick: bool = False) -> dict:
    """Part B (:func:`part_b`) and Part C (:func:`part_c`)."""
    res = part_b(quick)
    res["part_c"] = part_c(quick)
    return res


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="estimation accuracy against the Cramér–Rao bound")
    ap.add_argument("--quick", action="store_true", help="fewer seeds (8 and 4)")
    ap.add_argument("--loads", action="store_true", help="Part C (other loads) alone")
    ap.add_argument("--seeds", type=int, default=None, help="Part B alone, with this many seeds")
    ap.add_argument("--case", choices=sorted(CASES), default=None, help="Part B: this case only")
    args = ap.parse_args()
    if args.loads:
        print("\n".join(part_c(args.quick)["table"]))
    elif args.seeds is not None or args.case is not None:
        print(report(part_b(args.quick, args.seeds, args.case)))
    else:
        print(report(main(args.quick)))
