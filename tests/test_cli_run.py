"""End to end through the CLI: the paper presets converge and the run directory reads back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from builders import simulate_preset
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


def test_matplotlib_is_imported_only_once_the_compiled_loop_runs(monkeypatch):
    """The figures' import waits for the loop's first chunk (else it competes for the GIL
    with the loading of the compiled loop), and then runs beside the loop."""
    import threading

    from coopmanip import runner
    from coopmanip.viz import figures

    imported = threading.Event()
    monkeypatch.setattr(figures, "preload", imported.set)
    told: list[tuple[int, int]] = []
    pre = runner._Preload(lambda d, n: told.append((d, n)))
    assert not imported.wait(0.3)
    pre.told(2000, 200001)  # the first chunk is done
    assert imported.wait(5.0) and told == [(2000, 200001)]
    pre.thread.join(5.0)
    assert not pre.thread.is_alive()


def _slow_preload(monkeypatch, seconds: float) -> list[str]:
    """Replace matplotlib's preload by a stand-in that takes ``seconds``; the list it
    returns records when the stand-in starts and ends."""
    import time

    from coopmanip.viz import figures

    events: list[str] = []

    def slow_import() -> None:
        events.append("import started")
        time.sleep(seconds)
        events.append("import done")

    monkeypatch.setattr(figures, "preload", slow_import)
    return events


def test_an_interrupt_while_the_run_waits_for_the_figures_import_comes_once_it_is_done(
    monkeypatch,
):
    """Ctrl-C while the run waits for matplotlib's import (before drawing) is raised once
    that import has finished: the thread is never left importing while the caller goes on
    (a second import of matplotlib meanwhile could be handed its half-made modules)."""
    import os
    import signal
    import threading

    from coopmanip import runner

    events = _slow_preload(monkeypatch, 0.4)
    pre = runner._Preload(None)
    pre.told(1, 10)
    timer = threading.Timer(0.1, os.kill, args=(os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        pre.join()
    assert events == ["import started", "import done"] and not pre.thread.is_alive()
    timer.join()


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


def test_a_run_stopped_before_its_first_sample_leaves_no_thread_importing(tmp_path, monkeypatch):
    """Interrupted before the first sample (nothing to save, no figures), ``run_scenario``
    raises only once the figures' import thread is idle: it never starts the import, and
    an import already under way is waited for (a process exiting while a thread imports
    extension modules can crash in Python's finalization)."""
    import threading
    import time

    from coopmanip import runner
    from coopmanip.scenario.loader import load_scenario

    events = _slow_preload(monkeypatch, 0.3)
    before = threading.active_count()
    for first_chunk_done in (False, True):
        events.clear()

        def stopped(scenario, progress, first_chunk_done=first_chunk_done):
            if first_chunk_done:
                progress(2000, 10001)
                time.sleep(0.05)  # the import is under way
            return {"t": np.zeros(0)}, False

        monkeypatch.setattr(runner, "_simulate", stopped)
        scen = load_scenario("paper-n4", ["duration=10"])
        with pytest.raises(KeyboardInterrupt):
            runner.run_scenario(scen, tmp_path / f"r{first_chunk_done}", plots=True)
        # at the moment the interrupt propagates, the thread is done (not importing)
        assert events == (["import started", "import done"] if first_chunk_done else [])
        time.sleep(0.1)
        assert events == (["import started", "import done"] if first_chunk_done else [])
        assert threading.active_count() == before  # the thread ended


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
