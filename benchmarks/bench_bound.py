"""Estimation accuracy against the Cramér–Rao bound (issue: estimation at the bound).

For each scenario (the two paper presets and one that is not a preset), runs the
estimator alone over ``S`` seeds (controller off, stopped just after ``estimator.t4``),
and prints, per quantity, the bias and std of the estimates over seeds (robot 0; the
team agrees to consensus precision), the bound (``coopmanip.estimation.bound``) of the
estimator's own window and of the whole schedule, and the **efficiency** = std / bound
of the window. Quantities: m (Step 4 window), J (Step 2.3 window, geometry re-fitted),
the median edge length of Step 1's fit window, z_C (Step 3, per component) and the worst
z_i error. The last column gives the Part B targets (``TARGETS``), marked MISS when not met.

Run: ``.venv/bin/python benchmarks/bench_bound.py [--quick]`` (quick: 8 seeds instead
of 32; about 1 minute on 2 idle cores, the full run about 4).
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


def main(quick: bool = False) -> dict:
    seeds = range(8 if quick else 32)
    rows = []
    out: dict = {"seeds": len(seeds), "cases": {}}
    for name, (preset, over) in CASES.items():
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


def report(res: dict) -> str:
    """The Part B table (markdown) of :func:`main`'s result."""
    return "\n".join(res["table"])


if __name__ == "__main__":
    print(report(main(quick="--quick" in sys.argv)))
