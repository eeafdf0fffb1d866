"""Estimator benchmarks (issue: decentralized estimator, Sec. IV-A): fidelity of the
estimates over many seeds against the issue's targets, how the errors scale with the
measurement noise sigma and the team size n, and the wall time of the paper's two-phase
run (estimation + robust control) beside the partial-controller run.

Fidelity runs are estimator-only: the preset with ``controller.type = "none"``,
``estimator.enabled = true``, stopped 1 s after the schedule's end ``estimator.t4``; the
errors are read at the last logged sample.

Run: ``.venv/bin/python benchmarks/bench_estimation.py [--quick]`` (quick: 4 seeds, fewer
scaling points, < 1 minute).
"""

from __future__ import annotations

import hashlib
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from _util import save  # noqa: I001
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import simulate

# The targets (n = 10; n = 4: the same, and done sooner than n = 10).
TARGETS = {
    "t_done_s": 145.0,
    "m_rel": 1e-3,
    "J_rel": 1e-3,
    "zC_err_m": 0.05,
    "zi_err_m": 0.03,
    "agree_m_rel": 1e-4,
    "agree_J_rel": 1e-4,
}
METRICS = list(TARGETS)
SRC = Path(__file__).resolve().parents[1] / "src" / "coopmanip"


def _rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _spread(x: np.ndarray) -> float:
    """(max - min)/|mean|; 0 when all robots hold the same value (even 0)."""
    d = float(x.max() - x.min())
    return 0.0 if d == 0.0 else d / abs(float(x.mean()))


def _diag_text(flags: int) -> list[str]:
    from coopmanip.estimation.layout import DIAG_TEXT

    return [text.split(":")[0] for bit, text in DIAG_TEXT.items() if flags & bit]


