"""A team's robots stepped on several threads (sim.team_threads): the same arithmetic on
the same inputs as the compiled loop, so the same run bit for bit, whole, in chunks and
when interrupted; the threads end with the chunk; the policy and its environment variable."""

from __future__ import annotations

import signal
import threading

import numpy as np
import pytest

from builders import preset_spec
from coopmanip.sim import draws, team_threads
from coopmanip.sim.engine import EngineRun, simulate
from coopmanip.sim.team_threads import MIN_ROBOTS, Crew, ranges

# noise, packet loss and latency, the estimator through Step 1 into Step 2 (paper-n4: T1 10 s)
_ESTIMATOR = ["duration=12", "log.every=5", "network.loss=0.2", "network.latency=2"]
# rounds and sensor samples at lower rates than control, the partial law
_RATES = [
    "duration=3", 'controller.type="partial"', "network.period_steps=3",
    "network.latency=2", "sensors.period_steps=2",
]  # fmt: skip


def _run(over: list[str], threads: int, monkeypatch, **kw):
    monkeypatch.setenv("COOPMANIP_TEAM_THREADS", str(threads))
    return simulate(preset_spec("paper-n4", over), **kw)


def _team_threads_seen(monkeypatch) -> list[int]:
    seen: list[int] = []
    init = EngineRun.__init__

    def spy(self, spec):
        init(self, spec)
        seen.append(self.team_threads)

    monkeypatch.setattr(EngineRun, "__init__", spy)
    return seen


@pytest.mark.parametrize("over", [_ESTIMATOR, _RATES], ids=["estimator", "rates"])
def test_robots_on_threads_change_no_result(over, monkeypatch):
    one, done_one = _run(over, 1, monkeypatch)
    seen = _team_threads_seen(monkeypatch)
    three, done = _run(over, 3, monkeypatch)
    assert done and done_one and seen == [3]
    assert np.ptp(one["forces"]) + np.ptp(one["torques"]) > 0.1  # the robots did something
    for key in one:
        np.testing.assert_array_equal(three[key], one[key], err_msg=key)


def test_chunks_of_a_threaded_run_add_up_to_the_whole(monkeypatch):
    whole, _ = _run(_RATES, 1, monkeypatch)
    fine, done = _run(_RATES, 2, monkeypatch, chunk_seconds=1e-6)  # chunks of 100 steps
    assert done
    for key in whole:
        np.testing.assert_array_equal(fine[key], whole[key], err_msg=key)
    assert not [t for t in threading.enumerate() if t.name.startswith("coopmanip-team")]


def test_an_interrupt_stops_a_threaded_run_between_whole_steps(monkeypatch):
    whole, _ = _run(_ESTIMATOR, 1, monkeypatch)
    spec = preset_spec("paper-n4", _ESTIMATOR)
    monkeypatch.setenv("COOPMANIP_TEAM_THREADS", "2")
    run = EngineRun(spec)
    assert run.team_threads == 2
    steps = [0]
    step = Crew.step

    def step_and_interrupt(self, arg, own):  # Ctrl-C in the middle of the 3,210th step
        steps[0] += 1
        if steps[0] == 3210:
            signal.raise_signal(signal.SIGINT)
        return step(self, arg, own)

    monkeypatch.setattr(Crew, "step", step_and_interrupt)
    try:
        with pytest.raises(KeyboardInterrupt):
            while run.k < spec.n_steps + 1:
                run.advance(min(run.k + 500, spec.n_steps + 1))
    finally:
        run.close_draws()
    assert run.k == 3500  # the chunk's steps ran to its end, whole
    part = run.arrays()
    K = len(part["t"])
    assert 0 < K < len(whole["t"]) and run.k < spec.n_steps + 1
    for key in ("t", "p_C", "theta", "forces", "v_meas", "m_hat"):
        np.testing.assert_array_equal(part[key], whole[key][:K], err_msg=key)
    # and the run goes on from there to the same end
    while run.k < spec.n_steps + 1:
        run.advance(min(run.k + 500, spec.n_steps + 1))
    run.close_draws()
    rest = run.arrays()
    for key in ("t", "p_C", "forces", "m_hat"):
        np.testing.assert_array_equal(rest[key], whole[key], err_msg=key)


def test_the_policy_and_its_environment_variable(monkeypatch):
    monkeypatch.setattr(team_threads, "usable_cpus", lambda: 4)
    monkeypatch.delenv("COOPMANIP_TEAM_THREADS", raising=False)
    assert team_threads.team_threads(MIN_ROBOTS, estimator=True) == 4
    assert team_threads.team_threads(MIN_ROBOTS, estimator=True, draw_thread=True) == 3
    assert team_threads.team_threads(MIN_ROBOTS - 1, estimator=True) == 1
    monkeypatch.setattr(team_threads, "usable_cpus", lambda: 2)  # one CPU left: no threads
    assert team_threads.team_threads(MIN_ROBOTS, estimator=True, draw_thread=True) == 1
    assert team_threads.team_threads(MIN_ROBOTS, estimator=True) == 2
    monkeypatch.setattr(team_threads, "usable_cpus", lambda: 4)
    assert team_threads.team_threads(10 * MIN_ROBOTS, estimator=False) == 1  # partial law
    with draws.no_thread():  # campaign workers
        assert team_threads.team_threads(MIN_ROBOTS, estimator=True) == 1
    monkeypatch.setenv("COOPMANIP_TEAM_THREADS", "3")
    assert team_threads.team_threads(10, estimator=False) == 3
    assert team_threads.team_threads(2, estimator=False) == 2  # a robot a thread at most
    monkeypatch.setenv("COOPMANIP_TEAM_THREADS", "1")
    assert team_threads.team_threads(10 * MIN_ROBOTS, estimator=True) == 1
    for bad in ("0", "-2", "two", "1.5"):
        monkeypatch.setenv("COOPMANIP_TEAM_THREADS", bad)
        with pytest.raises(ValueError, match="COOPMANIP_TEAM_THREADS.*whole number >= 1"):
            team_threads.team_threads(100, estimator=True)


def test_ranges_cover_the_team_once_in_order():
    for n, parts in ((10, 3), (7, 7), (10_001, 8), (5, 2)):
        rs = ranges(n, parts)
        assert len(rs) == parts and rs[0][0] == 0 and rs[-1][1] == n
        assert all(a1 == b0 for (_, b0), (a1, _) in zip(rs, rs[1:], strict=False))
        sizes = [b - a for a, b in rs]
        assert max(sizes) - min(sizes) <= 1


def test_a_crew_runs_every_call_per_step_and_raises_a_thread_s_error():
    seen: list[tuple[str, object]] = []
    lock = threading.Lock()

    def call(name):
        def f(arg):
            with lock:
                seen.append((name, arg))
            if arg == "boom" and name == "t1":
                raise RuntimeError("from a thread")

        return f

    with Crew([call("t0"), call("t1")]) as crew:
        for k in range(3):
            crew.step(k, call("own"))
            assert sorted(n for n, a in seen if a == k) == ["own", "t0", "t1"]
        with pytest.raises(RuntimeError, match="from a thread"):
            crew.step("boom", call("own"))
        crew.step(9, call("own"))  # the crew goes on after an error
        assert sorted(n for n, a in seen if a == 9) == ["own", "t0", "t1"]
    assert not [t for t in threading.enumerate() if t.name.startswith("coopmanip-team")]
