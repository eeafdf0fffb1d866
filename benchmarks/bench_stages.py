"""Where the full pipeline's time goes: the cost per robot-step of each stage of the
estimator's schedule (the two-phase paper-n10 run, estimator + consensus, then the robust
law), against the partial law and the floor of ``bench_core`` measured in the same run,
and the share of the sensor noise's random draws.

Method: the two-phase run is simulated up to the end of each stage (``T1``, ``T1 + W``,
``T2``, ``T3``, ``T4``, then the end of the run); the runs are alternated, ``repeat``
times each, and a stage's cost is the difference of the medians of consecutive runs over
the stage's robot-steps (the run up to ``T1`` also carries the start-up of a run, a few
ms). The partial law is timed with the preset's sensor noise and without it
(``sensors.sigma = 0`` draws no normals), which measures the draws. Every run here draws
on its own thread (``sim.draws.no_thread``, one CPU, like the floor): the split is of the
work, not of what a spare CPU hides.

Run: ``.venv/bin/python benchmarks/bench_stages.py [--quick]`` (also part of ``make bench``).
"""

from __future__ import annotations

import sys

from _util import save  # noqa: I001
from bench_core import floor_run, full_spec, interleaved, paper_spec
from coopmanip.estimation import layout as E
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.draws import no_thread
from coopmanip.sim.engine import simulate

STAGES = ("Step 1 (edges)", "Step 2.1 (centroid, S)", "Step 2.3 (J)", "Step 3 (z_C)",
          "Step 4 (m)", "tracking (estimator + robust law)")  # fmt: skip


def _ends(duration: float) -> list[float]:
    c = full_spec(1.0).cfg[0]
    t1, w = float(c[E.C_T1]), float(c[E.C_WIN])
    return [t1, t1 + 2 * w, float(c[E.C_T2]), float(c[E.C_T3]), float(c[E.C_T4]), duration]


def main(quick: bool = False) -> dict:
    repeat = 3 if quick else 5
    duration = 200.0
    ends = _ends(duration)
    n = full_spec(1.0).n
    dt = full_spec(1.0).dt
    runs = {f"to {e:g} s": full_spec(e) for e in ends}
    partial = paper_spec(duration)
    quiet = build_spec(
        load_scenario(
            "paper-n10", [f"duration={duration}", 'controller.type="partial"', "sensors.sigma=0"]
        )  # fmt: skip
    )
    fns = {k: (lambda s=s: simulate(s)) for k, s in runs.items()}
    fns["partial"] = lambda: simulate(partial)
    fns["partial, no noise"] = lambda: simulate(quiet)
    fns["floor"] = lambda: floor_run(partial)
    with no_thread():
        med = {k: v["median_s"] for k, v in interleaved(fns, repeat).items()}
    steps = partial.n_steps * n
    out: dict = {"medians_s": med, "repeat": repeat, "n": n, "dt": dt, "stages": []}
    prev_t, prev_s = 0.0, 0.0
    for name, e in zip(STAGES, ends, strict=True):
        s = med[f"to {e:g} s"]
        robot_steps = round((e - prev_t) / dt) * n
        out["stages"].append(
            {"stage": name, "from_s": prev_t, "to_s": e, "ns": (s - prev_s) / robot_steps * 1e9}
        )
        prev_t, prev_s = e, s
    out["full_ns"] = med[f"to {duration:g} s"] / steps * 1e9
    out["partial_ns"] = med["partial"] / steps * 1e9
    out["partial_no_noise_ns"] = med["partial, no noise"] / steps * 1e9
    out["floor_ns"] = med["floor"] / steps * 1e9
    save("stages_quick" if quick else "stages", out)
    return out


def report(out: dict) -> str:
    fl = out["floor_ns"]
    rows = [
        "| part of the run (paper-n10, 200 s at 1 kHz) | ns per robot-step | / floor |",
        "|---|---|---|",
    ]
    for st in out["stages"]:
        rows.append(
            f"| two-phase: {st['stage']}, {st['from_s']:g}-{st['to_s']:g} s | "
            f"{st['ns']:.0f} | {st['ns'] / fl:.1f}x |"
        )
    rows += [
        f"| two-phase, whole run | {out['full_ns']:.0f} | {out['full_ns'] / fl:.1f}x |",
        f"| partial law (sensor noise 0.2 m/s) | {out['partial_ns']:.0f} | "
        f"{out['partial_ns'] / fl:.2f}x |",
        f"| partial law, no sensor noise (no random draws) | {out['partial_no_noise_ns']:.0f} | "
        f"{out['partial_no_noise_ns'] / fl:.2f}x |",
        f"| floor (load dynamics + Prop. III.1 force) | {fl:.0f} | 1 |",
    ]
    draws = out["partial_ns"] - out["partial_no_noise_ns"]
    rows.append(
        f"\nThe sensor noise's normals (two per robot-step) cost {draws:.0f} ns per robot-step "
        f"of the partial law's {out['partial_ns']:.0f} (medians of {out['repeat']} "
        "alternated runs)."
    )
    return "\n".join(rows)


if __name__ == "__main__":
    print(report(main(quick="--quick" in sys.argv)))
