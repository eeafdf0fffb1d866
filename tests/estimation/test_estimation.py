"""The decentralized estimator (Sec. IV-A): exactness, decentralization, loss, diagnosis.

Truth is the simulated load itself; the robots see only their own measurements and
their neighbours' messages.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.cli import main
from coopmanip.estimation import layout as E
from coopmanip.network.rounds import deliver
from coopmanip.robot import layout as L
from coopmanip.robot.step import team_step
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import load_scenario
from coopmanip.sim.engine import EngineRun, simulate
from coopmanip.sim.reference import eval_reference
from coopmanip.sim.sensors import sense

SHORT = [
    "estimator.enabled=true",
    "estimator.t1=20",
    "estimator.window=1",
    "estimator.t2=33",
    "estimator.t3=46",
    "estimator.t4=58",
    "duration=58.5",
    'controller.type="none"',
    "log.every=500",
]


def _random_case(n: int, graph: str, seed: int) -> list[str]:
    """A random rectangle load, CoM, grasp and mass properties, with matching excitation."""
    rng = np.random.default_rng(seed)
    length, width = rng.uniform(2.0, 5.0), rng.uniform(1.0, 3.0)
    m = rng.uniform(20.0, 80.0)
    J = m * (length**2 + width**2) / 12 * rng.uniform(0.8, 1.3)
    com = [rng.uniform(-0.3, 0.3) * length, rng.uniform(-0.3, 0.3) * width]
    S_guess = n * (length**2 + width**2) / 8
    over = [
        f"team.n={n}", f"load.length={length}", f"load.width={width}", f"load.mass={m}",
        f"load.inertia={J}", f"load.com=[{com[0]}, {com[1]}]",
        f"grasp.start={rng.uniform(0, 1)}", f"graph.kind=\"{graph}\"", "sensors.sigma=0.0",
        f"estimator.torque={2.0 * 2 * np.pi * J / (n * 20.0**2)}",
        f"estimator.kz={0.05 * J / S_guess}", f"estimator.fbar={0.3 * m / n}",
        f"seed={seed}",
    ]  # fmt: skip
    if graph == "random":
        over += ["graph.p=0.5", f"graph.seed={seed}"]
    return over


def _errors(a: dict) -> dict[str, float]:
    K = -1
    m, J = float(a["mass"]), float(a["inertia"])
    scale = np.abs(a["z_i"][K]).max()
    return {
        "m": np.abs(a["m_hat"][K] - m).max() / m,
        "J": np.abs(a["J_hat"][K] - J).max() / J,
        "z_i": np.linalg.norm(a["z_i_hat"][K] - a["z_i"][K], axis=-1).max() / scale,
        "z_C": np.linalg.norm(a["z_C_hat"][K] - a["z_C"][K], axis=-1).max() / scale,
        "v_C": np.linalg.norm(a["v_C_hat"][K] - a["v_C"][K], axis=-1).max()
        / np.abs(a["v_C"]).max(),
        "omega": np.abs(a["omega_hat"][K] - a["omega"][K]).max() / np.abs(a["omega"]).max(),
    }


CASES = [(n, g) for n in (2, 3, 4, 10) for g in ("line", "ring", "star", "random")
         if not (g == "ring" and n == 2)]  # fmt: skip


@pytest.mark.parametrize("n,graph", CASES)
def test_noise_free_estimates_converge_to_truth(n, graph):
    a, ok = simulate(build_spec(load_scenario("paper-n10", SHORT + _random_case(n, graph, n))))
    assert ok
    assert np.all(a["phase"][-1] == 4) and np.all(a["est_diag"][-1] == 0)
    err = _errors(a)
    # v_C_hat is the velocity at the last pair time (one round old): compare to 1e-5
    bad = {k: v for k, v in err.items() if v > (1e-5 if k == "v_C" else 1e-6)}
    assert not bad, err


def test_estimates_are_nan_until_estimated_then_phases_advance():
    a, _ = simulate(build_spec(load_scenario("paper-n10", SHORT + _random_case(4, "line", 1))))
    t = a["t"]
    early = t < 20
    assert np.all(np.isnan(a["m_hat"][early])) and np.all(np.isnan(a["J_hat"][early]))
    assert np.all(a["phase"][early] == 0)
    ph = a["phase"].min(axis=1)
    assert np.all(np.diff(ph) >= 0) and ph[-1] == 4


def _python_loop(spec, k_end, perturb=None):
    """The engine's loop written out in Python, with an optional perturbation.

    ``perturb = (k0, j, kind)``: at step ``k0`` add 0.5 m/s to robot ``j``'s measurement
    (``kind == "meas"``) or 0.5 m to its centroid iterate (``kind == "state"``).
    """
    from coopmanip.model.load import load_step

    run = EngineRun(spec)
    states = []
    for k in range(k_end):
        t = spec.t0 + k * spec.dt
        sense(
            run.q,
            run.contacts_body,
            run.meas,
            True,
            spec.sigma,
            np.zeros((spec.n, 2)),
            False,
            run.sensors.anchors,
        )
        if perturb is not None and k == perturb[0]:
            if perturb[2] == "meas":
                run.meas[perturb[1], L.M_VX] += 0.5
            else:
                run.state[perturb[1], E.S_CX] += 0.5
        eval_reference(run.ref_terms, run.ref_tt, run.ref_tx, t, run.task, run.ref_anchors)
        deliver(
            k,
            run.hist,
            spec.latency,
            run.indptr,
            run.indices,
            run.inbox,
            0.0,
            np.ones(len(run.indices)),
        )
        out = run.hist[k % run.hist.shape[0]]
        team_step(t, run.task, run.cfg, run.state, run.meas, run.inbox, run.n_in, run.wrench, out)
        states.append(run.state.copy())
        load_step(
            run.q,
            run.contacts_body,
            run.wrench,
            spec.load.mass,
            spec.load.inertia,
            spec.dt,
            spec.substeps,
            run.load_anchors,
        )
    return np.array(states)


def _first_changes(spec, k0, j, kind, span=12):
    base = _python_loop(spec, k0 + span)
    pert = _python_loop(spec, k0 + span, perturb=(k0, j, kind))
    out = []
    for i in range(spec.n):
        same = [np.array_equal(base[k, i], pert[k, i], equal_nan=True)
                for k in range(k0, k0 + span)]  # fmt: skip
        out.append(same.index(False) if False in same else None)
    return out


def test_a_sensor_change_reaches_a_robot_no_sooner_than_its_graph_distance():
    over = SHORT + _random_case(6, "line", 3) + ["dt=0.01", "duration=25"]
    spec = build_spec(load_scenario("paper-n10", over))
    dist = spec.graph.distances()[:, 5]
    first = _first_changes(spec, 300, 5, "meas")  # during Step 1 (no force uses it)
    for i in range(6):
        assert first[i] is None or first[i] >= dist[i], (i, dist[i], first)
    assert first[5] == 0 and first[4] == 1  # not vacuous: it does reach the neighbour


def test_information_travels_exactly_one_hop_per_round():
    over = SHORT + _random_case(6, "line", 3) + ["dt=0.01", "duration=25"]
    spec = build_spec(load_scenario("paper-n10", over))
    k0 = int(20.3 / 0.01)  # inside the centroid iterations of Step 2.1
    first = _first_changes(spec, k0, 5, "state")
    assert first == [int(d) for d in spec.graph.distances()[:, 5]]


def _final_errors(extra, seed):
    """Median errors of m, J, z_C, z_i over paper-n10's robots at the end of the short
    schedule (sensor noise on, as in the preset)."""
    over = [*SHORT, "log.every=1000", f"seed={seed}", *extra]
    a, _ = simulate(build_spec(load_scenario("paper-n10", over)))
    assert np.all(a["phase"][-1] == 4)
    K = -1
    m, J = float(a["mass"]), float(a["inertia"])
    return np.array(
        [
            np.median(np.abs(a["m_hat"][K] - m) / m),
            np.median(np.abs(a["J_hat"][K] - J) / J),
            np.median(np.linalg.norm(a["z_C_hat"][K] - a["z_C"][K], axis=-1)),
            np.median(np.linalg.norm(a["z_i_hat"][K] - a["z_i"][K], axis=-1)),
        ]
    )


@pytest.mark.slow(10)
def test_packet_loss_and_latency_within_twice_the_loss_free_errors():
    # same noise seeds with and without loss; on the short schedule the medians over
    # these 6 seeds differ by at most 1.3x
    seeds = range(6)
    free = np.median([_final_errors([], s) for s in seeds], axis=0)
    lossy = np.median([_final_errors(["network.loss=0.1", "network.latency=2"], s)
                       for s in seeds], axis=0)  # fmt: skip
    assert np.all(lossy <= 2.0 * free), (free, lossy)


def test_noise_free_exact_under_loss_and_latency():
    over = SHORT + _random_case(5, "ring", 11) + ["network.loss=0.1", "network.latency=3"]
    a, _ = simulate(build_spec(load_scenario("paper-n10", over)))
    err = _errors(a)
    # a lost sample widens one trapezoid step of Step 1's integral: O(h^2) with h = 2 dt
    assert max(v for k, v in err.items() if k != "v_C") < 1e-5, err


def test_no_rotation_is_diagnosed_not_nan(tmp_path, capsys):
    out = tmp_path / "r"
    sets = [x for o in [*SHORT, "estimator.torque=0.0", "controller.type=\"robust\"",
                        "duration=62"] for x in ("--set", o)]  # fmt: skip
    code = main(["run", "paper-n4", "--out", str(out), "--no-plots", *sets])
    assert code == 3  # EXIT_ESTIMATION_FAILED
    cap = capsys.readouterr()
    assert "Step 1 (edge vectors z_ij) ended without enough signal" in cap.err
    # no edge was fitted: no predicted error is printed as if there were one
    assert "vector: not obtained by 4 of 4 robots; needed <= 0.1)" in cap.err
    assert "coincide" not in cap.err  # the cause is named, not another one
    assert "reaching time" not in cap.out + cap.err
    import json

    m = json.loads((out / "metrics.json").read_text())
    assert m["estimation"]["ok"] is False and m["estimation"]["reason"].startswith("Step 1")
    diag = m["estimation"]["diagnosis"]
    assert len(diag) == 1 and "Step 1" in diag[0]  # later steps are not blamed
    from coopmanip import load_run

    run = load_run(out)
    assert np.all(np.isfinite(run.forces))  # the controller never started on garbage
    # from the failed step (Step 1 is checked at t1 = 20 s) the schedule's excitation
    # stops: Steps 2-4 would spin and push the load from t = 22 s
    after = run.t > 20.1
    assert np.all(run.forces[after] == 0.0) and np.all(run.torques[after] == 0.0)
    assert np.all(np.abs(run.omega[after]) < 1e-12)  # nothing turned the load
    # the robots cannot tell too weak from too fast a spin; the simulation's truth can, and
    # the reason says so when the load turned more than 0.1 rad per control step
    from dataclasses import replace

    from coopmanip.estimation.verdict import estimation_status

    assert "too fast for the fit" not in estimation_status(run)[1]
    fast = np.where(run.t < 20.0, 150.0, 0.0)  # rad/s: 0.15 rad per step at dt = 1 ms
    ok, reason = estimation_status(replace(run, omega=fast))
    assert ok is False and "at up to 150 rad/s (0.15 rad per control step)" in reason
    gain = float(np.median(run.extras["est_gain"][-1]))
    assert f"the probe's excitation gain: {gain:.3g})" in reason  # (what gain_max bounds)
    assert "too fast" not in estimation_status(replace(run, omega=fast / 2))[1]


def test_coincident_contacts_are_diagnosed(tmp_path, capsys):
    out = tmp_path / "r"
    pts = "[[0.5, 0.5], [0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]"
    sets = [x for o in [*SHORT, "grasp.placement=\"explicit\"", f"grasp.points={pts}"]
            for x in ("--set", o)]  # fmt: skip
    code = main(["run", "paper-n4", "--out", str(out), "-q", "--no-plots", *sets])
    assert code == 3
    err = capsys.readouterr().err
    # coincident contacts have no relative velocity: Step 1 sees no signal on any edge
    assert "Step 1" in err and "without enough signal" in err
    import json

    m = json.loads((out / "metrics.json").read_text())
    assert m["estimation"]["diagnosis"] and m["estimation"]["ok"] is False


def test_estimator_limits_are_checked():
    from coopmanip.errors import ScenarioError

    with pytest.raises(ScenarioError, match="network.latency"):
        build_spec(load_scenario("paper-n10", ["estimator.enabled=true", "network.latency=9"]))
    with pytest.raises(ScenarioError, match="estimator.t2"):
        build_spec(load_scenario("paper-n10", ["estimator.enabled=true", "estimator.t2=41"]))
    with pytest.raises(ScenarioError, match="max degree"):
        build_spec(load_scenario("paper-n10", ["estimator.enabled=true", "team.n=12",
                                               "graph.kind=\"complete\""]))  # fmt: skip
    assert E.DMAX == 10


def _default_schedule(over: list[str]) -> dict:
    """Estimation only, at the default schedule (0-145 s), of a preset with overrides."""
    a, _ = simulate(build_spec(load_scenario("paper-n10", [
        "estimator.enabled=true", 'controller.type="none"', "duration=145.5",
        "log.every=500", *over])))  # fmt: skip
    return a


@pytest.mark.parametrize(
    "mass,inertia,adapt", [(500.0, 869.1, "up"), (5.0, 8.691, "down")], ids=["500kg", "5kg"]
)
def test_load_unlike_the_presets_adapts_its_excitation_and_estimates(mass, inertia, adapt):
    # 10x and 1/10x the preset's m and J: the preset excitation turns the load 10x too
    # little (Step 1 then lacks signal) or 10x too fast; the team must agree on a new gain
    a = _default_schedule([f"load.mass={mass}", f"load.inertia={inertia}"])
    assert np.all(a["phase"][-1] == 4) and np.all(a["est_diag"][-1] == 0)
    g = a["est_gain"][-1]
    assert np.all(g == g[0])  # one schedule for the whole team (agreed through messages)
    assert (g[0] > 2.0) if adapt == "up" else (g[0] < 0.5)
    K = -1
    assert np.max(np.abs(a["m_hat"][K] - mass) / mass) < 0.01
    assert np.max(np.abs(a["J_hat"][K] - inertia) / inertia) < 0.015
    assert np.median(np.linalg.norm(a["z_i_hat"][K] - a["z_i"][K], axis=-1)) < 0.05
    assert np.max(np.linalg.norm(a["z_C_hat"][K] - a["z_C"][K], axis=-1)) < 0.03


def test_short_schedule_fails_loudly_naming_the_step(tmp_path, capsys):
    out = tmp_path / "r"
    sets = [x for o in ["estimator.t1=5", "estimator.t2=9", "estimator.t3=12", "estimator.t4=15",
                        "estimator.window=1", "duration=18", "log.every=100"]
            for x in ("--set", o)]  # fmt: skip
    code = main(["run", "paper-n10", "--out", str(out), "--no-plots", *sets])
    cap = capsys.readouterr()
    assert code == 3
    assert "estimation failed: Step 1 (edge vectors z_ij) ended without enough signal" in cap.err
    assert "needed <= 0.1" in cap.err  # how much signal it saw versus how much it needed
    assert "reaching time" not in cap.out + cap.err and "convergence time" not in cap.out
    import json

    m = json.loads((out / "metrics.json").read_text())
    assert m["estimation"]["ok"] is False and "Step 1" in m["estimation"]["reason"]
    from coopmanip import load_run

    run = load_run(out)
    assert np.all(run.forces[run.t >= 15.0] == 0.0)  # control never started
    assert np.all(np.isnan(run.m_hat[-1])) and np.all(np.isnan(run.J_hat[-1]))  # no estimate
    # the reason names the sensor noise that would meet the check (both parts of the
    # predicted error scale with sigma), and a run at that noise gets past Step 1
    import re

    reason = m["estimation"]["reason"]
    got = re.search(r"predicted relative error of the weakest edge vector: ([0-9.]+)", reason)
    fix = re.search(r"sensors\.sigma <= about ([0-9.]+) m/s \(now 0\.2\)", reason)
    assert got and fix, reason
    assert float(fix.group(1)) == pytest.approx(0.9 * 0.2 * 0.1 / float(got.group(1)), rel=0.02)
    main(["run", "paper-n10", "--out", str(tmp_path / "quieter"), "-q", "--no-plots",
                 *sets, "--set", f"sensors.sigma={fix.group(1)}"])  # fmt: skip
    reason = json.loads((tmp_path / "quieter" / "metrics.json").read_text())["estimation"]["reason"]
    assert "Step 1" not in reason and "sensors.sigma" not in reason, reason


def test_a_load_spun_faster_than_the_robots_sample_it_fails_its_estimation(tmp_path, capsys):
    """A 3.6 x 2.4 cm load at paper-n4's excitation spins at 84,000 rad/s before the
    probe's brake. With quiet sensors every step passes the robots' own checks, and their
    J is off by about half. The simulation's truth marks the estimation failed, and the CLI
    says that the controller ran on these estimates (exit 3)."""
    out = tmp_path / "tiny"
    sets = [x for o in ["load.length=0.036", "load.width=0.024", "load.com=[0.00225, 0.0009]",
                        "load.mass=0.5", "load.inertia=7.84e-5", "sensors.sigma=0.02",
                        "log.every=100"]
            for x in ("--set", o)]  # fmt: skip
    code = main(["run", "paper-n4", "--out", str(out), "-q", "--no-plots", *sets])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "estimation failed: the simulated load spun at up to" in err
    assert "the controller ran on these estimates" in err
    import json

    est = json.loads((out / "metrics.json").read_text())["estimation"]
    assert est["ok"] is False and est["control_ran"] is True  # (no step flagged the spin)
    from coopmanip import load_run

    run = load_run(out)
    assert np.all(run.phase[-1] == 4)  # (every robot finished its schedule)
    assert np.abs(run.omega).max() * run.dt > 0.1


def test_high_noise_degrades_gracefully():
    # sigma = 0.5 m/s (2.5x the paper's): the probe raises the excitation instead of
    # letting the edge fit drown (median z_i error was 0.5 m with the preset excitation)
    a = _default_schedule(["sensors.sigma=0.5"])
    assert np.all(a["phase"][-1] == 4) and np.all(a["est_diag"][-1] == 0)
    assert a["est_gain"][-1, 0] > 1.5
    assert np.median(np.linalg.norm(a["z_i_hat"][-1] - a["z_i"][-1], axis=-1)) < 0.2
    assert np.max(np.abs(a["m_hat"][-1] - 50.0) / 50.0) < 0.01


def test_step4_holds_a_steady_rotation_away_from_the_force():
    # 100x the preset's m and J: the team raises its excitation 60x; without the hold the
    # load's rotation followed the rotating common force (0.19 -> 0.83 rad/s, towards
    # nu_f = 0.63 rad/s) and turned z_C_hat's error with the regressor: m error std 0.33 %
    # over seeds, 4x the bound; with it the rate is steady at HOLD_OMEGA nu_f
    from coopmanip.estimation.mass import HOLD_OMEGA

    a = _default_schedule(["load.mass=5000", "load.inertia=8691", "log.every=100"])
    assert np.all(a["est_diag"][-1] == 0) and a["est_gain"][-1, 0] > 10.0
    nu_f = load_scenario("paper-n10").estimator.nuf
    t, w = a["t"], a["omega"]
    window = (t >= 115.0) & (t < 140.0)  # Step 4's regression window
    assert np.max(w[window]) < nu_f - 0.4  # never near the lock at nu_f
    late = (t >= 135.0) & (t < 140.0)  # the torque limit makes the approach slow
    assert np.max(np.abs(w[late] - HOLD_OMEGA * nu_f)) < 0.02
    assert np.max(np.abs(a["m_hat"][-1] - 5000.0) / 5000.0) < 0.004
    assert np.max(np.abs(a["J_hat"][-1] - 8691.0) / 8691.0) < 0.015


def test_a_quiet_sensor_never_weakens_the_excitation():
    # sigma = 0.02 m/s (10x quieter than the paper): the probe used to scale the excitation
    # down to 10x Step 1's need (gain 0.13), leaving Step 3 with too little force:
    # z_C_hat was 10 cm off with no diagnosis; a heavy load failed Step 1 (gain 8, too
    # short an arc). Less noise must give better estimates, not worse.
    a = _default_schedule(["sensors.sigma=0.02"])
    assert np.all(a["est_diag"][-1] == 0) and np.all(a["est_gain"][-1] == 1.0)
    assert np.max(np.linalg.norm(a["z_C_hat"][-1] - a["z_C"][-1], axis=-1)) < 0.003
    assert np.max(np.abs(a["m_hat"][-1] - 50.0) / 50.0) < 0.001
    h = _default_schedule(["sensors.sigma=0.02", "load.mass=5000", "load.inertia=8691"])
    assert np.all(h["est_diag"][-1] == 0) and h["est_gain"][-1, 0] > 10.0
    assert np.max(np.abs(h["m_hat"][-1] - 5000.0) / 5000.0) < 0.002


def test_a_heavy_load_on_a_light_inertia_raises_step4s_force():
    # m 100x the preset, J as the preset: Step 1's rotation needs no more excitation, so
    # Step 4's common force moved 5,000 kg too little and the run failed in Step 4
    # (DIAG_M_DEGENERATE); Step 4's own probe now raises the force before the fit
    a = _default_schedule(["load.mass=5000"])
    assert np.all(a["est_diag"][-1] == 0) and np.all(a["est_gain"][-1] == 1.0)
    assert np.max(np.abs(a["m_hat"][-1] - 5000.0) / 5000.0) < 0.005
    f = np.linalg.norm(a["forces"], axis=-1)
    t = a["t"]
    assert f[(t > 130.0) & (t < 139.0)].max() > 10.0 * f[(t > 116.0) & (t < 120.0)].max()
