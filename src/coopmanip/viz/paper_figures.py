"""Figs. 3-5 of a reproduction directory (``coopmanip reproduce``), from the first trial
of each case, drawn again only when one of those trials changed (``figures.json``)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["FIGURES_FILE", "draw_paper_figures"]

#: what the figures of a report directory were drawn from (see :func:`draw_paper_figures`)
FIGURES_FILE = "figures.json"


def _figure_files(present: set[str]) -> list[str]:
    names = []
    if "n10-sinusoid" in present:
        names.append("fig3_n10")
    names += [name for name, cases in _PAPER_FIGURES if all(c in present for c in cases)]
    return [f"{n}.{ext}" for n in names for ext in ("png", "pdf")]


_PAPER_FIGURES = (("fig4_n10", ("n10-sinusoid", "n10-constant")),
                  ("fig5_n4", ("n4-sinusoid", "n4-constant")))  # fmt: skip


def draw_paper_figures(out: Path, first: dict[str, dict[str, Any]]) -> None:
    """Figs. 3-5 from each case's first trial (``first``: case -> its table row), unless
    ``figures.json`` says they were drawn from the same trials (id, directory, size and
    modification time of its ``trajectory.npz``) by the same sources (``source_hash``) and
    every file is there: a re-run that re-ran no first trial (a resumed campaign) does not
    draw them again. ``figures.json`` is written after the figures."""
    from coopmanip.provenance import source_hash
    from coopmanip.viz.plots import plot_paper_figure, plot_whole_run

    def trial(r: dict[str, Any]) -> list[Any]:
        try:
            st = (out / r["run_dir"] / "trajectory.npz").stat()
            return [r["trial_id"], r["run_dir"], st.st_size, st.st_mtime_ns]
        except OSError:
            return [r["trial_id"], r["run_dir"], None, None]

    drawn_from = {
        "source_hash": source_hash(),
        "trials": {c: trial(r) for c, r in sorted(first.items())},
    }
    files = _figure_files(set(first))
    stamp = out / FIGURES_FILE
    try:
        if json.loads(stamp.read_text()) == {**drawn_from, "files": files} and all(
            (out / f).is_file() for f in files
        ):
            return
    except (OSError, ValueError):
        pass
    stamp.unlink(missing_ok=True)  # figures about to change: no stale claim meanwhile
    from coopmanip.results import load_run

    runs0 = {case: load_run(out / r["run_dir"]) for case, r in first.items()}
    if "n10-sinusoid" in runs0:
        plot_whole_run(runs0["n10-sinusoid"], out / "fig3_n10")
    for name, (sin, const) in _PAPER_FIGURES:
        n = 10 if name.endswith("n10") else 4
        if sin in runs0 and const in runs0:
            plot_paper_figure(
                [(runs0[sin], f"n = {n}, sinusoidal reference"),
                 (runs0[const], f"n = {n}, constant reference")], out / name,
            )  # fmt: skip
    tmp = stamp.with_name(f".{stamp.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps({**drawn_from, "files": files}, indent=2) + "\n")
    os.replace(tmp, stamp)
