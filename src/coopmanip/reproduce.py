"""``coopmanip reproduce``: the simulation campaign of Sec. V and its report.

Cases: n = 4 and n = 10 robots (line graph, sigma = 0.2 m/s), each with a sinusoidal and a
constant twist reference (presets ``paper-n10``, ``paper-n10-const``, ``paper-n4``,
``paper-n4-const``): the robots first estimate the load (Sec. IV-A), then track the
reference with the robust law on their own estimates (Prop. IV.1), as in Fig. 3.
``seeds`` independent trials per case: trial ``j`` draws its own reference (amplitudes and
phases, or the constant's direction and size, scaled from the preset's by seeded random
factors - "several independent trials using different velocity references", Sec. V) and
its own noise seed.

The campaign is the shipped campaign file ``sec5`` (``sec5-quick`` for ``--quick``) run by
:func:`coopmanip.campaign.sweep.sweep`: ``DIR/results.parquet`` has one row per trial,
identified by the hash of its resolved scenario and seed; each trial's run directory
``DIR/<case>/trial-<j>/`` holds that id in ``trial.json``. A re-run reuses exactly the
trials whose id matches (a trial whose scenario differs, e.g. ``--quick`` against a full
run, or whose run directory does not load, is run again). ``DIR/REPORT.md`` is built from
the table's rows of the campaign's trials only: every claim of Sec. V with the paper's
value and the measured one (median and worst over trials), pass or miss;
``DIR/summary.json`` holds the numbers; ``DIR/fig3_n10.png``, ``fig4_n10.png``,
``fig5_n4.png`` are laid out like the paper's figures (``DIR/figures.json``: which trials
they show; a re-run draws them again only if one of those changed), and each case's trial 0
has the first-look figures (:data:`coopmanip.viz.figures.FIRST_LOOK`; ``coopmanip plot``
draws the others) and an animation (none with ``--no-animations``). Interrupting (Ctrl-C,
SIGTERM) keeps every finished trial.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import CoopmanipError
from coopmanip.model.geometry import rot
from coopmanip.results import RunResult
from coopmanip.scenario.loader import load_scenario, resolve_table
from coopmanip.scenario.models import Scenario

__all__ = [
    "CASES", "CASE_COLUMNS", "CLAIM_EXTRA_COLUMNS", "QUICK", "REPORT_SECTIONS", "Claim",
    "ReproductionInterrupted", "build_report", "perturb_reference", "reproduce",
    "trial_metrics", "trial_scenario",
]  # fmt: skip

#: (case name, preset); the same cases as the campaign files ``sec5`` and ``sec5-quick``
CASES: tuple[tuple[str, str], ...] = (
    ("n10-sinusoid", "paper-n10"),
    ("n10-constant", "paper-n10-const"),
    ("n4-sinusoid", "paper-n4"),
    ("n4-constant", "paper-n4-const"),
)

#: ``--quick``: shorter estimation schedules (for CI and a first look), same claims; the
#: campaign file ``sec5-quick`` holds the same values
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


class ReproductionInterrupted(KeyboardInterrupt):
    """The campaign was stopped (Ctrl-C or SIGTERM); finished trials are kept."""

    def __init__(self, signum: int | None) -> None:
        super().__init__()
        self.signal = signum


def perturb_reference(scenario: dict[str, Any], trial: int) -> dict[str, Any]:
    """Trial ``trial``'s reference: the scenario's, with seeded random factors (trial 0
    keeps it). Sinusoid: amplitudes x U(0.7, 1.3), phases + U(-pi, pi); constant: the
    velocity rotated by U(-pi, pi) and scaled, omega scaled, by U(0.7, 1.3)."""
    rng = np.random.default_rng([2024, trial])
    ref = dict(scenario["reference"])
    if trial > 0:
        if ref["type"] == "sinusoid":
            ref["amplitude"] = [a * rng.uniform(0.7, 1.3) for a in ref["amplitude"]]
            ref["phase"] = [p + rng.uniform(-np.pi, np.pi) for p in ref["phase"]]
        elif ref["type"] == "constant":
            ang = rng.uniform(-np.pi, np.pi)
            v = np.asarray(ref["value"][:2])
            v = rot(ang, v) * rng.uniform(0.7, 1.3)
            ref["value"] = [float(v[0]), float(v[1]), ref["value"][2] * rng.uniform(0.7, 1.3)]
    return {**scenario, "reference": ref}


def trial_scenario(preset: str, trial: int, quick: bool = False) -> Scenario:
    """The resolved scenario of one trial: the preset with a trial-specific reference
    (:func:`perturb_reference`) and seed (the preset's + 1000 ``trial``)."""
    over = list(QUICK["n10" if "n10" in preset else "n4"]) if quick else []
    base = load_scenario(preset, over)
    s = perturb_reference(base.as_dict(), trial)
    s["seed"] = int(base.seed) + 1000 * trial
    return resolve_table(s)


#: Extra columns of the claims table, shown between "verdict" and "note": a claim puts
#: its cell for column ``c`` in ``Claim.extra[c]`` (empty when absent). Append here to
#: add a column (e.g. an estimation bound) without touching the rest of the report.
CLAIM_EXTRA_COLUMNS: list[str] = []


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
    extra: dict[str, str] = field(default_factory=dict)
    verdict: str = ""  #: replaces pass/miss when set (e.g. "unattainable: bound X")

    def row(self) -> str:
        def fmt(v: float | None) -> str:
            return "n/a" if v is None else f"{v:.4g}"

        def esc(text: str) -> str:
            return text.replace("|", "\\|")

        verdict = self.verdict or {True: "pass", False: "**miss**", None: "n/a"}[self.passed]
        extra = "".join(f"{esc(self.extra.get(c, ''))} | " for c in CLAIM_EXTRA_COLUMNS)
        return (
            f"| {esc(self.text)} | {esc(self.paper)} | {fmt(self.median)} | "
            f"{fmt(self.worst)} | {esc(self.unit)} | {verdict} | {extra}{esc(self.note)} |"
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


def _stats(values: list[float | None]) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None and np.isfinite(x)]
    if not v:
        return None, None
    return float(np.median(v)), float(np.max(v))


def _claims(per_case: dict[str, list[dict]]) -> list[Claim]:
    def vals(prefix: str, key: str) -> list[float | None]:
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


#: Columns of the per-case table: (header, key of :func:`trial_metrics`), median over the
#: case's trials. Append to add a column.
CASE_COLUMNS: list[tuple[str, str]] = [
    ("e0", "e0"), ("convergence [s]", "convergence_time"),
    ("max force comp. [N]", "ss_max_force_component"), ("RMS force [N]", "ss_rms_force"),
    ("RMS error", "ss_rms_error"), ("RMS zeta", "ss_rms_zeta"), ("m err [kg]", "m_err"),
    ("J err [kg m^2]", "J_err"), ("z_C err [m]", "zC_err"),
    ("median z_i err [m]", "zi_err_median"),
]  # fmt: skip

#: Further report sections: each gets the :class:`ReportData` and returns markdown lines,
#: appended to REPORT.md in order.
REPORT_SECTIONS: list[Callable[[ReportData], list[str]]] = []


@dataclass
class ReportData:
    """What REPORT.md is built from (all from the campaign table).

    ``per_case``: case -> the :func:`trial_metrics` dicts of its trials (seed order);
    ``rows``: case -> that case's table rows (every column, see
    :mod:`coopmanip.campaign.table`); ``failed``: rows of trials that failed.
    """

    out: Path
    campaign: str
    seeds: int
    quick: bool
    per_case: dict[str, list[dict[str, Any]]]
    rows: dict[str, list[dict[str, Any]]]
    failed: list[dict[str, Any]]
    claims: list[Claim] = field(default_factory=list)
    elapsed: float = 0.0
    #: whether every case's first trial has an animation (``reproduce --no-animations``: no)
    animated: bool = False


def _unflatten(row: dict[str, Any], prefix: str = "metric.sec5.") -> dict[str, Any]:
    """A row's ``metric.sec5.*`` columns back into a :func:`trial_metrics` dict (lists,
    stored as ``key.0``, ``key.1``, ..., rebuilt)."""
    out: dict[str, Any] = {}
    lists: dict[str, dict[int, Any]] = {}
    for col, v in row.items():
        if not col.startswith(prefix):
            continue
        key = col[len(prefix) :]
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        head, _, idx = key.rpartition(".")
        if head and idx.isdigit():
            lists.setdefault(head, {})[int(idx)] = v
        elif v is not None:
            out[key] = v
    for head, items in lists.items():
        if all(v is not None for v in items.values()):
            out[head] = [items[i] for i in sorted(items)]
    return out


def reproduce(
    out: Path,
    *,
    seeds: int = 3,
    quiet: bool = False,
    quick: bool = False,
    jobs: int | None = None,
    animate: bool = True,
    scheduler: str | None = None,
) -> list[Claim]:
    """Run the campaign into ``out``, write figures, ``REPORT.md``; return the claims.

    ``jobs``: trials at once on local processes (default ``min(2, cpus)``); ``scheduler``:
    a Dask scheduler address or ``"local"`` instead. Raises
    :class:`ReproductionInterrupted` when stopped (finished trials kept) and
    :class:`~coopmanip.errors.CoopmanipError` after writing the report if a trial failed.
    """
    from coopmanip.campaign.spec import load_campaign
    from coopmanip.campaign.sweep import sweep

    if seeds < 1:
        raise CoopmanipError(f"--seeds must be >= 1, got {seeds}")
    if jobs is not None and jobs < 1:
        raise CoopmanipError(f"--jobs must be >= 1, got {jobs}")
    campaign = load_campaign("sec5-quick" if quick else "sec5", seeds=seeds)
    if not animate:
        campaign.animations = "none"
    workers = jobs or (None if scheduler else min(2, os.cpu_count() or 1))
    result = sweep(campaign, out, workers=workers, scheduler=scheduler, quiet=quiet)
    if result.interrupted:
        raise ReproductionInterrupted(result.signal)
    claims = build_report(out, elapsed=result.elapsed_s)
    failed = result.counts.get("failed", 0)
    if failed:
        raise CoopmanipError(
            f"{failed} of {result.total} trials failed (messages in {out / 'REPORT.md'} and "
            f"the 'error' column of {out / 'results.parquet'}); the report uses the others"
        )
    if not quiet:
        print(f"wrote {out / 'REPORT.md'} and figures in {out} ({result.elapsed_s:.1f} s)")
    return claims


def build_report(out: Path, *, elapsed: float = 0.0) -> list[Claim]:
    """REPORT.md, summary.json and the figures of ``out`` from its campaign table: only
    rows whose trial id is one of the campaign's (``campaign.json``) are used."""
    from coopmanip.campaign.sweep import plan_file
    from coopmanip.campaign.table import ResultsTable

    out = Path(out)
    plan = plan_file(out)
    wanted = plan["trial_ids"]
    have = ResultsTable(out).rows()
    rows = [have[t] for t in wanted if t in have]
    rows.sort(key=lambda r: (r["point"], r["seed_index"]))
    labels = [case for case, _ in CASES]
    data = ReportData(
        out=out, campaign=plan["name"], seeds=int(plan["seeds"]),
        quick=plan["name"].endswith("quick"), per_case={c: [] for c in labels},
        rows={c: [] for c in labels}, failed=[r for r in rows if r["status"] == "failed"],
        elapsed=elapsed,
    )  # fmt: skip
    for r in rows:
        if r["status"] != "failed" and r["label"] in data.per_case:
            data.per_case[r["label"]].append(_unflatten(r))
            data.rows[r["label"]].append(r)
    first = {
        case: r
        for case, rs in data.rows.items()
        for r in rs[:1]
        if r["seed_index"] == 0 and r.get("run_dir")
    }
    from coopmanip.estimation.claims import bounds_beside
    from coopmanip.viz.paper_figures import draw_paper_figures

    data.animated = bool(first) and all(
        any((out / r["run_dir"]).glob("animation.*")) for r in first.values()
    )
    bound_scenario = trial_scenario("paper-n10", 0, data.quick)
    with bounds_beside(bound_scenario, out / BOUNDS_FILE):
        draw_paper_figures(out, first)
    data.claims = _claims(data.per_case)
    _add_bounds(data.claims, bound_scenario, out / BOUNDS_FILE)
    _write_report(data)
    return data.claims


#: the report's Cramér–Rao bounds, kept with what they were computed from
BOUNDS_FILE = "bounds.json"


def _add_bounds(claims: list[Claim], scenario: Scenario, kept: Path) -> None:
    """Put the Cramér–Rao bound (``coopmanip bound``, n = 10) beside each estimate claim;
    a quoted error below what any estimator can typically reach is marked unattainable.
    The bounds are kept in ``kept`` (read again while the scenario and sources are the
    same)."""
    from coopmanip.estimation.bound import attainable
    from coopmanip.estimation.claims import claim_bounds

    bounds = claim_bounds(scenario, kept=kept)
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


def _write_report(data: ReportData) -> None:
    out, per_case, claims = data.out, data.per_case, data.claims
    n_trials = sum(len(v) for v in per_case.values())
    extra_h = "".join(f"{c} | " for c in CLAIM_EXTRA_COLUMNS)
    extra_s = "---|" * len(CLAIM_EXTRA_COLUMNS)
    lines = [
        "# coopmanip: reproduction of Sec. V",
        "",
        f"{len(per_case)} cases x {data.seeds} trials{' (quick schedule)' if data.quick else ''}"
        f" (campaign `{data.campaign}`, {n_trials} trials in the table"
        + (f", wall time {data.elapsed:.1f} s" if data.elapsed else "")
        + "). Line graph, "
        "sigma = 0.2 m/s, m = 50 kg, J = 86.91 kg m^2 (load and grasp: see the presets). "
        "Each run estimates the load (Sec. IV-A), then the robust law of Prop. IV.1 tracks "
        "the reference on the robots' own estimates. Figures: `fig3_n10.png` (Fig. 3), "
        "`fig4_n10.png` (Fig. 4), `fig5_n4.png` (Fig. 5); each case's `trial-0/` has the "
        "first-look figures (`twist.png`, `whole_run.png`, `topview.png`"
        + (") and an animation" if data.animated else "; no animation: `coopmanip animate DIR`")
        + " (`coopmanip plot DIR` draws the other figures). Every trial is a row of "
        "`results.parquet`.",
        "",
        f"| claim | paper | median | worst | unit | verdict | {extra_h}note |",
        f"|---|---|---|---|---|---|{extra_s}---|",
        *[c.row() for c in claims],
    ]
    if data.failed:
        lines += ["", f"**{len(data.failed)} trials failed** and are not in the statistics:", ""]
        lines += [f"- {r['label']} trial {r['seed_index']} (seed {r['seed']}): {r['error']}"
                  for r in data.failed]  # fmt: skip
    lines += [
        "",
        "## Per case (median over trials)",
        "",
        "| case | " + " | ".join(h for h, _ in CASE_COLUMNS) + " |",
        "|---|" + "---|" * len(CASE_COLUMNS),
    ]
    for case, ms in per_case.items():
        cells = []
        for _, key in CASE_COLUMNS:
            med = _stats([m.get(key) for m in ms])[0]
            cells.append("n/a" if med is None else f"{med:.3g}")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    for section in REPORT_SECTIONS:
        lines += ["", *section(data)]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    summary = {"claims": [c.__dict__ for c in claims], "cases": per_case,
               "seeds": data.seeds, "quick": data.quick, "campaign": data.campaign,
               "failed": [{k: r[k] for k in ("label", "seed_index", "seed", "error")}
                          for r in data.failed],
               "wall_time_s": data.elapsed}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
