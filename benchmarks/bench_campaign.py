"""Campaign benchmarks (issue: campaigns): throughput of ``coopmanip sweep`` against the
number of local workers, the per-trial overhead of the Dask path against local processes,
and both against the bare ``simulate`` call, all measured in the same run.

Workloads:
- ``paper-n4`` (default duration 155 s, estimation then robust control, no figures, no
  run directories): one trial per seed. The target is 1,000 trials in <= 2 minutes on 2
  cores; by default a reduced count is run and the 1,000-trial time extrapolated from the
  measured start-up and throughput (``--trials 1000`` runs them all).
- a tiny trial (paper-n4, partial law, 1 s): nearly all of its cost is the campaign's own
  (scheduling, transfer, metrics, the table), so it measures the per-trial overhead.

Each sweep writes into a fresh temporary directory. Wall times include the workers'
start-up; throughput is trials per second after the first result. The per-trial cost of a
path is ``wall * workers / trials`` (CPU-seconds of workers per trial); its overhead is
that minus the bare in-process ``run_scenario`` time of the same trial.

Run: ``.venv/bin/python benchmarks/bench_campaign.py [--quick] [--trials N] [--only PATHS]``
(``--trials 1000 --only local_2``: the target itself, measured rather than extrapolated).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from _util import median_time, save  # noqa: I001
from coopmanip.campaign.executors import DaskExecutor, LocalExecutor, SerialExecutor
from coopmanip.campaign.spec import parse_campaign
from coopmanip.campaign.sweep import sweep
from coopmanip.runner import run_scenario
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import simulate

TARGET_1000_S = 120.0


def _campaign(name: str, seeds: int, overrides: list[str]):
    data = {"name": name, "base": "paper-n4", "set": overrides, "seeds": seeds}
    return parse_campaign(data, source=f"{name}.toml")


class _Timed:
    """Wraps an executor: records when the first and the last result arrived."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.workers = inner.workers
        self.description = inner.description
        self.first = self.last = None

    def run(self, fn, tasks):
        for item in self.inner.run(fn, tasks):
            now = time.perf_counter()
            self.first = self.first or now
            self.last = now
            yield item

    def close(self) -> None:
        self.inner.close()


def _sweep(campaign, make_executor) -> dict:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        ex = _Timed(make_executor())
        try:
            res = sweep(campaign, Path(d) / "out", executor=ex, quiet=True)
        finally:
            ex.close()
        wall = time.perf_counter() - t0
    n = res.ran
    assert res.counts.get("ok", 0) == n == len(campaign.points) * len(campaign.seeds), res
    steady = (n - 1) / (ex.last - ex.first) if n > 1 and ex.last > ex.first else None
    return {
        "trials": n,
        "workers": ex.workers,
        "wall_s": wall,
        "startup_s": ex.first - t0,
        "throughput_per_s": steady,
        "worker_s_per_trial": wall * ex.workers / n,
    }


