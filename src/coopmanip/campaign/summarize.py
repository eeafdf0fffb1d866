"""``coopmanip summarize DIR``: statistics per point and figures of a campaign's table.

Writes ``DIR/SUMMARY.md``: the trials per point by status (and the failure rate), then
for each summarized metric a table of median, 90th percentile and worst (the maximum)
over the point's trials with status ``ok``. Figures in ``DIR/summary/``: each metric
against each varied parameter (a strip of the trials with the median marked; log axes
when the values are positive and span more than two decades, x log when a numeric
parameter spans more than a factor 20) and ``failure_rate.png`` (per point, by status).
Only trials of the campaign as last swept are used (superseded rows are not).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.errors import CoopmanipError

__all__ = ["summarize", "DEFAULT_SUMMARY"]

#: metrics summarized when the campaign file names none (those the table has)
DEFAULT_SUMMARY = (
    "ss_rms_error", "ss_max_error", "ss_max_force", "convergence_time",
    "estimation.mass_rel_error.max", "estimation.inertia_rel_error.max",
    "estimation.z_C_error.max", "estimation.v_C_ss_rms_error.max",
    "chattering.force_increment_rms",
)  # fmt: skip
_FAILED = ("failed", "diverged", "estimation-failed")


def _columns(df, keys) -> list[str]:
    cols = []
    for key in keys:
        exact = f"metric.{key}"
        found = [exact] if exact in df.columns else [
            c for c in df.columns if c.startswith(exact + ".")
        ]  # fmt: skip
        for c in found:
            if c not in cols and df[c].dtype.kind in "fiu":
                cols.append(c)
    return cols


def _fmt(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.4g}"


def _stats(values: np.ndarray) -> tuple[float | None, float | None, float | None]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None, None, None
    return float(np.median(v)), float(np.quantile(v, 0.9)), float(np.max(v))


def summarize(out: str | Path, metrics: list[str] | None = None, *, figures: bool = True) -> Path:
    """Write ``SUMMARY.md`` (and figures) for the campaign in ``out``; return its path."""
    from coopmanip.campaign.sweep import plan_file
    from coopmanip.campaign.table import read_table

    out = Path(out)
    plan = plan_file(out)
    df = read_table(out)
    df = df[df["trial_id"].isin(set(plan["trial_ids"]))].sort_values(["point", "seed_index"])
    if df.empty:
        raise CoopmanipError(f"{out}: the campaign has no finished trial yet")
    keys = metrics or plan.get("summary") or plan.get("metrics") or list(DEFAULT_SUMMARY)
    keys = [*keys, *[e for e in plan.get("extra_metrics", []) if not metrics]]
    cols = _columns(df, keys)
    if metrics and not cols:
        raise CoopmanipError(
            f"--metric: none of {', '.join(metrics)} is a numeric column of the table"
        )
    params = [f"param.{k}" for k in plan.get("varied", []) if f"param.{k}" in df.columns]
    points = df.groupby("point", sort=True)
    total = len(plan["trial_ids"])
    lines = [
        f"# Campaign {plan['name']}",
        "",
        (
            (plan.get("description") or "") + f" {len(df)} of {total} trials in the table; "
            f"{plan.get('points')} points x {plan.get('seeds')} seeds. Statistics over the "
            "trials with status ok; worst = maximum."
        ).strip(),
        "",
        "## Trials per point",
        "",
        "| point | label | trials | ok | failed | diverged | estimation-failed | failure rate |",
        "|---|---|---|---|---|---|---|---|",
    ]
    fail_rates = []
    for p, g in points:
        st = g["status"].value_counts()
        bad = int(sum(st.get(s, 0) for s in _FAILED))
        fail_rates.append(
            (str(g["label"].iloc[0]), {s: int(st.get(s, 0)) / len(g) for s in _FAILED})
        )
        lines.append(
            f"| {p} | {_esc(g['label'].iloc[0])} | {len(g)} | {int(st.get('ok', 0))} | "
            + " | ".join(str(int(st.get(s, 0))) for s in _FAILED)
            + f" | {bad / len(g):.0%} |"
        )
    errors = df[df["status"] != "ok"]
    if len(errors):
        lines += ["", "First messages of trials that did not succeed:", ""]
        for _, r in errors.head(10).iterrows():
            lines.append(
                f"- point {r['point']} seed {r['seed']} ({r['status']}): {_esc(r['error'])}"
            )
    ok = df[df["status"] == "ok"]
    for c in cols:
        head = "| point | label | n | median | p90 | worst |"
        lines += ["", f"## {c[len('metric.') :]}", "", head, "|---|---|---|---|---|---|"]
        for p, g in ok.groupby("point", sort=True):
            v = g[c].to_numpy(dtype=float)
            med, p90, worst = _stats(v)
            lines.append(
                f"| {p} | {_esc(g['label'].iloc[0])} | {int(np.isfinite(v).sum())}"
                f" | {_fmt(med)} | {_fmt(p90)} | {_fmt(worst)} |"
            )
    path = out / "SUMMARY.md"
    if figures:
        figs = _figures(out / "summary", ok, cols, params, fail_rates)
        if figs:
            lines += ["", "## Figures", "", *[f"- `{f.relative_to(out)}`" for f in figs]]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _esc(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def _numeric(values) -> np.ndarray | None:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        return None
    return arr if np.all(np.isfinite(arr)) else None


def _figures(folder: Path, ok, cols, params, fail_rates) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from coopmanip.viz.style import save_figure  # atomic, with an interrupt held meanwhile

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    rng = np.random.default_rng(0)
    for c in cols:
        y_all = ok[c].to_numpy(dtype=float)
        fin = y_all[np.isfinite(y_all)]
        if fin.size == 0:
            continue
        for p in params:
            fig, ax = plt.subplots(figsize=(6.0, 3.6), layout="constrained")
            xs = ok[p].to_numpy()
            num = _numeric(xs)
            groups = sorted(set(xs.tolist()), key=lambda v: (str(type(v)), v))
            if num is not None:
                pos = {v: float(v) for v in groups}
                if num.min() > 0 and num.max() / num.min() > 20:
                    ax.set_xscale("log")
            else:
                pos = {v: float(i) for i, v in enumerate(groups)}
                ax.set_xticks(list(pos.values()), [str(g) for g in groups], rotation=30,
                              ha="right", fontsize=8)  # fmt: skip
            spread = _spread(list(pos.values()), ax.get_xscale() == "log")
            for g in groups:
                y = y_all[xs == g]
                y = y[np.isfinite(y)]
                if y.size == 0:
                    continue
                x0 = pos[g]
                jit = rng.uniform(-1, 1, y.size) * spread
                xx = x0 * np.exp(jit) if ax.get_xscale() == "log" else x0 + jit
                ax.plot(xx, y, "o", ms=3, alpha=0.6, color="tab:blue")
                ax.plot([x0], [np.median(y)], "_", ms=18, mew=2, color="tab:red")
            if fin.min() > 0 and fin.max() / fin.min() > 100:
                ax.set_yscale("log")
            ax.set_xlabel(p[len("param.") :])
            ax.set_ylabel(c[len("metric.") :])
            ax.set_title("trials (dots) and median (bar), status ok", fontsize=9)
            f = folder / f"{_slug(c[len('metric.') :])}__vs__{_slug(p[len('param.') :])}.png"
            written += save_figure(fig, f, ("png",), dpi=110)
            plt.close(fig)
    if fail_rates:
        fig, ax = plt.subplots(figsize=(max(4.0, 0.35 * len(fail_rates) + 2), 3.4),
                               layout="constrained")  # fmt: skip
        x = np.arange(len(fail_rates))
        bottom = np.zeros(len(fail_rates))
        for s, color in zip(_FAILED, ("tab:red", "tab:orange", "tab:purple"), strict=True):
            h = np.array([r[s] for _, r in fail_rates])
            ax.bar(x, h, bottom=bottom, color=color, label=s)
            bottom += h
        ax.set_xticks(x, [lab for lab, _ in fail_rates], rotation=60, ha="right", fontsize=7)
        ax.set_ylim(0, 1)
        ax.set_ylabel("fraction of trials")
        ax.legend(fontsize=8)
        written += save_figure(fig, folder / "failure_rate.png", ("png",), dpi=110)
        plt.close(fig)
    return written


def _spread(positions: list[float], log: bool) -> float:
    if len(positions) < 2:
        return 0.1 if log else 0.15
    p = np.log(positions) if log else np.asarray(positions)
    return 0.06 * float(np.min(np.diff(np.sort(p)))) if np.ptp(p) > 0 else 0.1
