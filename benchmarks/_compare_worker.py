"""Worker of ``compare_sources.py``: one version of the package, timed runs on request.

``python _compare_worker.py MODE`` warms up (two runs), prints ``ready``, then for every
line read from stdin does one timed run and prints its time per robot-step (ns, CPU time
of this thread). The version is whichever ``coopmanip`` the import path finds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from collections.abc import Callable

from bench_core import floor_run, full_spec, paper_spec
from coopmanip.sim.draws import no_thread
from coopmanip.sim.engine import EngineRun, simulate


def _timed(fn: Callable[[], object], robot_steps: int) -> float:
    t0 = time.thread_time()
    fn()
    return (time.thread_time() - t0) / robot_steps * 1e9


def runner(mode: str) -> Callable[[], float]:
    """The timed run of ``mode`` (see ``compare_sources.py``)."""
    if mode in ("partial", "floor"):
        ps = paper_spec(200.0)
        steps = ps.n_steps * ps.n
        if mode == "floor":
            return lambda: _timed(lambda: floor_run(ps), steps)
        return lambda: _timed(lambda: simulate(ps), steps)
    if mode in ("ring10k-partial", "ring10k-full"):
        # bench_core's large team: n = 10,000 on a ring, 0.2 s (the full pipeline's Step 1)
        make = paper_spec if mode == "ring10k-partial" else full_spec
        big = dataclasses.replace(make(0.2, n=10000, graph="ring"), log_every=10)
        return lambda: _timed(lambda: simulate(big), big.n_steps * big.n)
    fs = full_spec(200.0)
    if mode == "full":
        return lambda: _timed(lambda: simulate(fs), fs.n_steps * fs.n)
    if mode.startswith("span:"):
        _, a, b = mode.split(":")
        ka, kb = round(float(a) / fs.dt), round(float(b) / fs.dt)
        if not 0 <= ka < kb <= fs.n_steps:
            end = fs.n_steps * fs.dt
            raise SystemExit(f"span {a}..{b} s is not inside the run (0 .. {end:g} s)")

        def span() -> float:
            r = EngineRun(fs)
            r.advance(ka)
            try:
                return _timed(lambda: r.advance(kb), (kb - ka) * fs.n)
            finally:
                r.close_draws()

        return span
    raise SystemExit(
        f"unknown mode {mode!r}: partial, full, floor, span:A:B, ring10k-partial, ring10k-full"
    )


def main() -> None:
    mode = sys.argv[1]
    fn = runner(mode)
    with no_thread() if mode != "partial" else contextlib.nullcontext():
        fn()
        fn()
        print("ready", flush=True)
        for _line in sys.stdin:
            print(f"{fn():.3f}", flush=True)


if __name__ == "__main__":
    main()
