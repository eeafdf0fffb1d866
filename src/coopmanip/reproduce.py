"""``coopmanip reproduce``: the simulation campaign of Sec. V and its report.

Cases: n = 4 and n = 10 robots (line graph, sigma = 0.2 m/s), each with a sinusoidal and a
constant twist reference (presets ``paper-n10``, ``paper-n10-const``, ``paper-n4``,
``paper-n4-const``): the robots first estimate the load (Sec. IV-A), then track the
reference with the robust law on their own estimates (Prop. IV.1), as in Fig. 3.
``seeds`` independent trials per case: trial ``j`` draws its own reference (amplitudes and
phases, or the constant's direction and size, scaled from the preset's by seeded random
factors - "several independent trials using different velocity references", Sec. V) and
its own noise seed. Each trial is a run directory ``DIR/<case>/trial-<j>/`` with the
results schema (and the scalar ``t_control``); ``DIR/REPORT.md`` lists every claim of
Sec. V with the paper's value and the measured one (median and worst over trials), pass
or miss; ``DIR/summary.json`` holds the numbers; ``DIR/fig3_n10.png``, ``fig4_n10.png``,
``fig5_n4.png`` are laid out like the paper's figures, and each case's trial 0 has an
animation.

Interrupting (Ctrl-C) keeps every finished trial; a rerun skips trials whose run
directory is complete.
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.results import RunResult, load_run
from coopmanip.scenario.loader import load_scenario
from coopmanip.scenario.schema import validate

__all__ = ["CASES", "QUICK", "Claim", "reproduce", "trial_scenario", "trial_metrics"]

#: (case name, preset)
CASES: tuple[tuple[str, str], ...] = (
    ("n10-sinusoid", "paper-n10"),
    ("n10-constant", "paper-n10-const"),
    ("n4-sinusoid", "paper-n4"),
    ("n4-constant", "paper-n4-const"),
)

#: ``--quick``: shorter estimation schedules (for CI and a first look), same claims
QUICK: dict[str, list[str]] = {
    "n10": ["estimator.t1=20", "estimator.window=1", "estimator.t2=33", "estimator.t3=46",
            "estimator.t4=58", "duration=66"],
    "n4": ["estimator.t1=15", "estimator.window=1", "estimator.t2=26", "estimator.t3=37",
           "estimator.t4=48", "duration=56"],
}  # fmt: skip

#: the paper's estimate accuracies (Sec. V, from [7]) at sigma = 0.2 m/s
PAPER_M_ERR = 0.0113  # kg
PAPER_J_ERR = 0.0004  # kg m^2
PAPER_ZC_STD = (0.075, 0.033)  # m


def trial_scenario(preset: str, trial: int, quick: bool = False) -> dict[str, Any]:
    """The resolved scenario of one trial: the preset with a trial-specific reference."""
    over = list(QUICK["n10" if "n10" in preset else "n4"]) if quick else []
    base = load_scenario(preset, over)
    rng = np.random.default_rng([2024, trial])
    ref = dict(base["reference"])
    if trial > 0:
        if ref["type"] == "sinusoid":
            ref["amplitude"] = [a * rng.uniform(0.7, 1.3) for a in ref["amplitude"]]
            ref["phase"] = [p + rng.uniform(-np.pi, np.pi) for p in ref["phase"]]
        elif ref["type"] == "constant":
            ang = rng.uniform(-np.pi, np.pi)
            v = np.asarray(ref["value"][:2])
            c, s = np.cos(ang), np.sin(ang)
            v = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]]) * rng.uniform(0.7, 1.3)
            ref["value"] = [float(v[0]), float(v[1]), ref["value"][2] * rng.uniform(0.7, 1.3)]
    s = dict(base)
    s["seed"] = int(base["seed"]) + 1000 * trial
    s["reference"] = ref
    s.pop("estimator", None)
    s["estimator"] = {k: v for k, v in base["estimator"].items()}
    return validate(s)


@dataclass
class Claim:
    """One claim of Sec. V: the paper's value, the measured median and worst, pass/miss."""

    text: str
    paper: str
    median: float | None
    worst: float | None
    unit: str
    passed: bool | None
    note: str = ""
    verdict: str = ""  #: replaces pass/miss when set (e.g. "unattainable: bound X")

    def row(self) -> str:
        def fmt(v: float | None) -> str:
            return "n/a" if v is None else f"{v:.4g}"

        def esc(text: str) -> str:
            return text.replace("|", "\\|")

        verdict = self.verdict or {True: "pass", False: "**miss**", None: "n/a"}[self.passed]
        return (
            f"| {esc(self.text)} | {esc(self.paper)} | {fmt(self.median)} | "
            f"{fmt(self.worst)} | {esc(self.unit)} | {verdict} | {esc(self.note)} |"
        )