def main(quick: bool = False, trials: int | None = None, only: tuple[str, ...] = ()) -> dict:
    """``only``: run just these paper-n4 paths (``serial_1``, ``local_1``, ``local_2``,
    ``dask_2``) and no tiny trials, e.g. ``--trials 1000 --only local_2`` for the target."""
    n_big = trials or (6 if quick else 12)
    n_tiny = 20 if quick else 40
    out: dict = {"trials": n_big, "tiny_trials": n_tiny}
    big = load_scenario("paper-n4")
    simulate(build_spec(big))  # load / compile the kernels
    rep = 3 if quick else 5
    out["bare_simulate_s"] = median_time(lambda: simulate(build_spec(big)), repeat=rep)
    out["bare_run_scenario_s"] = median_time(lambda: run_scenario(big, None, plots=False), rep)
    tiny_over = ["controller.type=partial", "duration=1"]
    tiny = load_scenario("paper-n4", tiny_over)
    out["tiny_run_scenario_s"] = median_time(lambda: run_scenario(tiny, None, plots=False), 20)

    camp = _campaign("bench-n4", n_big, [])
    paths = {
        "serial_1": SerialExecutor,
        "local_1": lambda: LocalExecutor(1),
        "local_2": lambda: LocalExecutor(2),
        "dask_2": lambda: DaskExecutor("local", 2),
    }
    unknown = set(only) - set(paths)
    if unknown:
        raise SystemExit(f"--only: unknown path(s) {sorted(unknown)}; allowed: {list(paths)}")
    out["paper_n4"] = {k: _sweep(camp, f) for k, f in paths.items() if not only or k in only}
    camp_t = _campaign("bench-tiny", n_tiny, tiny_over)
    out["tiny"] = (
        {}
        if only
        else {
            "serial_1": _sweep(camp_t, SerialExecutor),
            "local_2": _sweep(camp_t, lambda: LocalExecutor(2)),
            "dask_2": _sweep(camp_t, lambda: DaskExecutor("local", 2)),
        }
    )
    bare = out["bare_run_scenario_s"]["median_s"]
    bare_t = out["tiny_run_scenario_s"]["median_s"]
    for key, r in out["paper_n4"].items():
        r["overhead_s_per_trial"] = r["worker_s_per_trial"] - bare
        if r["throughput_per_s"]:
            r["extrapolated_1000_s"] = r["startup_s"] + 999 / r["throughput_per_s"]
        r["path"] = key
    for key, r in out["tiny"].items():
        r["overhead_s_per_trial"] = r["worker_s_per_trial"] - bare_t
        r["path"] = key
    l1, l2 = out["paper_n4"].get("local_1"), out["paper_n4"].get("local_2")
    if l1 and l2 and l1["throughput_per_s"] and l2["throughput_per_s"]:
        out["speedup_2_vs_1"] = l2["throughput_per_s"] / l1["throughput_per_s"]
    t = out["tiny"]
    if t:
        out["dask_vs_local_overhead_s"] = (
            t["dask_2"]["overhead_s_per_trial"] - t["local_2"]["overhead_s_per_trial"]
        )
    save(("campaign_quick" if quick else "campaign") + ("_" + "_".join(only) if only else ""), out)
    return out


def _ms(x: float | None) -> str:
    return "n/a" if x is None else f"{x * 1e3:.1f} ms"


def report(out: dict) -> str:
    lines = [
        f"bare in-process paper-n4 (155 s, estimation + robust law): simulate "
        f"{out['bare_simulate_s']['median_s']:.3f} s, run_scenario (+ metrics) "
        f"{out['bare_run_scenario_s']['median_s']:.3f} s; tiny trial (partial, 1 s) "
        f"{_ms(out['tiny_run_scenario_s']['median_s'])}",
        "",
        f"| paper-n4, {out['trials']} trials | workers | wall | start-up | trials/s | "
        "worker-s per trial | overhead per trial | 1,000 trials (extrapolated) | target |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, r in out["paper_n4"].items():
        ext = r.get("extrapolated_1000_s")
        verdict = "-" if ext is None else ("met" if ext <= TARGET_1000_S else "**missed**")
        lines.append(
            f"| {key} | {r['workers']} | {r['wall_s']:.1f} s | {r['startup_s']:.1f} s | "
            f"{r['throughput_per_s'] or float('nan'):.2f} | {r['worker_s_per_trial']:.3f} s | "
            f"{_ms(r['overhead_s_per_trial'])} | "
            + ("n/a" if ext is None else f"{ext:.0f} s")
            + f" | <= {TARGET_1000_S:.0f} s: {verdict} |"
        )
    if not out["tiny"]:
        return "\n".join(lines)
    lines += [
        "",
        f"| tiny trial, {out['tiny_trials']} trials | workers | wall | start-up | trials/s | "
        "worker-ms per trial | overhead per trial vs bare run_scenario |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, r in out["tiny"].items():
        lines.append(
            f"| {key} | {r['workers']} | {r['wall_s']:.1f} s | {r['startup_s']:.1f} s | "
            f"{r['throughput_per_s'] or float('nan'):.1f} | {_ms(r['worker_s_per_trial'])} | "
            f"{_ms(r['overhead_s_per_trial'])} |"
        )
    if "speedup_2_vs_1" in out:
        lines.append(f"\nthroughput, 2 local workers / 1: {out['speedup_2_vs_1']:.2f}x")
    lines.append(
        f"Dask per-trial overhead minus local processes' (tiny trials): "
        f"{_ms(out['dask_vs_local_overhead_s'])}"
    )
    return "\n".join(lines)


if __name__ == "__main__":
    args = sys.argv[1:]
    n = int(args[args.index("--trials") + 1]) if "--trials" in args else None
    only = tuple(args[args.index("--only") + 1].split(",")) if "--only" in args else ()
    print(report(main(quick="--quick" in args, trials=n, only=only)))
