"""Figures: files are written, the top view frames the rotated load, pyplot stays unused."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from builders import COM_OFFSET, ERROR_DIRECTION, rot, synthetic_run
from coopmanip.results import RunResult
from coopmanip.viz import figures, plots, server, style, topview

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def make_run(
    K: int = 401, n: int = 4, *, estimates: bool = False, t_control: float | None = 2.0
) -> RunResult:
    tc = 0.0 if t_control is None else t_control
    rng = np.random.default_rng(1)

    def forces(t):
        return 2.0 * np.exp(-(t - tc).clip(0))[:, None, None] + 0.3 * rng.normal(size=(K, n, 2))

    angles = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.3
    run = synthetic_run(
        n,
        K=K,
        theta0=0.5,
        contacts_body=np.column_stack([1.9 * np.cos(angles), 1.0 * np.sin(angles)]) - COM_OFFSET,
        forces=forces,
        ref_error=0.3 * ERROR_DIRECTION,
        ref_rate=3.0,
        t_control=t_control,
        phase=100 if estimates else None,
        estimates=estimates,
        seed=1,
    )
    if estimates:
        run.phase[150:170, 2] = 0  # one robot lags behind
    return run


def _check_files(paths, stem):
    assert [p.name for p in paths] == [f"{stem.name}.png", f"{stem.name}.pdf"]
    png, pdf = paths
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 5000
    assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 2000


@pytest.mark.slow(12)
def test_plot_twist(tmp_path):
    run = make_run(n=10)  # n + 2 > 10 legend entries: compact legend
    run.metrics = {"threshold": 1e-3}
    stem = tmp_path / "figs" / "twist"
    _check_files(plots.plot_twist(run, stem), stem)
    _check_files(plots.plot_twist(run, tmp_path / "w.png", t_from=1.0, t_to=3.0), tmp_path / "w")
    with pytest.raises(ValueError, match="empty time window"):
        plots.plot_twist(run, tmp_path / "bad", t_from=3.0, t_to=1.0)


def test_twist_figure_layout():
    run = make_run(n=4)
    fig = plots.twist_figure(run)
    axes = fig.axes
    assert len(axes) == 4
    assert axes[3].get_yscale() == "log"
    assert axes[3].get_ylim()[0] >= 1e-9  # floor 1e-8 (plus margins)
    assert axes[0].get_xlim() == pytest.approx((2.0 - 0.03 * 2.0, 4.0))  # control phase
    for ax in axes:  # control start marked in every panel
        assert any(list(line.get_xdata()) == [2.0, 2.0] for line in ax.get_lines())
    labels = [t.get_text() for t in axes[2].get_legend().get_texts()]
    assert len(labels) <= 10 and labels[0] == "robot 1"
    assert "[m/s]" in axes[0].get_ylabel() and "[N]" in axes[2].get_ylabel()
    # 2 x n force lines + the control line
    assert len(axes[2].get_lines()) == 2 * run.n + 1


def test_whole_run_and_estimates_figures():
    run = make_run(estimates=True)
    fig = plots.whole_run_figure(run)
    assert len(fig.axes) == 2
    shaded = [c for c in fig.axes[0].collections if type(c).__name__ == "PolyCollection"]
    assert len(shaded) == 4  # phases 0..3
    fig = plots.estimates_figure(run)
    assert len(fig.axes) == 7  # m, J, z_C x, z_C y, z_i error, v_C error, omega error
    assert [ax.get_yscale() for ax in fig.axes] == ["linear"] * 4 + ["log"] * 3
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["robot 1", "robot 2", "robot 3", "robot 4", "truth"]


def test_plot_estimates_requires_estimates(tmp_path):
    with pytest.raises(ValueError, match="no estimator outputs"):
        plots.plot_estimates(make_run(), tmp_path / "est")
    assert not list(tmp_path.iterdir())


def test_topview_frames_rotated_load(tmp_path):
    run = make_run()
    k = 200
    run.theta = run.theta - run.theta[k] + np.pi / 2  # at k: 90 degrees, long side along y
    run.contacts = run.p_C[:, None] + np.einsum("kab,nb->kna", rot(run.theta), run.contacts_body)
    _check_files(topview.plot_topview(run, tmp_path / "top", k=k), tmp_path / "top")
    fig = topview.topview_figure(run, k=k)
    fig.savefig(io.BytesIO(), format="png")  # draw: final limits
    ax = fig.axes[0]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    world = np.vstack([run.contacts[k], run.outline_world(k)])
    assert np.all((world[:, 0] > x0) & (world[:, 0] < x1))
    assert np.all((world[:, 1] > y0) & (world[:, 1] < y1))
    assert y1 - y0 > 4.0 > x1 - x0  # really rotated: the 4 m side is vertical
    assert ax.get_aspect() == 1.0
    texts = {t.get_text() for t in ax.texts}
    assert {"1", "2", "3", "4"} <= texts  # robot index labels


def test_topview_from_geometry_mapping(tmp_path):
    run = make_run()
    geometry = {
        "outline_body": run.outline_body,
        "contacts_body": run.contacts_body,
        "edges": run.edges,
        "p_C": [5.0, -3.0],
        "theta": 1.0,
    }
    fig = topview.topview_figure(geometry)
    fig.savefig(io.BytesIO(), format="png")
    ax = fig.axes[0]
    contacts = np.array([5.0, -3.0]) + run.contacts_body @ rot(1.0).T
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert np.all((contacts[:, 0] > x0) & (contacts[:, 0] < x1))
    assert np.all((contacts[:, 1] > y0) & (contacts[:, 1] < y1))
    _check_files(topview.plot_topview(geometry, tmp_path / "geo"), tmp_path / "geo")
    with pytest.raises(ValueError, match="outline_body"):
        topview.topview_figure({"edges": run.edges})
    with pytest.raises(IndexError):
        topview.topview_figure(run, k=run.K)


@pytest.mark.slow(15)
def test_plot_run_writes_every_figure(tmp_path):
    out = tmp_path / "full"
    paths = figures.plot_run(make_run(estimates=True), out)
    names = [p.name for p in paths]
    # the paper-layout figures in PNG and PDF, the diagnostics in PNG
    for stem in ("twist", "topview", "whole_run"):
        assert f"{stem}.png" in names and f"{stem}.pdf" in names
        _check_files([out / f"{stem}.png", out / f"{stem}.pdf"], out / stem)
    assert "estimates.png" in names and (out / "estimates.png").stat().st_size > 0


def test_plot_run_from_directory(tmp_path):
    from coopmanip.results import save_run

    save_run(tmp_path, make_run(t_control=None))  # no control start, no phases
    paths = figures.plot_run(tmp_path, tmp_path / "figs")
    assert sorted(p.name for p in paths) == sorted(
        f"{s}.{ext}" for s in ("twist", "topview") for ext in ("png", "pdf")
    )


def test_decimation_keeps_extremes():
    t = np.linspace(0.0, 1.0, 100_001)
    y = np.sin(40 * t)
    y[54_321] = 7.0
    y[12_345] = -5.0
    td, yd = style.decimate(t, y, max_points=1000)
    assert len(td) <= 1002 and np.all(np.diff(td) > 0)
    assert yd.max() == 7.0 and yd.min() == -5.0
    assert td[0] == 0.0 and td[-1] == 1.0


@pytest.mark.slow(12)
def test_import_does_not_load_pyplot():
    code = (
        "import sys, coopmanip.viz.figures, coopmanip.viz.animate, coopmanip.viz.topview as p\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported at import time'\n"
        "p.topview_figure({'outline_body': [[0, 0], [1, 0], [0, 1]],"
        " 'contacts_body': [[0, 0], [1, 0]]})\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_an_interrupt_while_a_figure_is_drawn_comes_once_it_is_written(tmp_path, monkeypatch):
    """With one job the figures are drawn in this process; a Ctrl-C that arrives while
    matplotlib draws one (where it could surface as one of matplotlib's errors) is raised
    as KeyboardInterrupt once that figure is written, and no later figure is drawn."""
    import signal

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    run = make_run(estimates=True)
    jobs = figures.figure_jobs(run, tmp_path, quick=True)
    first, second = Path(jobs[0][1][1]).name, Path(jobs[1][1][1]).name
    draw = FigureCanvasAgg.draw

    def interrupted(self, *args, **kw):
        signal.raise_signal(signal.SIGINT)
        return draw(self, *args, **kw)

    monkeypatch.setattr(FigureCanvasAgg, "draw", interrupted)
    with pytest.raises(KeyboardInterrupt):
        figures.plot_run(run, tmp_path, jobs=1, quick=True)
    assert (tmp_path / f"{first}.png").is_file()
    assert not (tmp_path / f"{second}.png").exists()
    assert list(tmp_path.glob(".*.tmp")) == []


def test_a_label_is_parsed_once_per_process_not_once_per_figure(tmp_path):
    """The renderers of every figure drawn in the paper style share one mathtext parser
    (``style.agg_canvas``):
    after the labels a figure server warms up (``server._warm_drawing``), the first-look
    figures parse no label again (each Agg renderer has a parser and a cache of its own
    otherwise: 17 parses of paper-n10's twist figure), and the pixels are those of a
    figure drawn on matplotlib's own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.mathtext import MathTextParser

    cache = MathTextParser._parse_cached
    run = make_run(n=4)
    run.metrics = {"threshold": 1e-3}
    cache.cache_clear()
    server._warm_drawing()
    warmed = cache.cache_info().misses
    plots.plot_twist(run, tmp_path / "twist", ("png",))
    plots.plot_whole_run(run, tmp_path / "whole_run", ("png",))
    assert cache.cache_info().misses == warmed
    own = plots.twist_figure(run)
    FigureCanvasAgg(own)
    with style.paper_style():
        style.save_figure(own, tmp_path / "own", ("png",))
    assert (tmp_path / "own.png").read_bytes() == (tmp_path / "twist.png").read_bytes()


def test_a_figure_saved_outside_the_paper_style_is_the_figure_plot_twist_writes(tmp_path):
    """``twist_figure(run).savefig(path)`` under the caller's (default) rcParams draws in
    the paper style, as ``plot_twist`` does: matplotlib picks fonts and makes tick labels
    when it draws, and embeds a PDF's fonts when it writes the file."""
    from PIL import Image

    run = make_run(n=4)
    want = plots.plot_twist(run, tmp_path / "twist", ("png",))[0]
    plots.twist_figure(run).savefig(tmp_path / "own.png", dpi=style.DPI)
    # (pixels: plot_twist writes its PNGs at another zlib level)
    own = np.asarray(Image.open(tmp_path / "own.png"))
    assert np.array_equal(own, np.asarray(Image.open(want)))
    # a PDF embeds its fonts as the style says (TrueType), not as matplotlib's default Type 3
    plots.twist_figure(run).savefig(tmp_path / "own.pdf")
    pdf = (tmp_path / "own.pdf").read_bytes()
    assert pdf.count(b"/FontFile2") >= 2 and b"/Type3" not in pdf


def test_the_paper_figure_is_written_in_the_paper_style(tmp_path):
    """``plot_paper_figure`` (Figs. 4-5 of ``reproduce``) is saved with no style block of its
    own: its figure keeps the style (TrueType fonts in the PDF, as the style sets)."""
    run = make_run(n=4)
    paths = plots.plot_paper_figure([(run, "a"), (run, "b")], tmp_path / "fig")
    pdf = next(p for p in paths if p.suffix == ".pdf").read_bytes()
    assert pdf.count(b"/FontFile2") >= 2 and b"/Type3" not in pdf


def test_figures_do_not_depend_on_the_callers_rcparams(tmp_path):
    """A ``matplotlibrc`` or the caller's code may set any rcParams: the figures are drawn
    from matplotlib's defaults and the paper style (same pixels), and the caller's
    rcParams are as they were afterwards."""
    import matplotlib
    from PIL import Image

    run = make_run(n=4)
    want = np.asarray(Image.open(plots.plot_twist(run, tmp_path / "default", ("png",))[0]))
    mine = {
        "axes.facecolor": "black", "lines.linewidth": 4.0, "font.size": 20.0,
        "xtick.major.size": 9.0, "savefig.transparent": True, "axes.grid": False,
        "axes.formatter.use_mathtext": True, "ytick.labelsize": 14.0,
    }  # fmt: skip
    with matplotlib.rc_context(mine):
        before = dict(dict.items(matplotlib.rcParams))
        got = plots.plot_twist(run, tmp_path / "mine", ("png",))[0]
        assert dict(dict.items(matplotlib.rcParams)) == before
    assert np.array_equal(np.asarray(Image.open(got)), want)


def test_the_paper_style_leaves_a_setting_made_inside_it_that_figures_do_not_draw_with():
    """Like ``rc_context``, the style does not undo the backend (or ``interactive``) chosen
    inside it: pyplot resolves its backend on first use and writes it there."""
    import matplotlib

    rc = matplotlib.rcParams
    was, face = dict.__getitem__(rc, "interactive"), dict.__getitem__(rc, "axes.facecolor")
    try:
        with style.paper_style():
            dict.__setitem__(rc, "interactive", not was)
            dict.__setitem__(rc, "axes.facecolor", "black")
        assert dict.__getitem__(rc, "interactive") is (not was)
        assert dict.__getitem__(rc, "axes.facecolor") == face  # (restored)
    finally:
        dict.__setitem__(rc, "interactive", was)


def test_labels_parsed_under_other_font_settings_leave_later_figures_unchanged(tmp_path):
    """matplotlib's parse cache is keyed by a label's text and font properties, and a
    generic "serif" in those properties is resolved when the label is drawn. A figure on
    the shared canvas, built in the paper style but drawn under the default rcParams,
    parses the log tick labels of the paper's figures in another font; the figures drawn
    after it keep the pixels they have alone."""
    from matplotlib.figure import Figure
    from matplotlib.mathtext import MathTextParser

    def log_axis_figure() -> Figure:
        with style.paper_style():
            fig = Figure(figsize=(3.0, 3.0))
            style.agg_canvas(fig)
            ax = fig.add_subplot()
            ax.semilogy([0.0, 1.0], [1e-12, 1e3])
            ax.set_yticks([10.0**k for k in range(-12, 4)])
        return fig

    run = make_run(n=4)
    MathTextParser._parse_cached.cache_clear()
    alone = plots.plot_twist(run, tmp_path / "alone", ("png",))[0].read_bytes()
    with style.paper_style():
        log_axis_figure().savefig(tmp_path / "inside.png", dpi=style.DPI)
    MathTextParser._parse_cached.cache_clear()
    log_axis_figure().savefig(tmp_path / "outside.png", dpi=style.DPI)
    # (its labels are in other fonts)
    assert (tmp_path / "outside.png").read_bytes() != (tmp_path / "inside.png").read_bytes()
    after = plots.plot_twist(run, tmp_path / "after", ("png",))[0].read_bytes()
    assert after == alone


def _font_fds() -> list[int]:
    import os

    fds = []
    for name in os.listdir("/proc/self/fd"):
        try:
            path = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            continue
        if path.lower().endswith(".ttf"):
            fds.append(int(name))
    return fds


def _move_font_offsets(run, out, formats):
    import os

    for fd in _font_fds():
        os.lseek(fd, 4242, os.SEEK_SET)
    return []


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd")
def test_a_figure_worker_reads_its_fonts_through_descriptors_of_its_own(tmp_path):
    """A forked figure worker replaces the font descriptors it inherited before it draws:
    they would share their file offset with this process (and the other workers), and two
    processes drawing at once read each other's glyph data (``FT_Load_Glyph ... invalid
    outline``: 2 runs of ``coopmanip run paper-n10`` in 3 failed so once the worker found
    its labels parsed). Here each worker moves the offsets of its font descriptors; this
    process's stay where they were."""
    import os

    from matplotlib import font_manager

    font = font_manager.get_font(font_manager.findfont("DejaVu Sans"))
    font.set_text("offset")  # (reads glyphs from the file)
    fds = _font_fds()
    assert fds, "no font file open"
    before = {fd: os.lseek(fd, 0, os.SEEK_CUR) for fd in fds}
    assert 4242 not in before.values()
    work = [(_move_font_offsets, (None, tmp_path / s, ("png",))) for s in ("a", "b")]
    assert figures.start_figures(work, tmp_path, 2).finish() == []
    assert {fd: os.lseek(fd, 0, os.SEEK_CUR) for fd in fds} == before


def test_a_twist_figure_on_prepared_axes_is_the_one_drawn_afresh(tmp_path):
    """``prepare_twist`` (what a figure server does while it waits for the run) builds and
    draws the next twist figure's axes ahead; the figure drawn on them has the bytes of
    one drawn from nothing, and an |e| panel with nothing finite to show stays linear."""
    run = make_run(n=10)
    run.metrics = {"threshold": 1e-3}
    want = plots.plot_twist(run, tmp_path / "fresh", ("png",))[0].read_bytes()
    plots.prepare_twist()
    assert len(plots._PREPARED_TWIST) == 1
    got = plots.plot_twist(run, tmp_path / "prepared", ("png",))[0].read_bytes()
    assert plots._PREPARED_TWIST == []  # taken by that figure, not by a later one
    assert got == want

    run.v_C = np.full_like(run.v_C, np.nan)  # no finite error: no log axis
    assert plots.twist_figure(run).axes[3].get_yscale() == "linear"
    plots.prepare_twist()
    assert plots.twist_figure(run).axes[3].get_yscale() == "linear"
