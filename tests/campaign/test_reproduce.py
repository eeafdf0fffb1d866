"""The paper's campaign end to end, and robots that learn the load rather than read it."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from builders import preset_spec
from coopmanip.cli import main
from coopmanip.reproduce import trial_metrics, trial_scenario
from coopmanip.results import RunResult
from coopmanip.scenario.loader import scenario_hash
from coopmanip.sim.engine import simulate


@pytest.mark.slow(200)
def test_reproduce_quick_measures_every_claim(tmp_path, capsys):
    out = tmp_path / "rep"
    # the animations (campaign `[runs] animations = "first"`) are tested on a small campaign
    # in test_campaign.py; here the flag that turns them off
    args = ["reproduce", "--out", str(out), "--seeds", "2", "--quick", "-q", "--no-animations"]
    assert main(args) == 0
    report = (out / "REPORT.md").read_text()
    assert "no animation: `coopmanip animate DIR`" in report and "and an animation" not in report
    rows = [ln for ln in report.splitlines() if ln.startswith("| ") and "---" not in ln]
    claims = rows[1 : rows.index(next(r for r in rows if r.startswith("| case")))]
    assert len(claims) >= 10
    for row in claims:
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert cells[2] != "n/a" and cells[3] != "n/a", row  # median and worst measured
        if cells[0] == "moment of inertia estimate":
            # the quoted 5 ppm is far below the Cramér–Rao bound of the schedule
            assert cells[5].startswith("unattainable: bound "), row
            assert "Cramér–Rao bound" in cells[6], row
        else:
            assert cells[5] in ("pass", "**miss**"), row
    for case in ("n10-sinusoid", "n10-constant", "n4-sinusoid", "n4-constant"):
        for j in (0, 1):
            d = out / case / f"trial-{j}"
            with np.load(d / "trajectory.npz") as z:
                assert np.isfinite(z["t_control"]) and z["t_control"] > 0
        assert not any((out / case).glob("trial-*/animation.*"))  # --no-animations
    for fig in ("fig3_n10.png", "fig4_n10.png", "fig5_n4.png"):
        assert (out / fig).stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == 2 and len(summary["claims"]) == len(claims)
    figs = {f.name: f.stat().st_mtime_ns for f in out.glob("fig*_n*.*")}
    figs["bounds.json"] = (out / "bounds.json").stat().st_mtime_ns  # kept like the figures
    assert len(figs) == 7 and json.loads((out / "figures.json").read_text())["files"]
    stamps = {d: (d / "trajectory.npz").stat().st_mtime_ns for d in out.glob("*/trial-*")}
    assert len(stamps) == 8
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 8 and set(table["status"]) == {"ok"}
    # the trial identity is the hash of its resolved scenario and seed, kept in the trial
    t1 = out / "n4-constant" / "trial-1"
    ident = json.loads((t1 / "trial.json").read_text())
    resolved = trial_scenario("paper-n4-const", 1, quick=True)
    assert ident["trial_id"] == scenario_hash(resolved, resolved.seed)
    # a rerun reuses finished trials (interrupted work loses nothing); a trial that does
    # not load, or whose directory holds another run, is run again; the others are not,
    # and the report uses only the campaign's trials
    t0 = out / "n4-sinusoid" / "trial-1"
    data = (t1 / "trajectory.npz").read_bytes()
    (t1 / "trajectory.npz").write_bytes(data[: len(data) // 2])  # truncated
    (t0 / "scenario.toml").write_text(
        (t0 / "scenario.toml").read_text().replace("seed = ", "seed = 9", 1)
    )  # someone's own run, not this trial
    assert main([*args, "--jobs", "1"]) == 0
    after = {d: (d / "trajectory.npz").stat().st_mtime_ns for d in stamps}
    assert {d for d in stamps if after[d] != stamps[d]} == {t0, t1}
    # the paper's figures show the first trials, which did not change: not drawn again;
    # the bounds are of the same scenario: read, not integrated again
    assert {f: (out / f).stat().st_mtime_ns for f in figs} == figs
    rerun = pd.read_parquet(out / "results.parquet")
    assert len(rerun) == 8 and rerun["trial_id"].is_unique
    assert set(rerun["trial_id"]) == set(table["trial_id"])
    assert (out / "REPORT.md").read_text().count("\n") == report.count("\n")


def test_robots_learn_the_load_rather_than_read_it():
    """Change the true m, J and CoM in the physics only: the robots' configuration is
    byte-identical, their estimates follow the new truth, and control still works."""
    loads = {
        "preset": [],
        "heavier": ["load.mass=80.0", "load.inertia=120.0", "load.com=[-0.3, 0.2]"],
    }
    cfgs = {}
    for name, over in loads.items():
        spec = preset_spec("paper-n4", over)
        cfgs[name] = spec.cfg.tobytes() + spec.state0.tobytes()
        a, ok = simulate(spec)
        assert ok
        run = RunResult.from_arrays(a)
        m = trial_metrics(run)
        mass, J = float(a["mass"]), float(a["inertia"])
        assert m["m_err"] / mass < 0.01, (name, m["m_err"])
        assert m["J_err"] / J < 0.01, (name, m["J_err"])
        assert m["zC_err"] < 0.05, (name, m["zC_err"])
        assert m["zi_err_median"] < 0.08, (name, m["zi_err_median"])
        assert m["convergence_time"] < 3.0, (name, m["convergence_time"])
        assert m["ss_max_error"] < 0.1 and m["ss_rms_error"] < 0.03, (name, m)
    assert cfgs["preset"] == cfgs["heavier"]


def test_report_figures_are_drawn_again_only_when_what_they_show_changed(tmp_path, monkeypatch):
    import coopmanip.provenance as provenance
    import coopmanip.results as results
    import coopmanip.viz.plots as plots
    from coopmanip.viz.paper_figures import draw_paper_figures

    drawn: list[str] = []

    def plot(name_arg):
        def draw(*args):
            stem = args[name_arg]
            drawn.append(stem.name)
            for ext in ("png", "pdf"):
                stem.with_suffix(f".{ext}").write_bytes(b"figure")

        return draw

    monkeypatch.setattr(plots, "plot_whole_run", plot(1))
    monkeypatch.setattr(plots, "plot_paper_figure", plot(1))
    monkeypatch.setattr(results, "load_run", lambda d: d)
    first = {}
    for case in ("n10-sinusoid", "n10-constant", "n4-sinusoid", "n4-constant"):
        (tmp_path / case / "trial-0").mkdir(parents=True)
        (tmp_path / case / "trial-0" / "trajectory.npz").write_bytes(b"run")
        first[case] = {"trial_id": f"id-{case}", "run_dir": f"{case}/trial-0"}

    def report() -> list[str]:
        drawn.clear()
        draw_paper_figures(tmp_path, first)
        return sorted(drawn)

    everything = ["fig3_n10", "fig4_n10", "fig5_n4"]
    assert report() == everything
    assert report() == []  # the same trials, sources and files: nothing drawn
    traj = tmp_path / "n4-constant" / "trial-0" / "trajectory.npz"
    traj.write_bytes(b"run again")  # a first trial re-run
    assert report() == everything
    (tmp_path / "fig4_n10.pdf").unlink()
    assert report() == everything
    monkeypatch.setattr(provenance, "source_hash", lambda: "other sources")
    assert report() == everything
    assert report() == []
    del first["n4-constant"]  # a case without its first trial: no Fig. 5
    assert report() == ["fig3_n10", "fig4_n10"]
    assert not (tmp_path / "figures.json").with_name(".figures.json.tmp").exists()