def trial_metrics(run: RunResult) -> dict[str, Any]:
    """The numbers the claims need, from one two-phase run (SI units)."""
    t = np.asarray(run.t)
    tc = run.control_start if run.control_start is not None else float(t[0])
    e = run.e_norm
    ctrl = t >= tc
    e0 = float(e[ctrl][0])
    late = t >= tc + 0.5 * (t[-1] - tc)
    band = max(0.05 * e0, float(np.quantile(e[late], 0.99)))
    inside = np.flatnonzero(ctrl & (e <= band))
    t_conv = float(t[inside[0]] - tc) if inside.size else None
    steady = t >= tc + max(1.0, t_conv if t_conv is not None else 1.0)
    f = np.asarray(run.forces)[steady]
    out: dict[str, Any] = {
        "t_control": tc,
        "e0": e0,
        "convergence_band": band,
        "convergence_time": t_conv,
        "ss_max_force_component": float(np.abs(f).max()) if f.size else None,
        "ss_rms_force": float(np.sqrt(np.mean(np.sum(f**2, axis=-1)))) if f.size else None,
        "ss_max_error": float(e[steady].max()) if steady.any() else None,
        "ss_rms_error": float(np.sqrt(np.mean(e[steady] ** 2))) if steady.any() else None,
    }
    if run.x_hat is not None:
        zeta = np.linalg.norm(run.x[:, None, :] - np.asarray(run.x_hat), axis=-1)[steady]
        if zeta.size and np.all(np.isfinite(zeta)):
            out["ss_rms_zeta"] = float(np.sqrt(np.mean(zeta**2)))
            out["ss_max_zeta"] = float(zeta.max())
            out["error_over_zeta_rms"] = out["ss_rms_error"] / out["ss_rms_zeta"]
            out["error_over_zeta_max"] = out["ss_max_error"] / out["ss_max_zeta"]
    if run.m_hat is not None:
        K = int(np.searchsorted(t, tc, side="right")) - 1  # end of the estimation phase
        m, J = float(run.mass), float(run.inertia)
        out["m_err"] = float(np.max(np.abs(np.asarray(run.m_hat)[K] - m)))
        out["J_err"] = float(np.max(np.abs(np.asarray(run.J_hat)[K] - J)))
        zc = np.asarray(run.z_C_hat)[K] - np.asarray(run.z_C_true)[K]
        out["zC_err_xy"] = [float(np.abs(zc[:, 0]).max()), float(np.abs(zc[:, 1]).max())]
        out["zC_err"] = float(np.linalg.norm(zc, axis=-1).max())
        zi = np.asarray(run.z_i_hat)[K] - np.asarray(run.z_i_true)[K]
        out["zi_err_median"] = float(np.median(np.linalg.norm(zi, axis=-1)))
        ph = np.asarray(run.phase).min(axis=1)
        done = np.flatnonzero(ph >= 4)
        out["estimation_time"] = float(t[done[0]]) if done.size else None
    return out


def _complete(d: Path) -> bool:
    m = d / "metrics.json"
    if not (m.is_file() and (d / "trajectory.npz").is_file()):
        return False
    try:
        return bool(json.loads(m.read_text()).get("completed", False))
    except json.JSONDecodeError:
        return False


def _run_trial(args: tuple[str, int, str, bool, bool, bool]) -> str:
    preset, j, d, quick, plots, animate = args
    from coopmanip.runner import run_scenario

    path = Path(d)
    if not _complete(path):
        run_scenario(trial_scenario(preset, j, quick), path, plots=plots)
    if animate and not any(path.glob("animation.*")):
        from coopmanip.animate import animate_run

        animate_run(path, path / "animation.mp4", fps=20, speed=10.0)
    return d


def _stats(values: list[float]) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None and np.isfinite(x)]
    if not v:
        return None, None
    return float(np.median(v)), float(np.max(v))


