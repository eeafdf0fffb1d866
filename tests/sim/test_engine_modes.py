"""Engine modes a user relies on: pure-Python kernels, force limits, certainty equivalence,
and the loops compiled for the paths a team's robot step needs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from builders import preset_spec, simulate_preset
from coopmanip.estimation.robot import estimator_step
from coopmanip.robot import layout as L
from coopmanip.robot.step import left_out, paths_needed
from coopmanip.sim import engine, loops
from coopmanip.sim.engine import EngineRun, simulate

_SCRIPT = """
import json, sys, numpy as np
from coopmanip.scenario.loader import load_scenario
from coopmanip.scenario.build import build_spec
from coopmanip.sim.engine import simulate
over = json.loads(sys.argv[1])
a, ok = simulate(build_spec(load_scenario("paper-n4", over)))
np.savez(sys.argv[2], **{k: a[k] for k in ("v_C", "omega", "forces", "torques", "phase")})
"""

# estimator on, through Step 1 into Step 2, with noise, loss and latency: every kernel runs
_OVER = ["estimator.enabled=true", "controller.type=\"robust\"", "dt=0.01", "duration=2.2",
         "estimator.t1=1.0", "estimator.window=0.1", "estimator.t2=1.5", "estimator.t3=1.8",
         "estimator.t4=2.05", "network.loss=0.1", "network.latency=2", "log.every=1"]  # fmt: skip


def _run_without_jit(tmp_path):
    out = tmp_path / "py.npz"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(_OVER), str(out)], env=env,
                   check=True, timeout=300)  # fmt: skip
    return np.load(out)


@pytest.mark.slow(30)
def test_kernels_run_as_plain_python_with_the_same_results(tmp_path):
    # the compiled run in this process (kernels already loaded), the plain-Python one in
    # a process of its own (NUMBA_DISABLE_JIT is read when numba is imported)
    jit, _ = simulate_preset("paper-n4", _OVER)
    py = _run_without_jit(tmp_path)
    for k in ("v_C", "omega", "forces", "torques", "phase"):
        np.testing.assert_allclose(py[k], jit[k], rtol=1e-9, atol=1e-12, err_msg=k)
    assert np.abs(jit["torques"]).max() > 0  # Step 1 excitation really ran


def test_force_limit_saturates_and_is_logged():
    over = ['controller.type="partial"', "duration=3", "controller.force_limit=1.5"]
    a, _ = simulate_preset("paper-n10", over)
    fn = np.linalg.norm(a["forces"], axis=-1)
    assert fn.max() <= 1.5 + 1e-12
    assert a["saturated"].any() and not a["saturated"][-1].any()
    assert np.all(fn[a["saturated"]] > 1.5 - 1e-9)  # flagged exactly when at the limit
    free, _ = simulate_preset("paper-n10", over[:2])
    assert np.linalg.norm(free["forces"], axis=-1).max() > 1.5


def test_certainty_equivalence_partial_law_on_estimates():
    """Prop. III.1 on each robot's own estimates after the estimation phase."""
    over = ['controller.type="partial"', "estimator.enabled=true", "duration=120"]
    spec = preset_spec("paper-n4", over)
    assert not spec.oracle  # the robots get no load state from the simulator
    a, _ = simulate(spec)
    t = a["t"]
    e = np.hypot(*(a["v_C_ref"] - a["v_C"]).T)
    assert np.all(np.linalg.norm(a["forces"][(t > 98.5) & (t < 99.5)], axis=-1) == 0)
    assert np.all(np.linalg.norm(a["forces"][(t > 101) & (t < 102)], axis=-1) > 0)
    late = t > 110
    assert e[late].max() < 0.1, e[late].max()


_PARTIAL = 'controller.type="partial"'
_SENSED = 'controller.twist_source="sensors"'


def test_the_loop_holds_the_paths_the_teams_robots_need():
    cases = {
        (_PARTIAL,): (False, False, False),
        (_PARTIAL, _SENSED): (False, True, False),
        ("estimator.enabled=false",): (False, False, True),
        ("estimator.enabled=false", _SENSED): (False, True, True),
        (): (True, True, True),
    }
    for over, want in cases.items():
        assert paths_needed(preset_spec("paper-n4", over).cfg) == want, over
    cfg = preset_spec("paper-n4", [_PARTIAL]).cfg.copy()
    cfg[2, L.C_CONTROLLER] = L.CTRL_ROBUST  # one robot on the robust law is enough
    assert paths_needed(cfg) == (False, False, True)
    cfg[1, L.C_ESTIMATOR] = 1.0
    assert paths_needed(cfg) == (True, True, True)
    # a loop without the estimator is compiled without inlining (or compiling) its step
    assert left_out((False, True, True)) == (estimator_step,) and left_out((True,) * 3) == ()
    # three loops at most (each a cold compilation of its own): every path; none (the
    # partial law of Sec. III); the sensed twist and the robust law
    both = loops.loop_for((False, True, True))
    assert loops.loop_for((False, True, False)) is both is loops.loop_for((False, False, True))
    assert loops.loop_for((False, False, False)) is not both
    assert loops.loop_for((True, False, False)) is loops.run_steps is loops.loop_for((True,) * 3)


@pytest.mark.parametrize("over", [(_PARTIAL,), (_PARTIAL, _SENSED), ("estimator.enabled=false",)])
def test_a_loop_without_some_paths_gives_the_results_of_the_loop_with_all(monkeypatch, over):
    # the loops differ only in the code left out of them: every logged value is the same
    spec = preset_spec("paper-n4", [*over, "duration=3", "log.every=1"])
    lean, _ = simulate(spec)
    monkeypatch.setattr(engine, "paths_needed", lambda cfg: (True, True, True))
    full, _ = simulate(spec)
    assert set(lean) == set(full)
    for k, v in lean.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(v, full[k], err_msg=k)


def test_the_loop_follows_records_changed_between_calls(monkeypatch):
    # a caller switches the team to the robust law mid-run: the next call takes a loop
    # with that path (the records are read at each call, not once per run)
    spec = preset_spec("paper-n4", [_PARTIAL, "duration=2", "log.every=1"])

    def run(switch: bool) -> dict:
        r = EngineRun(spec)
        r.advance(1000)
        if switch:
            r.cfg[:, L.C_CONTROLLER] = L.CTRL_ROBUST
        r.advance(spec.n_steps + 1)
        return r.arrays()

    switched, kept = run(True), run(False)
    assert not np.array_equal(switched["forces"], kept["forces"])  # the switch took effect
    monkeypatch.setattr(engine, "paths_needed", lambda cfg: (True, True, True))
    np.testing.assert_array_equal(switched["forces"], run(True)["forces"])
