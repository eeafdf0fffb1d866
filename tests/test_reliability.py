"""No lost or mixed-up results: run directories, early checks, one-line errors, and what
a run says about itself (one test per problem; CLI subprocesses where exit codes or signals
are the behaviour under test)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from builders import child_pids
from coopmanip import load_run, signals
from coopmanip.cli import main
from coopmanip.errors import CoopmanipError, OutputError, RunDirError
from coopmanip.io.rundir import STAGING_PREFIX, check_output_dir, staged_run_dir, sweep_stale

#: a short run of the partial law (about 0.1 s of simulation)
SHORT = ["--set", "duration=1", "--set", 'controller.type="partial"', "-q"]
#: the partial law on delayed sensor samples with k_v dt = 1.9: diverges within ~0.5 s
DIVERGING = [
    "--set", "duration=5", "--set", 'controller.type="partial"', "--set", "controller.kv=1900",
    "--set", 'controller.twist_source="sensors"', "--set", "sensors.period_steps=2",
]  # fmt: skip
#: a two-phase run (estimation, then the robust law) of a few seconds of CPU
#: the shortest schedule on which paper-n4's estimation still has the signal it needs
#: (a shorter one fails loudly, exit 3), then 6 s of control
TWO_PHASE = [
    "--set", "duration=64", "--set", "estimator.t1=20", "--set", "estimator.window=1",
    "--set", "estimator.t2=33", "--set", "estimator.t3=46", "--set", "estimator.t4=58",
]  # fmt: skip


def cli(*args: str, timeout: float = 120, env: dict | None = None, **kw):
    """Run ``python -m coopmanip.cli ARGS`` in a real subprocess."""
    return subprocess.run(
        [sys.executable, "-m", "coopmanip.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
        **kw,
    )


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
    assert len(lines) == 1, err
    assert lines[0].startswith("coopmanip: error: "), err
    assert "Traceback" not in err
    return lines[0]


def no_debris(root: Path) -> None:
    left = [p for p in root.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert not left, left


@pytest.fixture(scope="module")
def est_run(tmp_path_factory) -> Path:
    """A two-phase run directory without figures (the estimator's arrays, t_control)."""
    out = tmp_path_factory.mktemp("est") / "run"
    assert main(["run", "paper-n4", "--out", str(out), "--no-plots", "-q", *TWO_PHASE]) == 0
    return out


# -- 1: safe run directories ----------------------------------------------------------------


def test_1_nonempty_run_dir_refused_and_overwrite_replaces_it_whole(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "paper-n4", "--out", str(out), "--no-plots", *SHORT]) == 0
    (out / "old-figure.png").write_bytes(b"from an older run")
    before = (out / "trajectory.npz").read_bytes()
    capsys.readouterr()
    assert main(["run", "paper-n4", "--out", str(out), "--no-plots", *SHORT]) == 2
    assert "--overwrite" in one_line_error(capsys.readouterr().err)
    assert (out / "trajectory.npz").read_bytes() == before  # untouched
    over = [*SHORT, "--set", "seed=5", "--set", 'controller.twist_source="sensors"']
    assert main(["run", "paper-n4", "--out", str(out), "--no-plots", "--overwrite", *over]) == 0
    assert not (out / "old-figure.png").exists()  # nothing of the old run is mixed in
    assert load_run(out).seed == 5
    no_debris(tmp_path)


def test_1_staged_dir_keeps_the_old_run_unless_the_new_one_was_saved(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / "keep").write_text("old")
    with pytest.raises(RunDirError):
        with staged_run_dir(out):
            pass
    with pytest.raises(KeyboardInterrupt):  # interrupted before anything was saved
        with staged_run_dir(out, overwrite=True) as tmp:
            (tmp / "trajectory.npz").write_bytes(b"half")
            raise KeyboardInterrupt
    assert (out / "keep").read_text() == "old" and not (out / "trajectory.npz").exists()
    with pytest.raises(KeyboardInterrupt):  # interrupted after saving: the new run wins
        with staged_run_dir(out, overwrite=True) as tmp:
            (tmp / "trajectory.npz").write_bytes(b"x")
            (tmp / "metrics.json").write_text("{}")
            raise KeyboardInterrupt
    assert sorted(os.listdir(out)) == ["metrics.json", "trajectory.npz"]
    # a staging directory of a process that died (SIGKILL) is swept by the next use
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    stale = tmp_path / f"{STAGING_PREFIX}r.{dead}.deadbeef"
    stale.mkdir()
    (stale / "trajectory.npz").write_bytes(b"\0" * 1000)
    assert sweep_stale(out) == [stale] and not stale.exists()
    no_debris(tmp_path)