def _claims(per_case: dict[str, list[dict]]) -> list[Claim]:
    def vals(prefix: str, key: str) -> list[float]:
        return [m.get(key) for c, ms in per_case.items() if c.startswith(prefix) for m in ms]

    claims: list[Claim] = []
    med, worst = _stats(vals("", "convergence_time"))
    claims.append(Claim(
        "convergence after control starts (all cases)", "< 1 s", med, worst, "s",
        None if worst is None else worst < 1.0,
        "reaching time (eq. 14): from t_control until |e| first enters the steady-state "
        "band max(5 % of |e0|, 99th percentile of |e| over the last half of control)",
    ))  # fmt: skip
    for n in ("n10", "n4"):
        med, worst = _stats(vals(n, "ss_max_force_component"))
        claims.append(Claim(
            f"forces after the transient within +-3 N ({n})", "|f_i,x|, |f_i,y| <= 3 N", med,
            worst, "N", None if worst is None else worst <= 3.0,
            "max over robots and components, from t_control + max(1 s, convergence); "
            + ("the paper states it for n = 10" if n == "n4" else "references in REPORT"),
        ))  # fmt: skip
    ratios = []
    for case, ms in per_case.items():
        twin = case.replace("n10-", "n4-")
        if case.startswith("n10-") and twin in per_case:
            for a, b in zip(ms, per_case[twin], strict=False):
                if a.get("ss_rms_force") and b.get("ss_rms_force"):
                    ratios.append(a["ss_rms_force"] / b["ss_rms_force"])
    med, worst = _stats(ratios)
    claims.append(Claim(
        "residual forces smaller with 10 robots than with 4", "n10 < n4", med, worst,
        "RMS force ratio n10/n4", None if worst is None else worst < 1.0,
        "per-robot RMS force after the transient, same reference and trial",
    ))  # fmt: skip
    med, worst = _stats(vals("", "error_over_zeta_rms"))
    claims.append(Claim(
        "residual oscillation of e bounded by the estimation error zeta", "|e| <= |zeta|",
        med, worst, "RMS |e| / RMS |zeta|", None if worst is None else worst <= 1.0,
        "zeta_i = x - x_hat_i, robots' own twist estimates, after the transient",
    ))  # fmt: skip
    med, worst = _stats(vals("", "error_over_zeta_max"))
    claims.append(Claim(
        "... in the worst instant", "max|e| <= max|zeta|", med, worst, "max |e| / max |zeta|",
        None if worst is None else worst <= 1.0, "",
    ))  # fmt: skip
    med, worst = _stats(vals("n10", "estimation_time"))
    claims.append(Claim(
        "estimation phase duration (n = 10)", "145 s", med, worst, "s",
        None if worst is None else worst <= 145.0 + 1e-9, "the schedule agreed before the start",
    ))  # fmt: skip
    med, worst = _stats(vals("n4", "estimation_time"))
    n10 = _stats(vals("n10", "estimation_time"))[1]
    claims.append(Claim(
        "estimation phase duration (n = 4)", "less than n = 10", med, worst, "s",
        None if worst is None or n10 is None else worst < n10, "",
    ))  # fmt: skip
    med, worst = _stats(vals("", "m_err"))
    claims.append(Claim(
        "mass estimate", f"+-{PAPER_M_ERR} kg", med, worst, "kg (max over robots)",
        None if worst is None else worst <= PAPER_M_ERR, "at the end of estimation",
    ))  # fmt: skip
    med, worst = _stats(vals("", "J_err"))
    claims.append(Claim(
        "moment of inertia estimate", f"+-{PAPER_J_ERR} kg m^2", med, worst,
        "kg m^2 (max over robots)", None if worst is None else worst <= PAPER_J_ERR, "",
    ))  # fmt: skip
    for k, axis in enumerate("xy"):
        errs = [m["zC_err_xy"][k] for ms in per_case.values() for m in ms if "zC_err_xy" in m]
        med, worst = _stats(errs)
        claims.append(Claim(
            f"CoM estimate, {axis} component", f"sigma {PAPER_ZC_STD[k]} m", med, worst,
            "m (max over robots)", None if med is None else med <= PAPER_ZC_STD[k],
            "pass if the median error is within one paper sigma",
        ))  # fmt: skip
    return claims