def src_fingerprint() -> str:
    """sha1 of the package sources (other engineers edit src/ while benchmarks run)."""
    h = hashlib.sha1()
    for f in sorted(SRC.rglob("*.py")) + sorted(SRC.rglob("*.toml")):
        h.update(str(f.relative_to(SRC)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def estimator_run(preset: str, seed: int, extra: tuple[str, ...] = ()) -> dict:
    """One estimator-only run; the errors at its last sample."""
    t4 = float(load_scenario(preset, list(extra)).estimator.t4)
    over = [
        *extra,
        'controller.type="none"',
        "estimator.enabled=true",
        f"seed={seed}",
        f"duration={t4 + 1}",
        "log.every=1000",
    ]
    spec = build_spec(load_scenario(preset, over))
    t0 = time.perf_counter()
    a, completed = simulate(spec)
    wall = time.perf_counter() - t0
    m, J = float(a["mass"]), float(a["inertia"])
    mh, Jh = a["m_hat"][-1], a["J_hat"][-1]
    zc, zch = a["z_C"][-1], a["z_C_hat"][-1]
    zi, zih = a["z_i"][-1], a["z_i_hat"][-1]
    phase = a["phase"]
    all4 = np.all(phase == 4, axis=1)
    reached = np.flatnonzero(all4)
    finite = bool(np.all(np.isfinite(mh)) and np.all(np.isfinite(Jh)))
    finite = finite and bool(np.all(np.isfinite(zch)) and np.all(np.isfinite(zih)))
    positive = bool(np.all(mh > 0) and np.all(Jh > 0))
    diag = int(np.bitwise_or.reduce(a["est_diag"][-1].astype(np.int64))) if "est_diag" in a else 0
    # Diagnostics (not targets): split the z_i error into a common rotation (the shared
    # attitude estimate) and what is left after removing it (the shape, from Step 1 edges);
    # the error in S = sum ||z_i||^2 that J's regression uses.
    phi = float(np.arctan2(np.sum(zih[:, 0] * zi[:, 1] - zih[:, 1] * zi[:, 0]), np.sum(zih * zi)))
    shape = np.linalg.norm(zih @ _rot(phi).T - zi, axis=1)
    S = float(np.sum(zi**2))
    return {
        "seed": seed,
        "wall_s": wall,
        "completed": bool(completed),
        "ok": bool(
            completed
            and phase[-1].min() == 4
            and phase[-1].max() == 4
            and finite
            and positive
            and diag == 0
        ),
        "diag_flags": diag,
        "t_done_s": float(a["t"][reached[0]]) if reached.size else float("nan"),
        "t4_s": t4,
        "m_rel": float(np.median(np.abs(mh - m) / m)),
        "J_rel": float(np.median(np.abs(Jh - J) / J)),
        "zC_err_m": float(np.median(np.linalg.norm(zch - zc, axis=1))),
        "zi_err_m": float(np.median(np.linalg.norm(zih - zi, axis=1))),
        "agree_m_rel": _spread(mh),
        "agree_J_rel": _spread(Jh),
        "attitude_err_deg": abs(np.degrees(phi)),
        "zi_shape_err_m": float(np.median(shape)),
        "S_rel": float(np.median(np.abs(a["S_hat"][-1] - S) / S)) if "S_hat" in a else None,
    }


def _stats(vals: list[float]) -> dict:
    v = np.asarray([x for x in vals if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "p90": None, "worst": None}
    return {
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "worst": float(v.max()),
    }


def campaign(preset: str, seeds: list[int], extra: tuple[str, ...] = ()) -> dict:
    runs = [estimator_run(preset, s, extra) for s in seeds]
    keys = METRICS + ["attitude_err_deg", "zi_shape_err_m", "S_rel", "wall_s"]
    return {
        "preset": preset,
        "overrides": list(extra),
        "seeds": seeds,
        "failures": sum(not r["ok"] for r in runs),
        "failed": [
            {"seed": r["seed"], "diag_flags": r["diag_flags"], "diag": _diag_text(r["diag_flags"])}
            for r in runs
            if not r["ok"]
        ],
        "stats": {k: _stats([r[k] for r in runs]) for k in keys},
        "runs": runs,
    }


def _interleaved(fns: dict, repeat: int) -> dict:
    """Time each callable ``repeat`` times, alternating them (one warm-up each first)."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return times


def main(quick: bool = False) -> dict:
    n_seeds = 4 if quick else 32
    n_scale = 4 if quick else 8
    out: dict = {"quick": quick, "targets": TARGETS, "src_sha1_start": src_fingerprint()}

    # warm the numba cache (recompiles after an edit to src/)
    estimator_run("paper-n4", 0)

    seeds = list(range(1, n_seeds + 1))
    out["fidelity"] = {
        "n10": campaign("paper-n10", seeds),
        "n4": campaign("paper-n4", seeds),
    }

    sseeds = list(range(1, n_scale + 1))
    sigmas = (0.05, 0.2) if quick else (0.0, 0.05, 0.1, 0.2, 0.4)
    out["scaling_sigma"] = {
        f"{s:g}": campaign("paper-n10", sseeds if s > 0 else [1], (f"sensors.sigma={s}",))
        for s in sigmas
    }
    teams = {4: ("paper-n4", ()), 10: ("paper-n10", ())}
    if not quick:
        teams = {4: ("paper-n4", ()), 6: ("paper-n10", ("team.n=6",)), 10: ("paper-n10", ())}
    out["scaling_n"] = {str(n): campaign(p, sseeds, ex) for n, (p, ex) in teams.items()}
    for d in (out["scaling_sigma"], out["scaling_n"]):  # keep the JSON small
        for c in d.values():
            del c["runs"]

    # performance: the preset as is (estimate 145 s, then robust control; 200 s at 1 ms)
    # against the partial controller with the estimator off, alternated in the same run
    spec_two = build_spec(load_scenario("paper-n10"))
    spec_part = build_spec(load_scenario("paper-n10", ['controller.type="partial"']))
    rep = 5 if quick else 9
    times = _interleaved(
        {"two_phase": lambda: simulate(spec_two), "partial": lambda: simulate(spec_part)}, rep
    )
    perf = {
        k: {
            "median_s": statistics.median(v),
            "min_s": min(v),
            "max_s": max(v),
            "repeat": rep,
        }
        for k, v in times.items()
    }
    perf["ratio_of_medians"] = perf["two_phase"]["median_s"] / perf["partial"]["median_s"]
    perf["median_pairwise_ratio"] = statistics.median(
        a / b for a, b in zip(times["two_phase"], times["partial"], strict=True)
    )
    perf["target_two_phase_s"] = 0.25
    perf["steps"] = spec_two.n_steps
    out["performance"] = perf
    out["src_sha1_end"] = src_fingerprint()
    save("estimation" + ("_quick" if quick else ""), out)
    return out


# ----------------------------------------------------------------------------------------
# report
# ----------------------------------------------------------------------------------------

_ROWS = [
    ("t_done_s", "estimation done (all robots in phase 4)", "s", 1.0, "{:.0f}"),
    ("m_rel", "abs(m_hat - m)/m, median over robots", "%", 100.0, "{:.3f}"),
    ("J_rel", "abs(J_hat - J)/J, median over robots", "%", 100.0, "{:.3f}"),
    ("zC_err_m", "norm(z_C_hat - z_C), median over robots", "m", 1.0, "{:.4f}"),
    ("zi_err_m", "norm(z_i_hat - z_i), median over robots", "m", 1.0, "{:.4f}"),
    ("agree_m_rel", "agreement on m_hat, (max - min)/mean", "%", 100.0, "{:.2g}"),
    ("agree_J_rel", "agreement on J_hat, (max - min)/mean", "%", 100.0, "{:.2g}"),
]
_DIAG_ROWS = [
    ("attitude_err_deg", "common rotation of z_i_hat vs z_i (attitude)", "deg", 1.0, "{:.2f}"),
    ("zi_shape_err_m", "z_i error after removing that rotation", "m", 1.0, "{:.4f}"),
    ("S_rel", "abs(S_hat - S)/S, median over robots", "%", 100.0, "{:.3f}"),
    ("wall_s", "wall time of one estimator-only run", "s", 1.0, "{:.2f}"),
]


def _fmt(fmt: str, v: float | None, scale: float) -> str:
    return "-" if v is None else fmt.format(v * scale)


def _fidelity_table(c: dict, t_done_target: float, t_done_strict: bool) -> list[str]:
    n_seeds = len(c["seeds"])
    lines = [
        f"{c['preset']}, sigma = 0.2 m/s, line graph, {n_seeds} seeds "
        f"({c['seeds'][0]}-{c['seeds'][-1]}). Failed runs (not all robots in phase 4, or "
        f"a non-finite or non-positive estimate, or a diagnosis flag raised): "
        f"{c['failures']}/{n_seeds}"
        + "".join(f"; seed {x['seed']}: {', '.join(x['diag']) or 'no flag'}" for x in c["failed"])
        + ". All seeds, failed ones included, enter the statistics.",
        "",
        "| quantity | unit | median | p90 | worst | target | median | worst |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, label, unit, scale, fmt in _ROWS:
        s = c["stats"][key]
        if key == "t_done_s":
            tgt = t_done_target
            tgt_s = f"{'<' if t_done_strict else '<='} {tgt:.0f}"
        else:
            tgt = TARGETS[key]
            tgt_s = f"<= {_fmt('{:g}', tgt, scale)}"

        def ok(v, tgt=tgt, key=key):
            if v is None:
                return "n/a"
            if key == "t_done_s" and t_done_strict:
                return "pass" if v < tgt else "MISS"
            return "pass" if v <= tgt else "MISS"

        lines.append(
            f"| {label} | {unit} | {_fmt(fmt, s['median'], scale)} | "
            f"{_fmt(fmt, s['p90'], scale)} | {_fmt(fmt, s['worst'], scale)} | {tgt_s} | "
            f"{ok(s['median'])} | {ok(s['worst'])} |"
        )
    for key, label, unit, scale, fmt in _DIAG_ROWS:
        s = c["stats"][key]
        lines.append(
            f"| *diagnostic:* {label} | {unit} | {_fmt(fmt, s['median'], scale)} | "
            f"{_fmt(fmt, s['p90'], scale)} | {_fmt(fmt, s['worst'], scale)} | - | - | - |"
        )
    return lines


def _scaling_table(d: dict, head: str) -> list[str]:
    lines = [
        f"| {head} | seeds | m err % | J err % | z_C err m | z_i err m | attitude deg "
        "| z_i shape err m | S err % | failures |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k, c in d.items():
        s = {key: v["median"] for key, v in c["stats"].items()}
        lines.append(
            f"| {k} | {len(c['seeds'])} | {_fmt('{:.3f}', s['m_rel'], 100)} | "
            f"{_fmt('{:.3f}', s['J_rel'], 100)} | {_fmt('{:.4f}', s['zC_err_m'], 1)} | "
            f"{_fmt('{:.4f}', s['zi_err_m'], 1)} | {_fmt('{:.2f}', s['attitude_err_deg'], 1)}"
            f" | {_fmt('{:.4f}', s['zi_shape_err_m'], 1)} | {_fmt('{:.3f}', s['S_rel'], 100)}"
            f" | {c['failures']} |"
        )
    return lines


def _loglog_slope(d: dict, key: str) -> float | None:
    pts = [
        (float(k), c["stats"][key]["median"])
        for k, c in d.items()
        if float(k) > 0 and c["stats"][key]["median"]
    ]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def report(out: dict) -> str:
    f = out["fidelity"]
    t10 = f["n10"]["stats"]["t_done_s"]["median"]
    same = out["src_sha1_start"] == out["src_sha1_end"]
    lines = [
        f"Sources: sha1 {out['src_sha1_start']}"
        + ("" if same else f" at start, {out['src_sha1_end']} at end: src/ CHANGED during the run")
        + "",
        "",
        "### Fidelity (estimator only; pass/miss of the median and of the worst seed)",
        "",
    ]
    lines += _fidelity_table(f["n10"], TARGETS["t_done_s"], False)
    lines += [""]
    lines += _fidelity_table(f["n4"], t10 if t10 is not None else TARGETS["t_done_s"], True)
    lines += [
        "",
        "Diagnostic rows are not targets: the z_i error is split into the best common "
        "rotation of the robots' z_i_hat onto the true z_i (an attitude error shared by the "
        "team) and the residual after removing it (the shape, from the Step 1 edge "
        "estimates).",
        "",
        "### Scaling with sigma (paper-n10, medians over seeds)",
        "",
    ]
    lines += _scaling_table(out["scaling_sigma"], "sigma m/s")
    slopes = {
        k: _loglog_slope(out["scaling_sigma"], k)
        for k in ("m_rel", "J_rel", "zC_err_m", "zi_err_m", "attitude_err_deg")
    }
    if any(v is not None for v in slopes.values()):
        lines += [
            "",
            "log-log slope of the median error against sigma (sigma > 0): "
            + ", ".join(f"{k} {v:.2f}" for k, v in slopes.items() if v is not None),
        ]
    lines += ["", "### Scaling with n (sigma = 0.2 m/s, line graph, medians over seeds)", ""]
    lines += _scaling_table(out["scaling_n"], "n")
    p = out["performance"]
    tp, pa = p["two_phase"], p["partial"]
    verdict = "pass" if tp["median_s"] <= p["target_two_phase_s"] else "MISS"
    lines += [
        "",
        f"### Performance (paper-n10, 200 s at 1 kHz = {p['steps']} steps, warm, the two "
        f"runs alternated, median of {tp['repeat']})",
        "",
        "| run | median | min | max | target |",
        "|---|---|---|---|---|",
        f"| estimation + robust control (preset as is) | {tp['median_s'] * 1e3:.0f} ms | "
        f"{tp['min_s'] * 1e3:.0f} ms | {tp['max_s'] * 1e3:.0f} ms | <= 250 ms: {verdict} |",
        f"| partial controller, estimator off | {pa['median_s'] * 1e3:.0f} ms | "
        f"{pa['min_s'] * 1e3:.0f} ms | {pa['max_s'] * 1e3:.0f} ms | - |",
        f"| ratio two-phase / partial | {p['ratio_of_medians']:.2f}x (median of pairwise "
        f"ratios {p['median_pairwise_ratio']:.2f}x) | - | - | - |",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    res = main(quick="--quick" in sys.argv)
    print(report(res))
