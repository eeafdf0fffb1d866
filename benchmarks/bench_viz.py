"""Visualization benchmarks: the cost of the figures of ``coopmanip run`` and the frame
rate of ``coopmanip animate``.

- ``run paper-n10`` with figures against ``--no-plots`` (target: <= 1.5x), as
  subprocesses, alternated, median of repeats;
- the load-following renderer (``animate``'s default view) at 1280 x 720, n = 10
  (target: >= 60 frames/s), and ``animate_run`` end to end (render + H.264 through the
  bundled ffmpeg), with the ``--view whole`` renderer (matplotlib) at the same size as
  the baseline measured in the same run;
- the default video length for several run lengths (target: <= 60 s).

Run: ``.venv/bin/python benchmarks/bench_viz.py [--quick]`` (also part of ``make bench``).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _util import save  # noqa: I001
from coopmanip.results import load_run
from coopmanip.viz.animate import animate_run, default_speed
from coopmanip.viz.follow import FollowRenderer
from coopmanip.viz.frames import frame_times
from coopmanip.viz.whole import FrameRenderer

CLI = [sys.executable, "-m", "coopmanip.cli"]
TARGETS = {"figures_ratio": 1.5, "follow_fps": 60.0, "video_s": 60.0}


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def figures(tmp: Path, repeat: int) -> dict:
    """``coopmanip run paper-n10`` with and without figures, alternated."""
    base = [*CLI, "run", "paper-n10", "-q"]
    _wall([*base, "--out", str(tmp / "warm"), "--no-plots"])  # numba cache
    plain, plots = [], []
    for j in range(repeat):
        plain.append(_wall([*base, "--out", str(tmp / f"np{j}"), "--no-plots"]))
        plots.append(_wall([*base, "--out", str(tmp / f"p{j}")]))
    a, b = statistics.median(plain), statistics.median(plots)
    return {
        "no_plots_s": a,
        "with_plots_s": b,
        "ratio": b / a,
        "no_plots_all_s": plain,
        "with_plots_all_s": plots,
        "figures_written": sorted(p.name for p in (tmp / "p0").glob("*.png")),
    }


def _fps(render, n_frames: int, repeat: int) -> dict:
    render(0)  # warm: fonts, caches
    rates = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in range(n_frames):
            render(k)
        rates.append(n_frames / (time.perf_counter() - t0))
    return {"fps": statistics.median(rates), "all": rates, "frames": n_frames}


def animation(run_dir: Path, tmp: Path, repeat: int, quick: bool) -> dict:
    run = load_run(run_dir)
    size = (1280, 720)
    n = 100 if quick else 200
    follow = FollowRenderer(run, fps=25, speed=default_speed(200.0), size=size)
    out = {"n": run.n, "size": list(size)}
    out["follow_render_rgba"] = _fps(follow.render_rgba, n, repeat)
    out["follow_render_rgb"] = _fps(follow.render, min(n, 100), 1)
    whole = FrameRenderer(run, fps=25, speed=default_speed(200.0), size=size)
    out["whole_render"] = _fps(whole.render, 40 if quick else 80, 1)
    out["speedup_vs_whole"] = out["follow_render_rgba"]["fps"] / out["whole_render"]["fps"]
    # end to end: animate_run writing an MP4 (render + encode), 10 s of run at 25 fps
    rates = []
    for j in range(1 if quick else repeat):
        t0 = time.perf_counter()
        info = animate_run(run_dir, tmp / f"a{j}.mp4", fps=25, speed=1.0, t_from=150.0, t_to=160.0)
        rates.append(info.n_frames / (time.perf_counter() - t0))
    out["animate_mp4_end_to_end"] = {
        "fps": statistics.median(rates),
        "all": rates,
        "frames": info.n_frames,
    }
    return out


def video_length() -> dict:
    return {
        f"{d:g}": len(frame_times(0.0, d, 25.0, default_speed(d))) / 25.0
        for d in (10.0, 60.0, 200.0, 3600.0, 86400.0)
    }


def main(quick: bool = False) -> dict:
    repeat = 1 if quick else 3
    out: dict = {"quick": quick, "targets": TARGETS, "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        # the pairs of cold runs vary by 10-20 % on this machine: more of them than of the rest
        out["figures"] = figures(tmp, 3 if quick else 6)
        out["animation"] = animation(tmp / "np0", tmp, repeat, quick)
    out["video_length_s"] = video_length()
    save("viz_quick" if quick else "viz", out)
    return out


def report(out: dict) -> str:
    f, a = out["figures"], out["animation"]
    ok = lambda good: "met" if good else "**missed**"  # noqa: E731
    fr = a["follow_render_rgba"]["fps"]
    longest = max(out["video_length_s"].values())
    lines = [
        "| benchmark | median | target |",
        "|---|---|---|",
        f"| `run paper-n10`, --no-plots | {f['no_plots_s']:.2f} s | - |",
        f"| `run paper-n10`, figures ({', '.join(f['figures_written'])}) | "
        f"{f['with_plots_s']:.2f} s | - |",
        f"| ratio figures / no plots | {f['ratio']:.2f}x | <= 1.5x: {ok(f['ratio'] <= 1.5)} |",
        f"| animate, follow view, n = {a['n']}, 1280x720, frames/s (render) | {fr:.0f} | "
        f">= 60: {ok(fr >= 60)} |",
        f"| same, as (H, W, 3) copies (`render()`) | {a['follow_render_rgb']['fps']:.0f} | - |",
        f"| whole view (matplotlib, blitted), 1280x720, frames/s | "
        f"{a['whole_render']['fps']:.1f} | - |",
        f"| follow / whole renderer | {a['speedup_vs_whole']:.1f}x | - |",
        f"| `animate_run` to MP4, end to end (render + H.264), frames/s | "
        f"{a['animate_mp4_end_to_end']['fps']:.0f} | - |",
        f"| default video length, runs of "
        f"{', '.join(k + ' s' for k in out['video_length_s'])} | "
        f"{', '.join(f'{v:g} s' for v in out['video_length_s'].values())} | "
        f"<= 60 s: {ok(longest <= 60)} |",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(main(quick="--quick" in sys.argv)))