def reproduce(
    out: Path,
    *,
    seeds: int = 3,
    quiet: bool = False,
    quick: bool = False,
    jobs: int | None = None,
    animate: bool = True,
) -> list[Claim]:
    """Run the campaign into ``out``, write figures, ``REPORT.md``; return the claims."""
    if seeds < 1:
        from coopmanip.errors import CoopmanipError

        raise CoopmanipError(f"--seeds must be >= 1, got {seeds}")
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    tasks = [
        (preset, j, str(out / case / f"trial-{j}"), quick, j == 0, animate and j == 0)
        for case, preset in CASES
        for j in range(seeds)
    ]
    jobs = jobs or min(2, os.cpu_count() or 1)
    done = 0
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for d in pool.map(_run_trial, tasks):
                done += 1
                if not quiet:
                    print(f"[{done}/{len(tasks)}] {d}", file=sys.stderr)
    else:
        for task in tasks:
            d = _run_trial(task)
            done += 1
            if not quiet:
                print(f"[{done}/{len(tasks)}] {d}", file=sys.stderr)
    per_case: dict[str, list[dict]] = {}
    runs0: dict[str, RunResult] = {}
    for case, _preset in CASES:
        per_case[case] = []
        for j in range(seeds):
            run = load_run(out / case / f"trial-{j}")
            per_case[case].append(trial_metrics(run))
            if j == 0:
                runs0[case] = run
    _figures(out, runs0)
    claims = _claims(per_case)
    _add_bounds(claims, trial_scenario("paper-n10", 0, quick))
    elapsed = time.perf_counter() - t_start
    _write_report(out, claims, per_case, seeds, elapsed, quick)
    if not quiet:
        print(f"wrote {out / 'REPORT.md'} and figures in {out} ({elapsed:.1f} s)")
    return claims


def _add_bounds(claims: list[Claim], scenario: dict[str, Any]) -> None:
    """Put the Cramér–Rao bound (``coopmanip bound``, n = 10) beside each estimate claim;
    a quoted error below what any estimator can typically reach is marked unattainable."""
    from coopmanip.estimation.bound import attainable, claim_bounds

    bounds = claim_bounds(scenario)
    quoted = {"mass estimate": ("m", PAPER_M_ERR), "moment of inertia estimate": ("J", PAPER_J_ERR)}
    for c in claims:
        key = quoted.get(c.text, ("z_C", None) if c.text.startswith("CoM estimate") else None)
        if key is None:
            continue
        b = bounds[key[0]]
        c.note = f"{c.note}; {b['note']}" if c.note else b["note"]
        if key[1] is not None and not attainable(key[1], b["schedule"]):
            c.passed = None
            c.verdict = f"unattainable: bound {b['schedule']:.3g}"


def _figures(out: Path, runs0: dict[str, RunResult]) -> None:
    from coopmanip.plots import plot_paper_figure, plot_whole_run

    plot_whole_run(runs0["n10-sinusoid"], out / "fig3_n10")
    plot_paper_figure(
        [(runs0["n10-sinusoid"], "n = 10, sinusoidal reference"),
         (runs0["n10-constant"], "n = 10, constant reference")], out / "fig4_n10",
    )  # fmt: skip
    plot_paper_figure(
        [(runs0["n4-sinusoid"], "n = 4, sinusoidal reference"),
         (runs0["n4-constant"], "n = 4, constant reference")], out / "fig5_n4",
    )  # fmt: skip


def _write_report(out, claims, per_case, seeds, elapsed, quick) -> None:
    lines = [
        "# coopmanip: reproduction of Sec. V",
        "",
        f"{len(per_case)} cases x {seeds} trials{' (quick schedule)' if quick else ''}; "
        f"wall time {elapsed:.1f} s. Line graph, sigma = 0.2 m/s, m = 50 kg, "
        "J = 86.91 kg m^2 (load and grasp: see the presets). Each run estimates the load "
        "(Sec. IV-A), then the robust law of Prop. IV.1 tracks the reference on the robots' "
        "own estimates. Figures: `fig3_n10.png` (Fig. 3), `fig4_n10.png` (Fig. 4), "
        "`fig5_n4.png` (Fig. 5); each case's `trial-0/` has all figures and an animation.",
        "",
        "| claim | paper | median | worst | unit | verdict | note |",
        "|---|---|---|---|---|---|---|",
        *[c.row() for c in claims],
        "",
        "## Per case (median over trials)",
        "",
        "| case | e0 | convergence [s] | max force comp. [N] | RMS force [N] | RMS error | "
        "RMS zeta | m err [kg] | J err [kg m^2] | z_C err [m] | median z_i err [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    keys = ("e0", "convergence_time", "ss_max_force_component", "ss_rms_force",
            "ss_rms_error", "ss_rms_zeta", "m_err", "J_err", "zC_err", "zi_err_median")  # fmt: skip
    for case, ms in per_case.items():
        cells = []
        for key in keys:
            med = _stats([m.get(key) for m in ms])[0]
            cells.append("n/a" if med is None else f"{med:.3g}")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    summary = {"claims": [c.__dict__ for c in claims], "cases": per_case,
               "seeds": seeds, "quick": quick, "wall_time_s": elapsed}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
