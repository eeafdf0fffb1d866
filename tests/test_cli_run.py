"""End to end through the CLI: the paper presets converge and the run directory reads back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from builders import child_pids, simulate_preset
from coopmanip import load_run
from coopmanip.cli import main


@pytest.mark.parametrize("preset", ["paper-n10", "paper-n10-const"])
def test_paper_n10_partial_converges_and_reads_back(preset, tmp_path, capsys):
    out = tmp_path / preset
    code = main(["run", preset, "--out", str(out), "--set", "controller.type=partial"])
    assert code == 0, capsys.readouterr().err
    run = load_run(out)
    assert run.n == 10 and run.K > 100
    # ||e|| < 1e-3 within 2 s, and stays there
    late = run.t >= 2.0
    assert np.all(run.e_norm[late] < 1e-3)
    m = json.loads((out / "metrics.json").read_text())
    assert m["converged"] and m["convergence_time"] < 2.0
    for f in ("trajectory.npz", "scenario.toml", "twist.png", "topview.png"):
        assert (out / f).is_file(), f
    assert not (out / "twist.pdf").exists()  # run draws the first-look PNGs; plot DIR the rest
    # schema arrays are there with the documented shapes
    assert run.contacts.shape == (run.K, 10, 2) and run.forces.shape == (run.K, 10, 2)
    assert run.torques.shape == (run.K, 10) and np.all(run.torques == 0.0)
    assert float(run.mass) == 50.0 and float(run.inertia) == 86.91
    # contacts stay on the rigid body
    d = np.linalg.norm(run.contacts - run.p_C[:, None, :], axis=-1)
    np.testing.assert_allclose(d, d[:1].repeat(run.K, 0), atol=1e-12)


@pytest.mark.slow(10)
def test_plot_command_redraws(tmp_path, capsys):
    out = tmp_path / "r"
    assert (
        main(
            [
                "run",
                "paper-n4",
                "--out",
                str(out),
                "-q",
                "--no-plots",
                "--set",
                "duration=2",
                "--set",
                'controller.type="partial"',
            ]
        )
        == 0
    )
    assert not (out / "twist.png").exists()
    assert main(["plot", str(out)]) == 0
    assert (out / "twist.png").is_file()


def test_plot_of_missing_dir_is_a_clear_error(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coopmanip: error:") and "\n" not in err


def test_runs_are_deterministic_for_a_seed(tmp_path):
    over = [
        "duration=1",
        'controller.type="partial"',
        'controller.twist_source="sensors"',
        "network.loss=0.2",
    ]
    a, _ = simulate_preset("paper-n4", over)
    b, _ = simulate_preset("paper-n4", over)
    c, _ = simulate_preset("paper-n4", [*over, "seed=7"])
    np.testing.assert_array_equal(a["v_C"], b["v_C"])
    np.testing.assert_array_equal(a["v_meas"], b["v_meas"])
    assert not np.array_equal(a["v_meas"], c["v_meas"])


def test_twist_from_noisy_sensors_still_tracks(tmp_path):
    a, _ = simulate_preset(
        "paper-n10",
        [
            'controller.type="partial"',
            'controller.twist_source="sensors"',
            "duration=10",
            "controller.kv=2",
            "controller.kw=2",
        ],
    )
    e = np.hypot(*(a["v_C_ref"] - a["v_C"]).T)
    late = a["t"] > 5
    # noise-driven, bounded, well below the reference amplitude
    assert e[late].max() < 0.1
    assert e[late].mean() > 1e-4  # and visibly noisy, unlike the exact twist


def test_sensor_noise_statistics_and_period():
    over = [
        "duration=2",
        "log.every=1",
        'controller.type="none"',
        "sensors.sigma=0.3",
        "load.initial.velocity=[0.1, -0.2]",
        "load.initial.omega=0.0",
    ]
    a, _ = simulate_preset("paper-n4", over)
    noise = a["v_meas"] - np.array([0.1, -0.2])
    assert abs(noise.std() - 0.3) < 0.01 and abs(noise.mean()) < 0.01
    a2, _ = simulate_preset("paper-n4", [*over, "sensors.period_steps=10"])
    vm = a2["v_meas"][:, 0, 0]
    assert np.all(vm[1:10] == vm[0]) and vm[10] != vm[0]


def _short_run():
    from coopmanip.runner import finish_run
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.engine import simulate

    scen = load_scenario("paper-n4", [])
    arrays, completed = simulate(build_spec(scen))
    return finish_run(scen, arrays, completed)


def test_the_figure_server_draws_the_figures_of_the_whole_run(tmp_path):
    """The figure process (forked before a run, sent the run without the estimator's logs)
    writes the first-look figures byte for byte as drawn here from the whole run."""
    from coopmanip.viz import figures
    from coopmanip.viz.server import FigureServer

    if not FigureServer.wanted():
        pytest.skip("no fork or a single CPU: runs draw their figures after the run")
    run = _short_run()
    assert run.m_hat is not None  # (estimator logs that the server is not sent)
    server = FigureServer()
    got = server.draw(run, tmp_path / "server").finish()
    want = figures.start_plot_run(run, tmp_path / "here", quick=True, jobs=1).finish()
    assert (
        [p.name for p in got]
        == [p.name for p in want]
        == [f"{name}.png" for name in ("twist", "topview", "whole_run")]
    )
    for a, b in zip(got, want, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert not server.proc.is_alive()


def test_a_figure_server_stopped_early_or_late_leaves_no_process_nor_temporary_file(tmp_path):
    """``close`` (no figures to draw) ends the server at once; a cancel while it draws, or a
    SIGTERM to it, stops its workers and leaves no temporary file in the run directory."""
    import multiprocessing as mp
    import os
    import signal
    import time

    from coopmanip.viz.server import FigureServer

    if not FigureServer.wanted():
        pytest.skip("no fork or a single CPU")
    server = FigureServer()
    server.close()
    assert not server.proc.is_alive() and server.proc not in mp.active_children()
    run = _short_run()

    for stop in ("cancel", "sigterm"):
        out = tmp_path / stop
        server = FigureServer()
        pending = server.draw(run, out)
        # drawing: the server has forked its worker (Linux), or 0.3 s have passed; on a fast
        # machine the server finishes paper-n4's figures in well under a second, so a fixed
        # wait could find it done
        end = time.monotonic() + (5.0 if os.path.isdir(f"/proc/{os.getpid()}") else 0.3)
        while time.monotonic() < end and not child_pids(server.proc.pid):
            time.sleep(0.002)
        if stop == "cancel":
            pending.cancel()
        else:
            os.kill(server.proc.pid, signal.SIGTERM)
            with pytest.raises(RuntimeError, match="died"):
                pending.finish()
        server.proc.join(10.0)
        assert not server.proc.is_alive()
        time.sleep(0.2)  # (a worker killed with the server is gone by now)
        assert list(out.glob(".*.tmp")) == []


def _figures_in_a_daemon(run, out) -> None:
    import os

    from coopmanip.viz import figures
    from coopmanip.viz.server import FigureServer

    ok = not FigureServer.wanted() and len(figures.plot_run(run, out, quick=True)) == 3
    os._exit(0 if ok else 3)


def test_a_daemonic_process_draws_its_figures_itself(tmp_path):
    """A daemonic process (a Dask worker is one) may not have children: it neither starts a
    figure server nor forks workers, and draws the figures itself."""
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork")
    run = _short_run()
    proc = mp.get_context("fork").Process(
        target=_figures_in_a_daemon, args=(run, tmp_path), daemon=True
    )
    proc.start()
    proc.join(120)
    assert proc.exitcode == 0
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [
        "topview.png",
        "twist.png",
        "whole_run.png",
    ]


def test_matplotlib_is_preloaded_by_one_thread_at_a_time():
    """``figures.preload`` is serialized: a caller waits while another one imports (here
    the lock is held by the test; matplotlib may be imported already, so an unserialized
    call would return at once)."""
    import threading
    import time

    from coopmanip.viz import figures

    figures.preload()
    th = threading.Thread(target=figures.preload)
    with figures._PRELOAD_LOCK:
        th.start()
        time.sleep(0.2)
        assert th.is_alive()  # waiting for the lock
    th.join(30)
    assert not th.is_alive()


def test_a_run_stopped_before_its_first_sample_leaves_no_figure_process(tmp_path, monkeypatch):
    """Interrupted before the first sample (nothing to save, no figures), ``run_scenario``
    stops the figure process it forked before simulating; so does a run that fails."""
    import multiprocessing as mp

    from coopmanip import runner
    from coopmanip.scenario.loader import load_scenario

    def stopped(scenario, progress):
        return {"t": np.zeros(0)}, False

    def failed(scenario, progress):
        raise RuntimeError("the physics broke")

    scen = load_scenario("paper-n4", ["duration=10"])
    for how, error in ((stopped, KeyboardInterrupt), (failed, RuntimeError)):
        monkeypatch.setattr(runner, "_simulate", how)
        with pytest.raises(error):
            runner.run_scenario(scen, tmp_path / how.__name__, plots=True)
        assert mp.active_children() == []


def test_the_command_forks_its_figure_process_first_and_stops_it_on_any_error(
    tmp_path, monkeypatch, capsys
):
    """``coopmanip run`` forks the figure process before its own imports (the server's
    module needs only the standard library: numpy, numba and matplotlib are the process's
    own to import), and a command that fails after the fork (a bad scenario, a taken
    output directory, a failed pre-flight check) leaves no child behind."""
    import multiprocessing as mp
    import subprocess
    import sys

    from coopmanip.viz import server

    code = (
        "import sys, coopmanip.viz.server\n"
        "print(sorted(m for m in ('numpy', 'numba', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

    forked: list[object] = []
    real = server.FigureServer.__init__

    def counted(self):
        real(self)
        forked.append(self)

    monkeypatch.setattr(server.FigureServer, "__init__", counted)
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "x").write_text("")
    for argv in (
        ["run", "no-such-scenario", "--out", str(tmp_path / "a")],
        ["run", "paper-n4", "--out", str(tmp_path / "taken")],
        ["run", "paper-n4", "--set", "duration=1e7", "--out", str(tmp_path / "b")],  # memory
    ):
        assert main(argv) != 0
        assert mp.active_children() == []
    assert len(forked) == 3 or not server.FigureServer.wanted()
    capsys.readouterr()

    # run_scenario itself closes a server it was given when the pre-flight check fails
    from coopmanip.errors import CoopmanipError
    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario

    given = server.FigureServer.if_wanted()
    try:
        with pytest.raises(CoopmanipError, match="memory"):
            run_scenario(load_scenario("paper-n4", ["duration=1e7"]), tmp_path / "c", figures=given)
        assert mp.active_children() == []
    finally:
        if given is not None:
            given.close()  # (a no-op if run_scenario closed it; else this test ends)


def test_the_command_freezes_the_collector_only_as_a_program_of_its_own(monkeypatch, capsys):
    """``coopmanip`` (the console script) skips the shutdown's collection over the objects
    numba and matplotlib leave; ``main`` itself (called by tests and scripts) does not."""
    import gc
    from importlib.metadata import entry_points

    from coopmanip import cli

    frozen: list[bool] = []
    monkeypatch.setattr(gc, "freeze", lambda: frozen.append(True))
    assert cli.main(["presets"]) == 0 and frozen == []
    assert cli.console(["presets"]) == 0 and frozen == [True]
    assert cli.console(["show", "no-such-preset"]) == 2 and frozen == [True, True]
    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "coopmanip"]
    assert script.value == "coopmanip.cli:console"
    capsys.readouterr()
