"""Message rounds in the engine: a message sent in round r is what its receivers hold in
round r + latency, never a newer one, whatever the order the robots step in (each robot
receives just before it steps, and the round's outboxes go to a slot no delivery reads)."""

from __future__ import annotations

import numpy as np
import pytest

from builders import preset_spec
from coopmanip.estimation import layout as E
from coopmanip.network.rounds import history_depth
from coopmanip.robot import layout as L
from coopmanip.sim.engine import EngineRun


@pytest.mark.parametrize("latency", [1, 2, 3])
def test_every_inbox_holds_the_messages_of_latency_rounds_ago(latency, monkeypatch):
    monkeypatch.setenv("COOPMANIP_TEAM_THREADS", "1")
    spec = preset_spec("paper-n4", ["duration=0.05", f"network.latency={latency}"])
    run = EngineRun(spec)
    assert run.hist.shape[0] == history_depth(latency) == latency + 1
    n_in = run.n_in
    for k in range(spec.n_steps):
        run.advance(k + 1)
        got = np.concatenate([run.inbox[i, : n_in[i], E.MSG_STAMP] for i in range(spec.n)])
        valid = np.concatenate([run.inbox[i, : n_in[i], L.MSG_VALID] for i in range(spec.n)])
        if k < latency:  # nothing delivered yet
            assert not valid.any()
        else:  # every neighbour's message of step k - latency, from every sender
            np.testing.assert_array_equal(got, np.full(got.shape, k - latency), err_msg=str(k))
            ids = np.concatenate([run.inbox[i, : n_in[i], L.MSG_ID] for i in range(spec.n)])
            np.testing.assert_array_equal(ids, run.indices)
    run.close_draws()