def test_1_unfinished_writes_never_enter_a_run_directory(tmp_path):
    """A temporary file of a write that was cut short (a killed figure worker's
    ``.twist.png.<pid>.tmp``) is not moved into place with the run, saved or complete."""
    for interrupted in (False, True):
        out = tmp_path / f"r{interrupted}"
        with contextlib.suppress(KeyboardInterrupt):
            with staged_run_dir(out) as tmp:
                (tmp / "trajectory.npz").write_bytes(b"x")
                (tmp / "metrics.json").write_text("{}")
                (tmp / ".twist.png.4242.tmp").write_bytes(b"half a figure")
                if interrupted:
                    raise KeyboardInterrupt
        assert sorted(os.listdir(out)) == ["metrics.json", "trajectory.npz"]
    no_debris(tmp_path)


def test_5_signal_inside_a_deferred_section_arrives_after_it():
    """``signals.deferred`` holds SIGTERM back over the section (also when another thread is
    alive to take it) and delivers it once the section ends; nothing is lost."""
    seen = []
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait)  # a second thread the kernel may pick
    helper.start()
    try:
        with signals.interrupts_from_signals():
            with pytest.raises(signals.Terminated):
                with signals.deferred():
                    os.kill(os.getpid(), signal.SIGTERM)
                    for _ in range(200):  # the handler would have run by now
                        time.sleep(0.001)
                    seen.append("section finished")
            assert seen == ["section finished"] and signals.last_signal_name() == "SIGTERM"
    finally:
        stop.set()
        helper.join()


def test_5_a_signal_during_an_import_arrives_after_it(tmp_path, monkeypatch, capsys):
    """SIGTERM and SIGINT that land while a module is being imported are held until the
    import has finished (raised inside it, the interrupt would leave the module half
    initialised, and numba's compiled modules print it as a traceback), then delivered."""
    monkeypatch.syspath_prepend(str(tmp_path))
    for k, (sig, exc) in enumerate(
        [(signal.SIGTERM, signals.Terminated), (signal.SIGINT, KeyboardInterrupt)]
    ):
        name = f"_coopmanip_slow_import_{k}"
        (tmp_path / f"{name}.py").write_text(
            "import os, time\n"
            f"os.kill(os.getpid(), {int(sig)})\n"
            "for _ in range(300):  # the handler runs in here\n"
            "    time.sleep(0.001)\n"
            "FINISHED = True\n"
        )
        with signals.interrupts_from_signals():
            with pytest.raises(exc):
                __import__(name)
                for _ in range(5000):  # delivered within _IMPORT_POLL of the import's end
                    time.sleep(0.001)
            assert sys.modules[name].FINISHED and signals.last_signal() == sig
        del sys.modules[name]
    assert "Traceback" not in capsys.readouterr().err


def test_5_an_import_that_hangs_or_a_second_signal_is_still_interrupted(tmp_path, monkeypatch):
    """The hold for an import is bounded: a second signal during it is raised at once,
    and one import that outlasts ``_IMPORT_HOLD_MAX`` is interrupted when it runs out."""
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(signals, "_IMPORT_HOLD_MAX", 0.3)
    twice = "_coopmanip_import_signalled_twice"
    (tmp_path / f"{twice}.py").write_text(
        "import os, signal, time\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "for _ in range(50):\n"
        "    time.sleep(0.001)\n"
        "os.kill(os.getpid(), signal.SIGTERM)  # the user insists\n"
        "for _ in range(50):\n"
        "    time.sleep(0.001)\n"
        "LATE = True\n"
    )
    hangs = "_coopmanip_import_that_hangs"
    (tmp_path / f"{hangs}.py").write_text(
        "import os, signal, time\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "for _ in range(10000):  # 10 s\n"
        "    time.sleep(0.001)\n"
    )
    for name in (twice, hangs):
        with signals.interrupts_from_signals():
            t0 = time.monotonic()
            with pytest.raises(signals.Terminated):
                __import__(name)
            took = time.monotonic() - t0
        assert name not in sys.modules  # interrupted inside its import
        assert took < (0.3 if name == twice else 2.0), (name, took)
        # the first signal's hold outlives the session it was taken in: it is not
        # delivered into the next one (a later run in the same process)
        with signals.interrupts_from_signals():
            for _ in range(500):
                time.sleep(0.001)
            assert not signals.pending()


#: SIGTERM sent while numba's compiled ``_dispatcher`` imports ``_devicearray`` (a finder
#: on ``sys.meta_path`` sends it), in a process that had not imported numba yet
_SIGTERM_IN_NUMBA_IMPORT = """
import os, signal, sys, time
from coopmanip import signals
assert "numba" not in sys.modules
class Kill:
    def find_spec(self, name, path=None, target=None):
        if name == "numba._devicearray":
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(100):
                time.sleep(0.001)
        return None
sys.meta_path.insert(0, Kill())
try:
    with signals.interrupts_from_signals():
        import numba
        for _ in range(5000):
            time.sleep(0.001)
except signals.Terminated:
    print("numba" in sys.modules and hasattr(numba, "njit"))
"""


