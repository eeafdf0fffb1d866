"""Decentralization is structural: a robot's output depends only on its own records and
its neighbours' messages. Checked by perturbing everything a robot must not see."""

from __future__ import annotations

import numpy as np

from builders import preset_spec
from coopmanip.network.graph import CommGraph
from coopmanip.network.rounds import deliver
from coopmanip.robot import layout as L
from coopmanip.robot.step import robot_step, team_step
from coopmanip.sim.engine import EngineRun


def _setup(twist_source="sensors", n=6):
    over = [
        'controller.type="partial"',
        f"team.n={n}",
        f"controller.twist_source={twist_source!r}".replace("'", '"'),
        "duration=0.05",
    ]
    run = EngineRun(preset_spec("paper-n10", over))
    run.advance(10)  # some history in states, inboxes and messages
    return run


def _step_all(run):
    wrench = np.zeros_like(run.wrench)
    out = np.zeros_like(run.scratch)
    state = run.state.copy()
    team_step(0.01, run.task, run.cfg, state, run.meas, run.inbox, run.n_in, wrench, out)
    return wrench, out, state


def test_non_neighbour_state_and_measurement_do_not_reach_a_robot():
    run = _setup()
    g = run.spec.graph
    i = 0
    non_nbrs = [j for j in range(g.n) if j != i and j not in set(g.neighbors(i))]
    assert non_nbrs
    w0, m0, s0 = _step_all(run)
    rng = np.random.default_rng(3)
    for j in non_nbrs:
        run.state[j] += rng.normal(size=run.state.shape[1])
        run.meas[j] += rng.normal(size=run.meas.shape[1])
        run.cfg[j, L.C_KV] *= 3.0
    w1, m1, s1 = _step_all(run)
    np.testing.assert_array_equal(w1[i], w0[i])
    np.testing.assert_array_equal(m1[i], m0[i])
    np.testing.assert_array_equal(s1[i], s0[i])
    # ... while the perturbed robots' own outputs did change (the test can fail)
    assert any(not np.array_equal(w1[j], w0[j]) for j in non_nbrs)


def test_a_neighbour_reaches_a_robot_only_through_its_message():
    run = _setup()
    g = run.spec.graph
    i = 0
    j = int(g.neighbors(i)[0])
    w0, _, _ = _step_all(run)
    run.meas[j, L.M_VX] += 1.0  # neighbour's new measurement: not yet sent
    w1, _, _ = _step_all(run)
    np.testing.assert_array_equal(w1[i], w0[i])
    # after a round, its message carries the change and robot i's twist estimate moves
    run.hist[0] = 0.0
    team_step(
        0.01,
        run.task,
        run.cfg,
        run.state.copy(),
        run.meas,
        run.inbox,
        run.n_in,
        np.zeros_like(run.wrench),
        run.hist[0],
    )
    deliver(1, run.hist[:1], 1, run.indptr, run.indices, run.inbox, 0.0, np.ones(len(run.indices)))
    w2, _, _ = _step_all(run)
    assert not np.array_equal(w2[i], w0[i])


def test_robot_step_signature_is_local():
    """robot_step receives exactly one robot's records (no team arrays)."""
    import inspect

    params = list(inspect.signature(robot_step.py_func).parameters)
    assert params == ["t", "task", "cfg", "state", "meas", "inbox", "n_in", "wrench", "msg"]


def test_deliver_respects_graph():
    g = CommGraph.line(4)
    w = 3
    hist = np.zeros((1, 4, w))
    hist[0, :, 0] = [10, 11, 12, 13]
    inbox = np.zeros((4, g.max_degree, w))
    deliver(1, hist, 1, g.indptr, g.indices, inbox, 0.0, np.ones(len(g.indices)))
    assert inbox[0, 0, 0] == 11 and inbox[0, 1, 0] == 0  # robot 0 hears only robot 1
    assert sorted(inbox[1, :, 0]) == [10, 12]
    assert inbox[3, 0, 0] == 12
