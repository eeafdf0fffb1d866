"""The next block of random draws made on a thread (sim.draws): the same draws in the
same order, so the same run bit for bit; no thread outlives a run; campaign workers and
``COOPMANIP_DRAW_THREAD=0`` keep the draws on the run's own thread."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from builders import preset_spec
from coopmanip.campaign import trial
from coopmanip.sim import draws
from coopmanip.sim.engine import EngineRun, simulate

# noise, packet loss and latency, the estimator on (its probes use the noisy velocities)
_OVER = ["duration=3", "log.every=5", "network.loss=0.2", "network.latency=2"]


@pytest.fixture
def small_blocks(monkeypatch):
    """Blocks of 50 steps: a run of 3 s (3,001 steps) draws 61 of them."""
    monkeypatch.setattr(EngineRun, "BLOCK_STEPS", 50)


def _started(monkeypatch) -> list[int]:
    """Count the blocks begun on the thread."""
    count: list[int] = []
    start = draws.Prefetch.start

    def spy(self, noise, loss):
        count.append(1)
        return start(self, noise, loss)

    monkeypatch.setattr(draws.Prefetch, "start", spy)
    return count


def _simulate(monkeypatch, thread: bool, **kw):
    import coopmanip.sim.engine as engine

    monkeypatch.setattr(engine, "thread_wanted", lambda: thread)
    return simulate(preset_spec("paper-n4", _OVER), **kw)


def test_the_draw_thread_changes_no_result(small_blocks, monkeypatch):
    own, done_own = _simulate(monkeypatch, thread=False)
    started = _started(monkeypatch)
    threaded, done = _simulate(monkeypatch, thread=True)
    assert done and done_own
    assert len(started) == 60  # every block but the first, which the run draws itself
    assert np.ptp(own["v_meas"]) > 0.1  # noisy velocities
    for key in own:
        np.testing.assert_array_equal(threaded[key], own[key], err_msg=key)
    fine, _ = _simulate(monkeypatch, thread=True, chunk_seconds=1e-6)  # then chunks of 100
    for key in own:
        np.testing.assert_array_equal(fine[key], own[key], err_msg=key)


def test_no_draw_thread_outlives_a_run_and_an_interrupted_run_keeps_its_draws(
    small_blocks, monkeypatch
):
    whole, _ = _simulate(monkeypatch, thread=True)
    stop_at = 2300  # (the first chunk is 2,000 steps, the next ones 100)

    def progress(done: int, total: int) -> None:
        if done >= stop_at:
            raise KeyboardInterrupt

    cut, completed = _simulate(monkeypatch, thread=True, progress=progress, chunk_seconds=1e-6)
    assert not completed
    assert not [t for t in threading.enumerate() if t.name == "coopmanip-draws"]
    K = cut["t"].shape[0]
    assert 0 < K < whole["t"].shape[0]
    for key in ("v_meas", "forces", "v_C"):
        np.testing.assert_array_equal(cut[key], whole[key][:K], err_msg=key)


def test_campaign_workers_and_the_environment_keep_the_draws_on_the_run_thread(monkeypatch):
    monkeypatch.delenv("COOPMANIP_DRAW_THREAD", raising=False)
    monkeypatch.setattr(draws.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert draws.thread_wanted()
    with draws.no_thread():
        assert not draws.thread_wanted()
    assert draws.thread_wanted()
    monkeypatch.setattr(trial, "IN_WORKER", True)
    with trial._draws_of_a_worker():
        assert not draws.thread_wanted()
    monkeypatch.setenv("COOPMANIP_DRAW_THREAD", "0")
    assert not draws.thread_wanted()
    monkeypatch.delenv("COOPMANIP_DRAW_THREAD")
    monkeypatch.setattr(draws.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert not draws.thread_wanted()


def test_an_error_of_the_draw_thread_is_raised_where_the_block_is_taken():
    def fill(noise, loss):
        raise ValueError("bad block")

    pre = draws.Prefetch(fill)
    pre.start(np.zeros(3), np.zeros(1))
    assert pre.pending
    with pytest.raises(ValueError, match="bad block"):
        pre.take()
    assert not pre.pending
    with pytest.raises(RuntimeError, match="no block"):
        pre.take()
    pre.close()
    assert not [t for t in threading.enumerate() if t.name == "coopmanip-draws"]


def test_the_draw_thread_serves_block_after_block_and_ends_when_idle():
    """One thread draws block after block (a hand-over, not a new thread, per block); left
    without a block for ``IDLE_S`` it ends, so a run dropped without ``close_draws`` is not
    kept alive by it, and a later block starts a new one."""
    seen: list[int] = []

    def fill(noise, loss):
        seen.append(threading.get_ident())
        noise[:] = len(seen)

    pre = draws.Prefetch(fill)
    pre.IDLE_S = 0.2
    for j in range(1, 6):
        pre.start(np.zeros(2), np.zeros(1))
        noise, _ = pre.take()
        assert noise[0] == j
    assert len(set(seen)) == 1
    for _ in range(100):  # idle: the thread ends
        if not [t for t in threading.enumerate() if t.name == "coopmanip-draws"]:
            break
        threading.Event().wait(0.02)
    assert not [t for t in threading.enumerate() if t.name == "coopmanip-draws"]
    pre.start(np.zeros(2), np.zeros(1))
    assert pre.take()[0][0] == 6 and len(set(seen)) <= 2
    pre.close()


def test_a_run_that_goes_on_after_close_draws_keeps_its_stream(small_blocks, monkeypatch):
    """``close_draws`` waits for the block in flight and keeps it: a run advanced after it
    (the runtime's warm-up closes a scratch run; a backend may close early) still draws
    the seed's stream in order."""
    import coopmanip.sim.engine as engine

    spec = preset_spec("paper-n4", _OVER)
    monkeypatch.setattr(engine, "thread_wanted", lambda: False)
    ref = EngineRun(spec)
    monkeypatch.setattr(engine, "thread_wanted", lambda: True)
    run = EngineRun(spec)
    for k in range(0, 1000, 50):
        ref._draws(k)
        run._draws(k)
        run.close_draws()
        assert not [t for t in threading.enumerate() if t.name == "coopmanip-draws"]
        np.testing.assert_array_equal(run.noise_buf, ref.noise_buf)
        np.testing.assert_array_equal(run.loss_buf, ref.loss_buf)