def test_5_sigterm_while_numba_imports_its_compiled_parts_prints_no_traceback():
    """The failure this guards against: numba's compiled module printed the interrupt,
    raised inside its import of another compiled module, as a traceback."""
    p = subprocess.run(
        [sys.executable, "-c", _SIGTERM_IN_NUMBA_IMPORT], capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert p.returncode == 0 and p.stdout.strip() == "True", p.stdout + p.stderr
    assert "Traceback" not in p.stderr, p.stderr


#: a storm of SIGTERM at the engine's noise draws (run in its own process: the fault it
#: guards against kills the interpreter). The product's handler runs only while the block
#: is being drawn (``inside``), and then once: a signal that lands in this script's own
#: bookkeeping (the loop, the except clause) is dropped, so only the engine is under test.
#: A hang prints every thread's stack before the test's timeout.
_STORM = """
import faulthandler, os, signal, sys, threading, time
import numpy as np
from coopmanip import signals
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import EngineRun

faulthandler.dump_traceback_later(45.0, exit=True)
threaded = len(sys.argv) > 2  # blocks of argv[2] steps, the next one on sim.draws' thread
over = ["network.loss=0.1", "duration=1"]
if threaded:
    from coopmanip.sim import engine
    EngineRun.BLOCK_STEPS = int(sys.argv[2])
    engine.thread_wanted = lambda: True
    over = ["network.loss=0.1", "duration=300", "log.every=1000"]
spec = build_spec(load_scenario("paper-n4", over))
run = EngineRun(spec)
run._next_block()  # (the fill kernels loaded before the storm)
done = [False]
inside = [False]

def storm(seconds):
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1e-4)
    finally:
        done[0] = True

caught = 0
with signals.interrupts_from_signals():
    product = signal.getsignal(signal.SIGTERM)

    def gated(signum, frame):
        if inside[0]:
            inside[0] = False
            product(signum, frame)

    signal.signal(signal.SIGTERM, gated)
    t = threading.Thread(target=storm, args=(float(sys.argv[1]),))
    t.start()
    quiet_until = None
    while quiet_until is None or time.monotonic() < quiet_until:
        if done[0] and quiet_until is None:
            quiet_until = time.monotonic() + 0.2
        try:
            inside[0] = True
            run._next_block()
            inside[0] = False
        except signals.Terminated:
            caught += 1
    t.join()
run.close_draws()
if threaded:
    engine.thread_wanted = lambda: False
ref = EngineRun(spec)
for _ in range(run.noise_block + 1):
    ref._next_block()
same = np.array_equal(ref.noise_buf, run.noise_buf) and np.array_equal(ref.loss_buf, run.loss_buf)
if run._prefetch is not None and run._prefetch.pending:  # its next block, drawn already
    run._next_block()
    ref._next_block()
    run.close_draws()
    same = same and np.array_equal(ref.noise_buf, run.noise_buf)
    if run._prefetch.pending:
        ref._next_block()
same = (
    same
    and ref.rng_sense.bit_generator.state == run.rng_sense.bit_generator.state
    and ref.rng_net.bit_generator.state == run.rng_net.bit_generator.state
)
print(caught, run.noise_block + 1, same)
"""


@pytest.mark.slow(10)
def test_5_sigterm_while_the_engine_draws_its_noise_never_crashes_it():
    """numba converts a numpy Generator argument by calling ``ctypes.cast`` in Python and
    reads the result unchecked, so an interrupt raised there by a signal handler crashed
    the interpreter (SIGSEGV: seen as a ``coopmanip run`` killed mid-simulation by
    SIGTERM, about once in 85). Under SIGTERM every 0.1 ms for 3 s the draws are
    interrupted only between blocks, and the blocks drawn are the seed's stream."""
    r = subprocess.run(
        [sys.executable, "-c", _STORM, "3.0"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr[-3000:]
    caught, blocks, same = r.stdout.split()
    assert int(caught) > 100 and int(blocks) > 100, r.stdout  # the storm did land
    assert same == "True", r.stdout


@pytest.mark.slow(6)
def test_5_sigterm_while_blocks_are_handed_to_the_draw_thread_keeps_the_stream():
    """The same storm, with the next block drawn on ``sim.draws``' thread (blocks of 8
    steps): an interrupt never lands between handing a block to the thread and counting
    it, so the blocks are still the seed's stream, in order."""
    r = subprocess.run(
        [sys.executable, "-c", _STORM, "1.5", "8"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr[-3000:]
    caught, blocks, same = r.stdout.split()
    assert int(caught) > 100 and int(blocks) > 200, r.stdout
    assert same == "True", r.stdout


def test_5_interrupt_lost_in_a_finalizer_is_delivered_again(capsys):
    """An interrupt raised while a finalizer runs (numba compiles through such callbacks)
    is not printed as an ignored traceback and still stops the program."""

    class Slow:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(200):
                time.sleep(0.001)  # the handler raises here, inside __del__

    with signals.interrupts_from_signals():
        with pytest.raises(signals.Terminated):
            Slow()  # finalized at once
            for _ in range(2000):
                time.sleep(0.001)
        assert signals.pending()
    assert "Traceback" not in capsys.readouterr().err


def test_5_an_interrupt_while_the_hook_starts_its_redelivery_is_delivered_later(monkeypatch):
    """The hook that re-delivers a lost interrupt starts a thread; a signal landing while
    the main thread waits for that thread to start (as the re-delivery itself did on a
    loaded machine) is raised inside the hook: it must not escape it (printed as an
    ignored traceback), and the re-delivery must still come, after the hook returned."""
    real_start = threading.Thread.start
    in_hook = [False]
    sent: list[tuple[int, bool]] = []

    def start_then_interrupted(self):
        real_start(self)
        raise signals.Terminated(signal.SIGTERM)  # what the handler raises here

    def kill(pid, signum):
        sent.append((signum, in_hook[0]))

    class Lost:
        exc_value = signals.Terminated(signal.SIGTERM)
        object = None

    monkeypatch.setattr(os, "kill", kill)
    with signals.interrupts_from_signals():
        hook = sys.unraisablehook
        signals._last = signal.SIGTERM  # a signal arrived and was lost
        monkeypatch.setattr(threading.Thread, "start", start_then_interrupted)
        in_hook[0] = True
        hook(Lost())  # does not raise
        in_hook[0] = False
        monkeypatch.setattr(threading.Thread, "start", real_start)
        end = time.monotonic() + 5
        while not sent and time.monotonic() < end:
            time.sleep(0.005)
    assert sent == [(signal.SIGTERM, False)]


def test_5_a_cleanup_cut_short_by_the_interrupt_fails_quietly_when_collected(monkeypatch):
    """An interrupt that lands inside a cleanup (llvmlite closing a handle while numba
    compiles) leaves an object whose ``__del__`` fails later: after a signal that error
    is not reported; before any signal it goes to the previous hook as before."""
    seen: list[type] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(type(u.exc_value)))

    class HalfClosed:
        def __del__(self) -> None:
            del self.handle  # gone already: the interrupted close removed it

    def collect() -> list[type]:
        seen.clear()
        obj = HalfClosed()
        del obj
        return list(seen)

    with signals.interrupts_from_signals():
        assert collect() == [AttributeError]  # no signal yet: reported
        with pytest.raises(signals.Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(2000):
                time.sleep(0.001)
        assert collect() == []  # after the signal: the cut-short cleanup is not a fault
    assert collect() == [AttributeError]  # handlers removed: the previous hook again


# -- 3: divergence --------------------------------------------------------------------------


def test_3_known_instability_refused_before_running(tmp_path, capsys, monkeypatch):
    import coopmanip.runner as runner

    monkeypatch.setattr(runner, "_simulate", lambda *a: pytest.fail("simulated"))
    args = ["run", "paper-n10", "--out", str(tmp_path / "d"), "-q"]
    over = ["--set", "dt=1.0", "--set", "controller.kv=1000", "--set", "controller.type=partial"]
    assert main([*args, *over]) == 2
    msg = one_line_error(capsys.readouterr().err)
    assert "controller.kv" in msg and "< 2" in msg and "1000" in msg
    assert not (tmp_path / "d").exists()


@pytest.mark.slow(20)
def test_3_diverging_run_saved_up_to_first_nonfinite_state_exit_4(tmp_path):
    out = tmp_path / "d"
    r = cli("run", "paper-n4", "--out", str(out), "-q", "--no-plots", *DIVERGING)
    assert r.returncode == 4, r.stderr
    msg = one_line_error(r.stderr)
    assert "diverged" in msg and "controller.kv" in msg and " at t = " in msg
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and m["status"] == "diverged"
    assert "t = " in m["stop_reason"] and "likely cause" in m["stop_reason"]
    run = load_run(out)  # loads: every saved sample is finite
    assert 0.1 < run.t[-1] < 5.0 and np.all(np.isfinite(run.forces))
    assert np.abs(run.forces).max() > 1e10  # and it really was diverging
    no_debris(tmp_path)


# -- 4: inputs and the output location checked before simulating ---------------------------


def test_4_output_location_and_fields_checked_before_simulating(tmp_path, capsys, monkeypatch):
    import coopmanip.runner as runner

    monkeypatch.setattr(runner, "_simulate", lambda *a: pytest.fail("simulated"))
    afile = tmp_path / "file"
    afile.write_text("x")
    cases = {
        str(afile): "not a directory",
        str(afile / "sub"): "is a file",
        str(tmp_path / ("n" * 300)): "allows",
        "/proc/coopmanip-out": "/proc",
        "": "empty path",
    }
    for out, words in cases.items():
        assert main(["run", "paper-n4", "--out", out, *SHORT]) == 2, out
        assert words in one_line_error(capsys.readouterr().err), out
    assert (
        main(["run", "paper-n4", "--out", str(tmp_path / "s"), *SHORT, "--set", f"seed={2**64}"])
        == 2
    )
    assert "'seed'" in one_line_error(capsys.readouterr().err)
    with pytest.raises(OutputError, match="MiB free"):  # a full disk, by its free space
        check_output_dir(tmp_path / "big", need_bytes=1 << 62)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


# -- 5: SIGTERM like Ctrl-C; plot workers die with their parent -----------------------------


def _wait_for(pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.slow(25)
def test_5_sigterm_saves_partial_results_and_exits_143(tmp_path):
    out = tmp_path / "long"
    import threading

    p = subprocess.Popen(
        [sys.executable, "-m", "coopmanip.cli", "run", "paper-n4", "--out", str(out),
         "--no-plots", "--set", "duration=3000"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        env={**os.environ, "COOPMANIP_PROGRESS_EVERY": "0.2"},  # a line soon, in a pipe
    )  # fmt: skip
    chunks: list[bytes] = []
    reader = threading.Thread(target=lambda: chunks.extend(iter(lambda: p.stderr.read1(), b"")))
    reader.start()
    try:  # the progress bar shows once samples are computed: then SIGTERM
        assert _wait_for(lambda: b"step" in b"".join(chunks), 60), b"".join(chunks)
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=60)
    finally:
        p.kill()
        reader.join(10)
    err = b"".join(chunks).decode(errors="replace")
    assert p.returncode == 143, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and m["status"] == "interrupted"
    assert "SIGTERM" in m["stop_reason"]
    run = load_run(out)
    assert 1.0 < run.t[-1] < 3000.0
    no_debris(tmp_path)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow(15)
def test_5_plot_workers_die_with_a_killed_parent(est_run, tmp_path):
    p = subprocess.Popen(
        [sys.executable, "-m", "coopmanip.cli", "plot", str(est_run), "--out", str(tmp_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "COOPMANIP_PLOT_JOBS": "2"}, start_new_session=True,
    )  # fmt: skip
    workers: list[int] = []
    try:
        assert _wait_for(lambda: len(child_pids(p.pid)) >= 2, 60), "no plot workers started"
        workers = child_pids(p.pid)
        p.kill()  # SIGKILL: no handler runs in the parent
        p.wait(timeout=10)
        assert _wait_for(lambda: not any(_alive(w) for w in workers), 10), workers
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


def test_5_an_interrupt_while_the_figure_workers_draw_stops_them(est_run, tmp_path, monkeypatch):
    """SIGTERM (here: its KeyboardInterrupt, from an alarm) while the forked workers draw
    and this process waits for them: the interrupt propagates at once, no worker is left
    running and no temporary figure file is left behind."""
    import multiprocessing as mp

    from coopmanip.viz import figures

    me = os.getpid()
    draw = figures._render

    def slow(jobs):
        if os.getpid() != me:
            time.sleep(60.0)  # a worker still drawing when the interrupt comes
        return draw(jobs)

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "_render", slow)
    # matplotlib imported first: on a loaded machine its import can outlast the alarm, and
    # an interrupt inside an import surfaces as another error (not what is tested here)
    figures.preload()
    before = set(mp.active_children())
    old = signal.signal(signal.SIGALRM, interrupt)
    t0 = time.monotonic()
    try:
        signal.setitimer(signal.ITIMER_REAL, 1.0)
        with pytest.raises(KeyboardInterrupt):
            figures.plot_run(est_run, tmp_path / "fig", jobs=2)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
    assert time.monotonic() - t0 < 20.0
    assert [p for p in mp.active_children() if p not in before and p.is_alive()] == []
    assert list((tmp_path / "fig").glob(".*.tmp")) == []


def test_5_a_failing_figure_worker_is_reported_with_its_error(est_run, tmp_path, monkeypatch):
    from coopmanip.viz import figures

    me = os.getpid()
    draw = figures._render

    def broken(jobs):
        if os.getpid() != me:
            raise ValueError("no room on the canvas")
        return draw(jobs)

    monkeypatch.setattr(figures, "_render", broken)
    with pytest.raises(RuntimeError, match="ValueError: no room on the canvas"):
        figures.plot_run(est_run, tmp_path / "fig", jobs=2)


# -- 6-8: crashes that are now one-line errors ----------------------------------------------


def test_5_a_save_that_fails_while_the_figures_are_drawn_stops_their_workers(
    tmp_path, monkeypatch, capsys
):
    """The first-look figures are drawn by workers forked before the run is saved: a save
    that fails (here: a full disk after the pre-flight check) stops them, is a one-line
    error naming the directory and the OS error (exit 2, not a traceback), and leaves
    neither a worker nor a staged directory behind."""
    import errno
    import multiprocessing as mp

    from coopmanip import runner

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runner, "save_run", full_disk)
    before = set(mp.active_children())
    out = tmp_path / "full"
    assert main(["run", "paper-n4", "--out", str(out), *SHORT]) == 2
    assert [p for p in mp.active_children() if p not in before and p.is_alive()] == []
    msg = one_line_error(capsys.readouterr().err)
    assert str(out) in msg and "No space left on device" in msg
    assert not out.exists()
    no_debris(tmp_path)


def test_5_the_networked_world_names_a_failed_write_too(tmp_path, monkeypatch):
    """The world node writes its run through its own staging block: the same one-line
    error (a CoopmanipError, exit 2 under the CLI) for a full disk, and nothing staged."""
    import errno

    from coopmanip import runner
    from coopmanip.errors import OutputError
    from coopmanip.runtime import world_node
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.engine import simulate

    scenario = load_scenario("paper-n4", ["duration=0.05", 'controller.type="partial"'])
    arrays, completed = simulate(build_spec(scenario))

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runner, "save_run", full_disk)
    out = tmp_path / "world"
    with pytest.raises(OutputError, match="No space left on device") as err:
        world_node._save(scenario, arrays, completed, {}, out, False, False)
    assert str(out) in str(err.value)
    assert not out.exists()
    no_debris(tmp_path)


def test_6_runs_too_big_for_memory_refused_with_what_fits(tmp_path, capsys):
    out = str(tmp_path / "m")
    assert main(["run", "paper-n4", "--out", out, *SHORT, "--set", "team.n=100000",
                 "--set", "duration=1e9"]) == 2  # fmt: skip
    msg = one_line_error(capsys.readouterr().err)
    assert "'log.every'" in msg and "GiB" in msg and "log.every >=" in msg and "duration <=" in msg
    assert main(["run", "paper-n4", "--out", out, *SHORT, "--set", f"team.n={2**63 - 1}"]) == 2
    assert "'team.n'" in one_line_error(capsys.readouterr().err)
    assert not (tmp_path / "m").exists()


def test_7_tiny_mass_is_a_clear_outcome_not_a_crash(tmp_path, capsys):
    code = main(["run", "paper-n4", "--out", str(tmp_path / "m"), *SHORT, "--no-plots",
                 "--set", "load.mass=1e-300"])  # fmt: skip
    assert code in (0, 2, 4)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if code:
        assert "load.mass" in one_line_error(err)


def test_8_bad_plot_tune_export_targets_are_one_line_errors(est_run, tmp_path, capsys):
    bad = tmp_path / "list"
    bad.mkdir()
    for f in ("trajectory.npz", "scenario.toml"):
        (bad / f).write_bytes((est_run / f).read_bytes())
    (bad / "metrics.json").write_text("[1, 2]")
    afile = tmp_path / "afile"
    afile.write_text("x")
    cases = [
        (["plot", str(bad)], "JSON object"),
        (["plot", str(est_run), "--out", str(afile)], "is a file"),
        (["tune", "paper-n4", "--samples", "10", "--write", str(tmp_path)], "is a directory"),
        (["export-mjcf", "paper-n4", "-o", str(tmp_path)], "is a directory"),
    ]
    for args, words in cases:
        assert main(args) == 2, args
        assert words in one_line_error(capsys.readouterr().err), args


# -- 9: only user errors are one line; a bug shows its traceback -----------------------------


@pytest.mark.slow(20)
def test_9_bugs_show_a_traceback_and_exit_70():
    code = (
        "import sys, coopmanip.scenario.loader as l, coopmanip.cli as c\n"
        "def bug(*a): raise ValueError('an internal slip')\n"
        "l.load_scenario = bug\n"
        "sys.exit(c.main(['show', 'paper-n4']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 70
    assert "Traceback" in r.stderr and "ValueError: an internal slip" in r.stderr
    assert "bug in coopmanip" in r.stderr and "report" in r.stderr
    r = cli("show", "paper-n4", "--set", "load.mass=-1")
    assert r.returncode == 2 and "'load.mass'" in one_line_error(r.stderr)
    assert issubclass(__import__("coopmanip.results").results.RunFormatError, CoopmanipError)


def test_9_a_crash_in_compiled_code_says_where_it_happened():
    # a segmentation fault (here a read of address 0 through ctypes, standing in for a
    # fault in compiled code) kills the process, but not silently: every thread's stack
    code = (
        "import ctypes, sys, coopmanip.scenario.loader as l, coopmanip.cli as c\n"
        "def crash(*a): ctypes.string_at(0)\n"
        "l.load_scenario = crash\n"
        "sys.exit(c.console(['show', 'paper-n4']))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONFAULTHANDLER"}
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env
    )
    assert r.returncode == -signal.SIGSEGV, r.stderr
    assert "Fatal Python error: Segmentation fault" in r.stderr
    assert "line 2 in crash" in r.stderr and "in _cmd_show" in r.stderr, r.stderr


def test_9_an_interrupt_turned_into_another_error_is_an_interrupt_not_a_bug():
    # a signal handler's exception raised inside a library call that replaces it with an
    # error of its own (numpy does so in some calls): exit 143, one line, no traceback
    code = (
        "import signal, sys, coopmanip.scenario.loader as l, coopmanip.cli as c\n"
        "from coopmanip.signals import Terminated\n"
        "def slip(*a):\n"
        "    try:\n"
        "        signal.raise_signal(signal.SIGTERM)\n"
        "    except Terminated as exc:\n"
        "        raise TypeError('a library error') from exc\n"
        "l.load_scenario = slip\n"
        "sys.exit(c.main(['show', 'paper-n4']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 143, r.stderr
    assert [ln for ln in r.stderr.splitlines() if ln.strip()] == [
        "coopmanip: interrupted (SIGTERM; it surfaced as TypeError: a library error)"
    ], r.stderr


# -- 10-17: misleading output ---------------------------------------------------------------


def test_10_run_ending_before_control_is_said(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "paper-n10", "--out", str(out), "--no-plots", "--set", "duration=20"]) == 0
    cap = capsys.readouterr()
    assert "before the control starts at t = 145 s" in cap.err
    assert "no control phase" in cap.out


def test_11_set_base_is_refused(capsys):
    assert main(["show", "paper-n4", "--set", "base=paper-n10"]) == 2
    assert "'base'" in one_line_error(capsys.readouterr().err)


def test_12_changing_a_kind_drops_the_old_kinds_fields(tmp_path, capsys):
    from coopmanip.scenario.loader import load_scenario

    f = tmp_path / "disk.toml"
    f.write_text('base = "paper-n4"\n[load]\nshape = "disk"\nradius = 1.5\n')
    s = load_scenario(f).as_dict()
    assert s["load"]["radius"] == 1.5 and "length" not in s["load"]
    s = load_scenario(
        "paper-n10", ["reference.type=constant", "reference.value=[0.1, 0, 0]"]
    ).as_dict()
    assert s["reference"] == {"type": "constant", "value": [0.1, 0.0, 0.0]}
    s = load_scenario(
        "paper-n4", ["load.shape=polygon", "load.vertices=[[0,0],[3,0],[0,2]]"]
    ).as_dict()
    assert "width" not in s["load"] and len(s["load"]["vertices"]) == 3
    over = ["--set", "load.shape=disk", "--set", "load.radius=1", "--set", "load.length=2"]
    assert main(["show", "paper-n4", *over]) == 2
    assert "'load.length'" in one_line_error(capsys.readouterr().err)  # a new field still checked


def test_13_library_run_applies_overrides_to_a_dict():
    import coopmanip
    from coopmanip.scenario.loader import load_raw

    run = coopmanip.run(load_raw("paper-n4"), overrides=["duration=0.5", "controller.type=partial"])
    assert run.t[-1] == pytest.approx(0.5)
    run = coopmanip.run({"base": "paper-n4", "duration": 0.2, "controller": {"type": "partial"}})
    assert run.n == 4 and run.t[-1] == pytest.approx(0.2)


def test_14_contacts_far_outside_the_load_refused(tmp_path, capsys):
    pts = "[[100.0, 0.0], [2.0, 1.1], [-2.0, 1.1], [-2.0, -1.1]]"
    args = ["run", "paper-n4", "--out", str(tmp_path / "r"), *SHORT,
            "--set", "grasp.placement=explicit", "--set", f"grasp.points={pts}"]  # fmt: skip
    assert main(args) == 2
    msg = one_line_error(capsys.readouterr().err)
    assert "'grasp.points[0]'" in msg and "outside the load" in msg
    ok = [*args[:-1], "grasp.points=[[2.0, -1.1], [2.0, 1.1], [-2.0, 1.1], [-2.0, -1.1]]"]
    ok.append("--no-plots")
    assert main(ok) == 0


def test_15_file_and_option_errors_name_what_is_wrong(est_run, tmp_path, capsys):
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    csv = tmp_path / "ref.csv"
    csv.write_bytes("t,vx,vy,omega\n0,0,0,0\n1,0.1,0,0 # \xe9\n".encode("latin-1"))
    ref = tmp_path / "ref.toml"
    ref.write_text('base = "paper-n4"\n[reference]\ntype = "table"\ncsv = "ref.csv"\n')
    broken = tmp_path / "broken.toml"
    broken.write_text("duration = = 3\n")
    chain = tmp_path / "c0.toml"
    chain.write_text('base = "paper-n4"\n')
    for i in range(1, 10):
        (tmp_path / f"c{i}.toml").write_text(f'base = "c{i - 1}.toml"\n')
    (tmp_path / "loop_a.toml").write_text('base = "loop_b.toml"\n')
    (tmp_path / "loop_b.toml").write_text('base = "loop_a.toml"\n')
    pickled = tmp_path / "pickled"
    pickled.mkdir()
    with np.load(est_run / "trajectory.npz") as z:
        arrays = dict(z)
    np.savez(pickled / "trajectory.npz", **arrays, evil=np.array([{"a": 1}], dtype=object))
    cases = [
        (["show", str(latin)], "latin.toml: not UTF-8"),
        (["show", str(ref)], "ref.csv: not UTF-8"),
        (["show", str(broken)], "broken.toml: not valid TOML"),
        (["show", str(tmp_path / "loop_a.toml")], "cycle"),
        (["plot", str(pickled)], "pickled"),
        (["reproduce", "--jobs", "0", "--out", str(tmp_path / "rep")], "--jobs"),
        (["tune", "paper-n4", "--epsilon", "nan"], "--epsilon"),
        (["animate", str(est_run), "--speed", "1e-6", "-o", str(tmp_path / "a.gif")], "frames"),
        (["run", "paper-n4", "--out", "", *SHORT], "empty path"),
    ]
    for args, words in cases:
        assert main(args) == 2, args
        msg = one_line_error(capsys.readouterr().err)
        assert words in msg, (args, msg)
        assert "TOML" not in words or "scenario field" not in msg
    assert main(["show", str(tmp_path / "c9.toml")]) == 0  # 10 levels, no cycle: fine
    capsys.readouterr()
    assert main(["run", "paper-n4", "--out", str(tmp_path / "np"), "--no-plots",
                 *SHORT[:-1]]) == 0  # fmt: skip
    assert "figures" not in capsys.readouterr().out
    assert not (tmp_path / "rep").exists() and not (tmp_path / "a.gif").exists()


def test_16_summary_leads_with_whether_it_worked(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "paper-n4", "--out", str(out), "--no-plots", *TWO_PHASE]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("wrote ")
    m = json.loads((out / "metrics.json").read_text())
    assert m["reaching_time"] is not None and m["reaching_time"] < 3.0
    if not m["converged"]:  # below the noise floor: never "not reached" for a run that worked
        assert lines[1].startswith("tracking: |e| entered its steady-state band")
    assert not any("not reached" in ln for ln in lines)


def test_17_fields_without_effect_are_named(capsys):
    assert main(["show", "paper-n10", "--set", "controller.type=partial",
                 "--set", "network.loss=0.1"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "sensors.sigma = 0.2" in err and "network.loss = 0.1" in err and "no effect" in err
    assert main(["show", "paper-n10", "--set", "controller.type=partial", "--set",
                 'controller.twist_source="sensors"']) == 0  # fmt: skip
    assert "no effect" not in capsys.readouterr().err


def test_a_run_stopped_before_its_first_sample_says_so_and_saves_nothing(tmp_path):
    """Interrupted before step 0 was logged: a one-line error with the interrupt's exit
    status, not a traceback from the metrics, and no half-written run directory. (Under
    the CLI's signal handlers, as a run is: entering them forgets a signal an earlier test
    of this process recorded, which would set the exit status.)"""
    from coopmanip.errors import EXIT_SIGINT, NoSamplesError
    from coopmanip.runner import finish_run
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario
    from coopmanip.sim.engine import EngineRun

    s = load_scenario("paper-n4", ["duration=1"])
    arrays = EngineRun(build_spec(s)).arrays()  # nothing advanced: no sample
    out = tmp_path / "run"
    out.mkdir()
    with signals.interrupts_from_signals():
        with pytest.raises(NoSamplesError, match="before its first logged sample") as info:
            finish_run(s, arrays, False, out)
    assert info.value.exit_code == EXIT_SIGINT
    assert list(out.iterdir()) == []
