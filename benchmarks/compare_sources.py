"""Is a change to the package faster? Two versions of ``src/`` timed in alternation.

On a shared machine the speed drifts by tens of percent over seconds, so timing one version
and then the other measures the machine as much as the change. Here each version runs in
worker processes of its own (warm: its numba cache loaded or compiled before timing;
``--workers`` of them, in turn, because where a process's arrays and code land in memory
moves its speed by several percent), and the two versions take turns, one run each,
``--rounds`` times; the figure is the median of
the per-round ratios ``new / base``, with its interquartile range. A ratio below 1 is a
speed-up. Times are the CPU time of the thread that runs the loop (``time.thread_time``),
so a pause of the process while another one runs does not count; the random draws of the
sensor noise are on the run's own thread in every mode but ``partial`` (there they are on
their thread, as ``bench_core`` measures the partial law, and not counted).

Modes (each a run of the paper-n10 preset, per robot-step, ns):

- ``partial``: 200 s of the partial law (``bench_core``'s paper_spec);
- ``full``: 200 s of the two-phase run (estimator + consensus, then the robust law);
- ``span:A:B``: the two-phase run from ``A`` to ``B`` s (the run up to ``A`` is untimed),
  e.g. ``span:0:40`` is Step 1 and ``span:146:186`` the tracking stage;
- ``ring10k-partial``, ``ring10k-full``: ``bench_core``'s large team, n = 10,000 on a ring,
  0.2 s, on one CPU (for the full pipeline, the start of Step 1);
- ``floor``: ``bench_core``'s floor loop (a check: a change to the package outside the
  control kernels leaves it at 1).

Run: ``.venv/bin/python benchmarks/compare_sources.py [--base REV] [--new REV]
[--rounds N] MODE ...``. ``--base`` defaults to ``HEAD`` and ``--new`` to the working
tree; a revision's ``src/`` is exported with ``git archive`` into a temporary directory and
compiled into a numba cache of its own there (about a minute per version), both removed
at the end; with ``--cache DIR`` they are kept in ``DIR`` and reused by the next
comparison of the same commit. Not part of ``make bench``: it compares sources, it does not
measure one.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from _util import save

ROOT = Path(__file__).resolve().parent.parent
WORKER = Path(__file__).resolve().parent / "_compare_worker.py"


def _export(rev: str, where: Path) -> Path:
    """``src/`` of revision ``rev`` under ``where`` (once per commit: a later comparison
    reuses it, and the numba cache compiled from it); returns the directory to import
    from."""
    sha = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", f"{rev}^{{commit}}"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    into = where / f"rev-{sha[:12]}"
    if (into / "src").is_dir():
        return into / "src"
    into.mkdir(parents=True, exist_ok=True)  # (an interrupted export left it empty)
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "src"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into / "src"


class Worker:
    """One version's worker process: timed runs of ``mode`` on request."""

    def __init__(self, src: Path, cache: Path | None, mode: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(src))
        if cache is not None:
            env["XDG_CACHE_HOME"] = str(cache)
            env.pop("NUMBA_CACHE_DIR", None)
        self.p = subprocess.Popen(
            [sys.executable, str(WORKER), mode],
            cwd=str(WORKER.parent),
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        line = self.p.stdout.readline() if self.p.stdout else ""
        if not line.startswith("ready"):
            self.p.kill()
            raise RuntimeError(f"the worker for {src} did not start (mode {mode!r})")

    def run(self) -> float:
        assert self.p.stdin is not None and self.p.stdout is not None
        self.p.stdin.write("go\n")
        self.p.stdin.flush()
        line = self.p.stdout.readline()
        if not line.strip():
            raise RuntimeError(f"a worker exited during a run (exit code {self.p.poll()})")
        return float(line)

    def close(self) -> None:
        if self.p.stdin:
            self.p.stdin.close()
        self.p.wait(timeout=60)


def compare(
    base_src: Path, new_src: Path, caches: tuple, mode: str, rounds: int, workers: int
) -> dict:
    # several processes per version: where a process's arrays and code land in memory
    # moves its speed by over ten percent (measured: the same floor loop in two processes
    # at 1.13x), so each version's runs are spread over processes that take turns
    a = [Worker(base_src, caches[0], mode) for _ in range(workers)]
    b = [Worker(new_src, caches[1], mode) for _ in range(workers)]
    ta, tb = [], []
    try:
        for r in range(rounds):
            wa, wb = a[r % workers], b[r % workers]
            if r % 2 == 0:  # who goes first alternates too
                ta.append(wa.run())
                tb.append(wb.run())
            else:
                tb.append(wb.run())
                ta.append(wa.run())
    finally:
        for w in a + b:
            w.close()
    ratio = np.array(tb) / np.array(ta)
    return {
        "mode": mode,
        "rounds": rounds,
        "workers": workers,
        "base_ns": {"median": float(np.median(ta)), "min": float(np.min(ta))},
        "new_ns": {"median": float(np.median(tb)), "min": float(np.min(tb))},
        "ratio_median": float(np.median(ratio)),
        "ratio_q1": float(np.percentile(ratio, 25)),
        "ratio_q3": float(np.percentile(ratio, 75)),
    }


def report(rows: list[dict], base: str, new: str) -> str:
    out = [
        f"base {base}, new {new} (ns per robot-step; ratio new / base, median of paired runs)",
        "",
        "| mode | base median / min | new median / min | new / base | IQR |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['mode']} | {r['base_ns']['median']:.1f} / {r['base_ns']['min']:.1f} "
            f"| {r['new_ns']['median']:.1f} / {r['new_ns']['min']:.1f} "
            f"| **{r['ratio_median']:.3f}** | {r['ratio_q1']:.3f}-{r['ratio_q3']:.3f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "modes", nargs="+", help="partial, full, floor, span:A:B, ring10k-partial, ring10k-full"
    )
    ap.add_argument("--base", default="HEAD", help="git revision (default HEAD)")
    ap.add_argument("--new", default=None, help="git revision (default: the working tree)")
    ap.add_argument("--rounds", type=int, default=16, help="paired runs per mode (default 16)")
    ap.add_argument(
        "--workers", type=int, default=3, help="processes per version, in turn (default 3)"
    )
    ap.add_argument(
        "--cache",
        default=None,
        help="keep the exported revisions' numba caches in this directory (reused by later "
        "comparisons of the same revision; default: a temporary one)",
    )
    args = ap.parse_args(argv)
    if args.rounds < 2:
        ap.error("--rounds must be at least 2")
    if args.workers < 1:
        ap.error("--workers must be at least 1")
    with tempfile.TemporaryDirectory(prefix="coopmanip-compare-") as tmp:
        t = Path(tmp)
        keep = Path(args.cache).resolve() if args.cache else t
        base_src = _export(args.base, keep)
        new_src = ROOT / "src" if args.new is None else _export(args.new, keep)
        caches = (keep / "cache", None if args.new is None else keep / "cache")
        print("(each version compiles on a cold cache first: about a minute each)", flush=True)
        rows = [
            compare(base_src, new_src, caches, m, args.rounds, args.workers) for m in args.modes
        ]
    new = args.new or "working tree"
    print(report(rows, args.base, new))
    save("compare_sources", {"base": args.base, "new": new, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
