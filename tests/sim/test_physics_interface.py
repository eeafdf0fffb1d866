"""The one physics interface (``sim/physics.py``): any physics drives the same team."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from builders import preset_spec
from coopmanip.model.geometry import new_anchors
from coopmanip.model.load import load_step
from coopmanip.signals import Terminated, interrupts_from_signals
from coopmanip.sim.engine import EngineRun, run_in_chunks, simulate
from coopmanip.sim.physics import Physics


class _OwnLoop:
    """A physics written outside the package: step by step through ``Team.control``."""

    def __init__(self, team: EngineRun) -> None:
        self.team, self.k = team, 0
        self.q = team.q
        self.anchors = new_anchors(1)

    def advance(self, k1: int) -> None:
        s = self.team.spec
        m, J, dt = float(s.load.mass), float(s.load.inertia), float(s.dt)
        for k in range(self.k, k1):
            w = self.team.control(k, self.q)
            self.k = k + 1
            if k < s.n_steps:
                load_step(
                    self.q, self.team.contacts_body, w, m, J, dt, int(s.substeps), self.anchors
                )

    def check_divergence(self) -> bool:
        return self.team.check_divergence()

    def arrays(self) -> dict[str, np.ndarray]:
        return self.team.arrays()


def test_a_physics_written_outside_the_package_gives_the_engines_run():
    # the estimator, the robust law and noise on: the compiled loop and a Python loop
    # through the interface must produce the same run (same draws, same order)
    spec = preset_spec("paper-n4", ["duration=3", "log.every=10"])
    ref, done = simulate(spec)
    assert done
    phys: Physics = _OwnLoop(EngineRun(spec))
    assert run_in_chunks(phys, spec.n_steps + 1, phys.advance, None, 0.05)
    out = phys.arrays()
    for key in ("p_C", "theta", "v_C", "omega", "forces", "torques", "v_C_hat"):
        np.testing.assert_allclose(out[key], ref[key], rtol=0, atol=1e-9, err_msg=key)


def test_the_driver_stops_a_physics_whose_state_diverges():
    spec = preset_spec("paper-n4", ["duration=3", "log.every=10"])
    phys = _OwnLoop(EngineRun(spec))

    def advance(k1: int) -> None:
        phys.advance(k1)
        if phys.k > 500:
            phys.q[3] = np.nan  # the load's v_x stops being finite

    # tiny chunks (the smallest the driver allows: 100 steps) so it checks early
    assert not run_in_chunks(phys, spec.n_steps + 1, advance, None, 1e-9, first=200)
    assert 500 < phys.k <= 700  # stopped at the first check after the state went bad


def test_an_interrupt_a_library_turned_into_another_error_stops_the_run_keeping_it():
    # numpy turns an exception raised by a signal handler inside some of its calls into
    # its own error (seen: TypeError from np.unique under SIGTERM): the driver stops the
    # run as interrupted, with what was computed; the same error without a signal is raised
    spec = preset_spec("paper-n4", ["duration=3", "log.every=10"])
    for signalled in (True, False):
        phys = _OwnLoop(EngineRun(spec))

        def advance(k1: int, phys=phys, signalled=signalled) -> None:
            phys.advance(k1)
            if phys.k > 500:
                try:
                    if signalled:
                        signal.raise_signal(signal.SIGTERM)
                    raise ValueError("not a signal")
                except Terminated as exc:
                    raise TypeError("a library's own error") from exc

        with interrupts_from_signals():
            if signalled:
                assert not run_in_chunks(phys, spec.n_steps + 1, advance, None, 1e-9, first=200)
            else:
                with pytest.raises(ValueError, match="not a signal"):
                    run_in_chunks(phys, spec.n_steps + 1, advance, None, 1e-9, first=200)
        assert 500 < phys.k <= 700
        out = phys.arrays()
        assert np.isfinite(out["p_C"]).all() and len(out["t"]) > 50


NETWORK = ["network.loss=0.2", "network.latency=2", "log.every=7"]


@pytest.mark.parametrize(
    "over",
    [
        ["duration=2"],  # the estimator's first phase: noise, its messages, a spin
        ['controller.type="partial"', 'controller.twist_source="sensors"', "duration=1"],
    ],
    ids=["estimator", "partial"],
)
def test_the_per_step_entry_point_gives_the_built_in_loops_run_bit_for_bit(over):
    # the compiled loop inlines the same control_step that control() calls once per step:
    # with noise, packet loss and latency, every array must be identical
    spec = preset_spec("paper-n4", [*NETWORK, *over])
    assert spec.sigma > 0 and spec.loss > 0 and spec.latency == 2
    ref, done = simulate(spec)
    assert done
    phys = _OwnLoop(EngineRun(spec))
    assert run_in_chunks(phys, spec.n_steps + 1, phys.advance, None, 0.05)
    out = phys.arrays()
    assert set(out) == set(ref)
    for key in ref:
        np.testing.assert_array_equal(out[key], ref[key], err_msg=key)
    # the robots acted (the estimator's first phase spins the load: torques only)
    assert max(np.abs(ref["forces"]).max(), np.abs(ref["torques"]).max()) > 0.1


def test_control_takes_any_state_vector_and_keeps_the_run():
    # a backend may hand over its state as a strided view, float32 or a list: control()
    # converts it to the float64 vector the compiled step takes, the run is unchanged
    spec = preset_spec("paper-n4", ["duration=0.05", 'controller.type="partial"'])
    a, b = EngineRun(spec), EngineRun(spec)
    q32 = (np.array(spec.q0) + [0.1, -0.2, 0.3, 0.4, -0.5, 0.6]).astype(np.float32)
    q = q32.astype(np.float64)  # the same values in every form below
    wide = np.zeros((6, 2))
    wide[:, 0] = q
    for k, given in enumerate([wide[:, 0], q.tolist(), q32]):
        np.testing.assert_array_equal(b.control(k, given), a.control(k, q.copy()))
    np.testing.assert_array_equal(b.log_q, a.log_q)
    np.testing.assert_array_equal(b.log_wrench, a.log_wrench)
    assert np.abs(a.log_wrench).max() > 0  # the robots acted on the given state


def test_an_interrupt_while_the_loop_loads_from_the_cache_comes_once_it_is_loaded(monkeypatch):
    # the first call of the compiled loop in a process loads its machine code from the
    # numba cache; a SIGTERM then is held until that call returns, and then stops the run
    from coopmanip.sim import loops

    real = loops.run_steps
    events: list[str] = []

    class Loading:
        """The loop as seen before its first call: nothing loaded, SIGTERM mid-load."""

        overloads: dict = {}

        def __call__(self, *args):
            events.append("loading")
            signal.raise_signal(signal.SIGTERM)
            events.append("loaded")
            real(*args)
            self.overloads = {"loaded": True}

    monkeypatch.setattr(loops, "run_steps", Loading())
    monkeypatch.setattr(loops, "loop_is_cached", lambda loop=None: True)
    spec = preset_spec("paper-n4", ["duration=3", "log.every=10"])
    run = EngineRun(spec)
    with interrupts_from_signals():
        assert not run_in_chunks(run, spec.n_steps + 1, run.advance, None, 0.05, first=500)
    assert events == ["loading", "loaded"]  # the load was not cut; one call, then stopped
    assert run.k == 500 and len(run.arrays()["t"]) > 0  # the chunk it ran is kept
