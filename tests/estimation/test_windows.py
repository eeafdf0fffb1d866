"""The consensus windows against the graph (``estimation.windows``, ``consensus_failure``)."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.estimation import layout as E
from coopmanip.estimation import windows as W
from coopmanip.network.graph import CommGraph
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.checks import advisories
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import EngineRun


@pytest.mark.parametrize(
    ("graph", "latency"),
    [(CommGraph.line(12), 1), (CommGraph.line(30), 2), (CommGraph.ring(25), 3),
     (CommGraph.star(9), 1), (CommGraph.random_connected(20, 0.2, seed=3), 2)],
)  # fmt: skip
def test_the_compiled_iterations_equal_the_powers_of_the_lifted_matrices(
    graph, latency, monkeypatch
):
    """Two independent computations: round by round (compiled) and by matrix powers."""
    pts = np.random.default_rng(1).standard_normal((graph.n, 2))
    for rounds in (1, 7, 300):
        dense = W.consensus_residuals(graph, latency, rounds, pts)
        monkeypatch.setattr(W, "DENSE_MAX", 0)
        loop = W.consensus_residuals(graph, latency, rounds, pts)
        monkeypatch.undo()
        assert loop == pytest.approx(dense, rel=1e-9, abs=1e-13)
        assert 0.0 <= min(dense) and max(dense) <= 1.0 + 1e-12


def test_the_centroid_residual_of_a_slowest_mode_is_its_eigenvalue_to_the_power_of_the_rounds():
    """Latency 1: e(k+1) = (I - W) e(k), so an eigenvector of the Metropolis Laplacian W
    (eigenvalue mu) shrinks by exactly |1 - mu| per round."""
    g = CommGraph.line(40)
    n = g.n
    deg = np.diff(g.indptr)
    lap = np.zeros((n, n))
    for i in range(n):
        for j in g.indices[g.indptr[i] : g.indptr[i + 1]]:
            lap[i, j] = -1.0 / (1 + max(deg[i], deg[j]))
        lap[i, i] = -lap[i].sum()
    mu, vec = np.linalg.eigh(lap)
    slow = vec[:, 1]  # the slowest non-constant mode
    pts = np.column_stack([slow, np.zeros(n)])
    for rounds in (10, 500):
        c, _ = W.consensus_residuals(g, 1, rounds, pts)
        assert c == pytest.approx(abs(1 - mu[1]) ** rounds, rel=1e-8)


@pytest.mark.parametrize("latency", [1, 2])
def test_the_predicted_centroid_residual_is_what_the_estimators_own_iteration_leaves(latency):
    """The robots' own Step 2.1 (noise-free, so Step 1's edges are exact), stopped R steps
    into the centroid stage, is as far from its end value (the converged x_i = z_i^B + c,
    in frame B) as the model predicts for R - L rounds from that end value: its first
    update uses the messages of the stage's first round, L rounds later."""
    sc = load_scenario(
        "paper-n10",
        ["team.n=12", "sensors.sigma=0", "estimator.t1=12", "estimator.window=2",
         "estimator.t2=30", "estimator.t3=45", "estimator.t4=60", "duration=60",
         f"network.latency={latency}"],
    )  # fmt: skip
    spec = build_spec(sc)
    k0 = int(round(12.0 / spec.dt))

    def centred_x(steps: int) -> np.ndarray:
        run = EngineRun(spec)
        run.advance(k0 + steps)
        x = run.team.state[:, E.S_CX : E.S_CX + 2].copy()
        return x - x.mean(axis=0)

    end = centred_x(1990)  # 2,000 rounds: converged on 12 robots
    assert W.consensus_residuals(spec.graph, latency, 1990 - latency, end)[0] < 1e-6
    for steps in (20, 40):
        err = np.linalg.norm(centred_x(steps) - end) / np.linalg.norm(end)
        predicted, _ = W.consensus_residuals(spec.graph, latency, steps - latency, end)
        assert 0.1 < predicted < 0.9  # half way: the comparison means something
        assert err == pytest.approx(predicted, rel=1e-5)


def _window_advice(over: list[str]) -> list[str]:
    return [w for w in advisories(load_scenario("paper-n10", over)) if "estimator.window" in w]


def test_a_long_line_is_warned_of_naming_the_window_and_a_window_that_works():
    (msg,) = _window_advice(["team.n=120"])
    assert "too short for consensus" in msg and "line, n = 120" in msg and "graph.kind" in msg
    need = float(msg.split("estimator.window >= about ")[1].split(" s")[0])
    assert need > 5.0
    # the suggested window, with the schedule moved to make room, is not warned of
    w = need
    t1 = 40.0
    t2 = t1 + 3 * w + 30.0
    t3 = t2 + 2 * w + 30.0
    t4 = t3 + 2 * w + 30.0
    over = ["team.n=120", f"estimator.window={w}", f"estimator.t2={t2}",
            f"estimator.t3={t3}", f"estimator.t4={t4}", f"duration={t1 + 1}"]  # fmt: skip
    assert _window_advice(over) == []
    assert _window_advice([*over[:1], f"estimator.window={0.6 * w}", *over[2:]])  # short: warned


def test_what_reaches_no_consensus_window_and_the_presets_are_not_warned_of():
    assert _window_advice(["team.n=200", "duration=40"]) == []  # Step 1 only
    assert _window_advice(["team.n=200", 'controller.type="partial"']) == []
    for name in ("paper-n4", "paper-n10"):
        assert not [w for w in advisories(load_scenario(name, [])) if "consensus" in w]
    assert _window_advice(["team.n=50"]) == []  # 1.1 %: as accurate as n = 10
    assert _window_advice(["team.n=70"])  # 8 %: z_i nine times worse


SHORT = ["estimator.enabled=true", 'controller.type="robust"', "dt=0.01", "duration=2.2",
         "estimator.t1=1.0", "estimator.window=0.1", "estimator.t2=1.5", "estimator.t3=1.8",
         "estimator.t4=2.05", "network.latency=2", "sensors.sigma=0"]  # fmt: skip


def test_a_run_on_windows_too_short_fails_loudly_and_keeps_its_results(tmp_path, capsys):
    """10 rounds of latency 2 on paper-n4's line, no sensor noise: the robots finish the
    schedule and flag nothing, but the run's estimation is failed (exit 3), saying why and
    that the controller acted on those estimates; everything is saved."""
    import json

    from coopmanip.cli import main

    out = tmp_path / "run"
    assert main(["run", "paper-n4", "--out", str(out), "-q", "--no-plots",
                 *(f"--set={o}" for o in SHORT)]) == 3  # fmt: skip
    err = capsys.readouterr().err
    assert "estimation failed: estimator.window = 0.1 s (10 rounds) is too short" in err
    assert "the controller ran on these estimates" in err
    assert err.count("too short for consensus") == 1  # not also as a warning
    est = json.loads((out / "metrics.json").read_text())["estimation"]
    assert est["ok"] is False and est["control_ran"] is True
    assert "estimator.window >=" in est["reason"]
    assert (out / "trajectory.npz").is_file()
    # the same run on a complete graph of 4, latency 1, agrees within the window
    out2 = tmp_path / "run2"
    code = main(["run", "paper-n4", "--out", str(out2), "-q", "--no-plots",
                 *(f"--set={o}" for o in SHORT), '--set=graph.kind="complete"',
                 "--set=network.latency=1"])  # fmt: skip
    est2 = json.loads((out2 / "metrics.json").read_text())["estimation"]
    assert code == 0 and est2["ok"] is True and "control_ran" not in est2
