"""Run every benchmark and print their tables (``make bench``; ``--quick`` for a short pass).

Sections: core engine (``bench_core``), the cost of each estimation stage
(``bench_stages``), decentralized estimator (``bench_estimation``),
figures and animation (``bench_viz``), campaigns (``bench_campaign``: sweep throughput,
local and Dask overhead) and MuJoCo backend (``bench_mujoco``, skipped with a note when
``mujoco`` is not importable). Results are also written as JSON under
``benchmarks/results/``; the networked runtime (``bench_runtime``: one process per robot
over Zenoh) comes last. The machine is shared and noisy: each figure is a median of
repeated runs, and speed-ups are ratios measured in the same run.
"""

from __future__ import annotations

import datetime
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import bench_bound  # noqa: E402
import bench_campaign  # noqa: E402
import bench_core  # noqa: E402
import bench_estimation  # noqa: E402
import bench_stages  # noqa: E402
import bench_viz  # noqa: E402
from _util import machine  # noqa: E402


def _section(title: str, module, quick: bool) -> None:
    print(f"## {title}\n", flush=True)
    t0 = time.perf_counter()
    print(module.report(module.main(quick=quick)))
    print(f"\n(section wall time {time.perf_counter() - t0:.0f} s)\n", flush=True)


def main() -> None:
    quick = "--quick" in sys.argv
    m = machine()
    load = "n/a" if m["load_avg_1min"] is None else f"{m['load_avg_1min']:.2f}"
    src = bench_estimation.src_fingerprint()
    now = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    print(
        f"# coopmanip benchmarks{' (quick)' if quick else ''}\n\n{now}; Python {m['python']}, "
        f"{m['machine']}, {m['cpus']} CPUs, load average (1 min) at start "
        f"{load}; sources sha1 {src}\n",
        flush=True,
    )
    _section("core", bench_core, quick)
    _section("stages (where the full pipeline's time goes)", bench_stages, quick)
    _section("estimation", bench_estimation, quick)
    _section("viz", bench_viz, quick)
    _section("campaign", bench_campaign, quick)
    _section("estimation against the Cramér–Rao bound", bench_bound, quick)
    try:
        import mujoco  # noqa: F401

        import bench_mujoco
    except (ImportError, OSError) as e:
        print(
            f"## mujoco\n\nskipped: `mujoco` is not importable ({e}); install it with "
            "`pip install -e '.[test]'`."
        )
    else:
        _section("mujoco", bench_mujoco, quick)
    import bench_runtime

    _section("runtime (one process per robot over Zenoh)", bench_runtime, quick)


if __name__ == "__main__":
    main()
