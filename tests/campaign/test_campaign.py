"""Campaigns: identical tables on local processes and Dask, resumption after a kill,
failed trials recorded, re-runs of exactly the trials whose scenario changed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from coopmanip.campaign.executors import LocalExecutor, SerialExecutor
from coopmanip.campaign.spec import load_campaign, parse_campaign
from coopmanip.campaign.sweep import sweep
from coopmanip.campaign.table import ResultsTable, read_table
from coopmanip.cli import main
from coopmanip.errors import CoopmanipError
from coopmanip.results import load_run
from coopmanip.runner import run_scenario
from coopmanip.scenario.loader import load_scenario, scenario_hash

#: columns that legitimately differ between two runs of the same trial
VOLATILE = ["wall_time_s", "host", "finished_at"]
#: provenance fields that differ between two runs of the same trial (when, how long, which
#: process command line); the versions, source and scenario hashes and seed must agree
VOLATILE_PROVENANCE = ("start_time", "wall_time", "command")

SMALL = """
name = "small"
base = "paper-n4"
set = ["duration=4", "controller.type=partial", "team.n=3"]
seeds = 2
[grid]
"controller.kv" = [2.0, 5.0]
sensors.sigma = [0.0, 0.1]
"""


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _stable(df: pd.DataFrame) -> pd.DataFrame:
    drop = VOLATILE + [f"provenance.{k}" for k in VOLATILE_PROVENANCE]
    df = df.drop(columns=[c for c in drop if c in df.columns])
    if "metrics_json" in df.columns:
        df = df.assign(metrics_json=[_without_volatile(text) for text in df["metrics_json"]])
    return df.sort_values("trial_id").reset_index(drop=True)


def _without_volatile(text: str) -> str:
    m = json.loads(text)
    for k in VOLATILE_PROVENANCE:
        (m.get("provenance") or {}).pop(k, None)
    return json.dumps(m, sort_keys=True)


@pytest.mark.slow(30)
def test_local_processes_and_dask_give_identical_tables(tmp_path):
    pytest.importorskip("distributed")
    from coopmanip.campaign.executors import DaskExecutor

    camp = load_campaign(_write(tmp_path / "small.toml", SMALL))
    trials = camp.trials()
    assert len(trials) == 8
    with LocalExecutor(2) as ex:
        r1 = sweep(camp, tmp_path / "local", executor=ex, quiet=True)
    with DaskExecutor("local", 2, processes=False) as ex:
        r2 = sweep(camp, tmp_path / "dask", executor=ex, quiet=True)
    assert r1.counts == r2.counts == {"ok": 8}
    a = pd.read_parquet(tmp_path / "local" / "results.parquet")
    b = pd.read_parquet(tmp_path / "dask" / "results.parquet")
    pd.testing.assert_frame_equal(_stable(a), _stable(b))
    # the rows are the trials: ids are the scenario hashes, metrics those of a direct run
    t = trials[5]
    direct = load_scenario(
        "paper-n4", [*camp.overrides, "controller.kv=5.0", "sensors.sigma=0.0", "seed=2"]
    )
    assert scenario_hash(direct, 2) == t.trial_id
    row = a.set_index("trial_id").loc[t.trial_id]
    assert (row["param.controller.kv"], row["param.sensors.sigma"], row["seed"]) == (5.0, 0.0, 2)
    m = run_scenario(direct, None, plots=False).metrics
    assert row["metric.ss_rms_error"] == m["ss_rms_error"]
    assert row["metric.ss_max_force"] == m["ss_max_force"]
    import polars as pl

    assert pl.read_parquet(tmp_path / "dask" / "results.parquet").height == 8


#: trials long enough (about 0.2 s each on a quiet machine) that a SIGTERM sent after the
#: resumed run's first row still finds trials running: with 60 s trials the resumed run
#: had finished them all within 1.8 s, and the signal found it exiting
SLOW = """
name = "slow"
base = "paper-n4"
set = ["duration=600", "controller.type=partial", "team.n=3"]
seeds = 2
[grid]
"controller.kv" = [2.0, 3.0, 4.0, 5.0]
"""


def _cli(*args: str) -> subprocess.Popen:
    code = "import sys; from coopmanip.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, *args], stderr=subprocess.PIPE)


def _wait_rows(out: Path, n: int, proc: subprocess.Popen, timeout: float = 180.0) -> int:
    """Wait until the table of ``out`` has ``n`` rows; fail if ``proc`` exits first or no
    progress is seen within ``timeout`` s (generous: a cold process start-up on 2 cores
    shared with the other test workers can take a minute)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, proc.stderr.read().decode()
        try:
            k = len(ResultsTable(out).rows())
        except (OSError, ValueError):  # a fragment renamed away while we list
            k = 0
        if k >= n:
            return k
        time.sleep(0.05)
    raise AssertionError("the campaign did not make progress")


@pytest.mark.slow(100)
def test_killed_or_terminated_campaign_resumes_and_equals_an_uninterrupted_run(tmp_path):
    psutil = pytest.importorskip("psutil")
    camp_file = _write(tmp_path / "slow.toml", SLOW)
    out = tmp_path / "stopped"
    # 1. SIGKILL the runner mid-campaign: no chance to clean up
    proc = _cli("sweep", str(camp_file), "--out", str(out), "--workers", "1", "-q")
    try:
        _wait_rows(out, 2, proc)
        first_workers = psutil.Process(proc.pid).children(recursive=True)
        proc.kill()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    # its worker dies with it; counted before it is gone, a row it was still writing
    # would pass for the resumed run's first, and the SIGTERM below would find that run
    # still starting up (exit 143 before any table exists to fold)
    _gone, alive = psutil.wait_procs(first_workers, timeout=10)
    assert not alive, alive
    killed = len(ResultsTable(out).rows())
    assert 2 <= killed < 8
    # 2. resume on 2 worker processes, SIGTERM it: exit 143, table folded, workers gone
    proc = _cli("sweep", str(camp_file), "--out", str(out), "--workers", "2", "-q")
    children = []
    try:
        _wait_rows(out, killed + 1, proc)
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 143
    finally:
        if proc.poll() is None:
            proc.kill()
    _gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, alive
    assert not list(out.glob(".*.tmp")) and not list((out / "fragments").glob("*"))
    termed = pd.read_parquet(out / "results.parquet")  # readable, compacted on the way out
    assert termed["trial_id"].is_unique and len(termed) > killed
    # 3. resume to the end: every trial exactly once, the same table as an uninterrupted run
    res = sweep(load_campaign(camp_file), out, executor=SerialExecutor(), quiet=True)
    assert res.reused == len(termed) and res.ran == 8 - len(termed)
    ref = sweep(load_campaign(camp_file), tmp_path / "ref", executor=SerialExecutor(), quiet=True)
    assert ref.ran == 8
    a = pd.read_parquet(out / "results.parquet")
    b = pd.read_parquet(tmp_path / "ref" / "results.parquet")
    assert a["trial_id"].is_unique and len(a) == 8
    pd.testing.assert_frame_equal(_stable(a), _stable(b))


RUNS = """
name = "kept"
base = "paper-n4"
set = ["duration=3", "controller.type=partial", "team.n=3"]
seeds = 3
[runs]
keep = "all"
dir = "{label}/trial-{seed_index}"
figures = "first"
animations = "first"
"""


def test_runs_table_keeps_every_run_and_draws_the_first_seeds_figures_and_animation(tmp_path):
    camp = load_campaign(_write(tmp_path / "kept.toml", RUNS))
    out = tmp_path / "out"
    res = sweep(camp, out, executor=SerialExecutor(), quiet=True)
    assert res.ran == 3
    table = read_table(out)
    assert set(table["status"]) == {"ok"} and table["run_dir"].is_unique
    first = []
    for row in table.itertuples():
        d = out / row.run_dir
        assert d.name == f"trial-{row.seed_index}"
        assert load_run(d).K > 1  # keep = "all": every trial's run directory
        pngs, movies = list(d.glob("*.png")), list(d.glob("animation.*"))
        if row.seed_index == 0:
            assert pngs and len(movies) == 1 and movies[0].stat().st_size > 1000, d
            first.append(movies[0])
        else:
            assert not pngs and not movies, d
    assert len(first) == 1
    # a first trial whose animation is missing is not finished: run again, and only it
    first[0].unlink()
    again = sweep(camp, out, executor=SerialExecutor(), quiet=True)
    assert (again.ran, again.reused) == (1, 2)
    assert first[0].is_file()


def test_a_failing_trial_is_recorded_and_the_rest_complete(tmp_path, capsys):
    camp = _write(
        tmp_path / "fail.toml",
        """
name = "fail"
base = "paper-n4"
set = ["duration=3", "controller.type=partial", "team.n=3"]
seeds = 2
[zip]
label = ["line", "disconnected", "ring"]
graph = [{kind = "line"}, {kind = "disk", radius = 0.01}, {kind = "ring"}]
""",
    )
    out = tmp_path / "out"
    assert main(["sweep", str(camp), "--out", str(out), "--workers", "1", "-q"]) == 1
    assert "2 trials failed" in capsys.readouterr().err
    df = read_table(out)
    assert len(df) == 6
    bad = df[df["label"] == "disconnected"]
    assert set(bad["status"]) == {"failed"}
    assert all("disconnected" in e and "ScenarioError" in e for e in bad["error"])
    good = df[df["label"] != "disconnected"]
    assert set(good["status"]) == {"ok"} and good["metric.ss_rms_error"].notna().all()
    assert set(df["param.graph"]) == {'{"kind":"line"}', '{"kind":"ring"}',
                                      '{"kind":"disk","radius":0.01}'}  # fmt: skip
    # summarize: failure rate per point and a statistics table
    assert main(["summarize", str(out), "-q"]) == 0
    text = (out / "SUMMARY.md").read_text()
    assert "| 1 | disconnected | 2 | 0 | 2 | 0 | 0 | 100% |" in text
    assert "## ss_rms_error" in text and (out / "summary" / "failure_rate.png").is_file()
    # a re-run skips everything, failed trials included, unless asked
    assert main(["sweep", str(camp), "--out", str(out), "--workers", "1", "-q"]) == 1
    assert read_table(out)["finished_at"].tolist() == df["finished_at"].tolist()


class _Recording(SerialExecutor):
    """Runs in this process, records which trials ran; optionally 'Ctrl-C' after k."""

    def __init__(self, stop_after: int | None = None) -> None:
        super().__init__()
        self.ran: list[str] = []
        self.stop_after = stop_after

    def run(self, fn, tasks):
        for task, outcome in super().run(fn, tasks):
            self.ran.append(task.trial_id)
            yield task, outcome
            if self.stop_after is not None and len(self.ran) >= self.stop_after:
                raise KeyboardInterrupt


def test_changing_the_base_reruns_exactly_the_changed_trials(tmp_path):
    common = 'base = "paper-n4"\nduration = 3.0\n[team]\nn = 3\n[controller]\ntype = "partial"\n'
    _write(tmp_path / "a.toml", common)
    _write(tmp_path / "b.toml", common + "kv = 3.0\n")
    camp_file = _write(
        tmp_path / "two.toml",
        'name = "two"\nbase = "a.toml"\nseeds = 3\n[zip]\nlabel = ["a", "b"]\n'
        'base = ["a.toml", "b.toml"]\n',
    )
    out = tmp_path / "out"
    first = _Recording(stop_after=4)
    res = sweep(load_campaign(camp_file), out, executor=first, quiet=True)
    assert res.interrupted and len(read_table(out)) == 4
    old = {t.trial_id: t for t in load_campaign(camp_file).trials()}
    _write(tmp_path / "b.toml", common + "kv = 4.0\n")  # changes point b only
    new = {t.trial_id: t for t in load_campaign(camp_file).trials()}
    changed = set(new) - set(old)
    assert {new[t].label for t in changed} == {"b"} and len(changed) == 3
    again = _Recording()
    res = sweep(load_campaign(camp_file), out, executor=again, quiet=True)
    expected = changed | {t for t in new if t in old and t not in first.ran}
    assert set(again.ran) == expected and len(again.ran) == len(expected)
    df = read_table(out)
    assert set(df["trial_id"]) == set(new) and len(df) == 6
    sup = read_table(out, superseded=True)  # old b rows kept aside, not mixed in
    assert set(sup["trial_id"]) <= set(old) - set(new) and len(sup) >= 1


def test_campaign_file_errors_name_the_field(tmp_path):
    base = {"name": "x", "base": "paper-n4"}
    cases = [
        ({**base, "grid": {"team.n": []}}, "grid.team.n"),
        ({**base, "zip": {"team.n": [2, 3], "sensors.sigma": [0.1]}}, "zip"),
        ({**base, "random": {"draws": 2, "network.loss": {"normal": [0, 1]}}}, "random"),
        ({**base, "seeds": 0}, "seeds"),
        ({**base, "speed": 1}, "speed"),
        ({**base, "runs": {"dir": "/abs/{seed}"}}, "runs.dir"),
        ({**base, "grid": {"team.n": [1]}}, "team.n"),
    ]
    for data, field in cases:
        with pytest.raises(CoopmanipError, match=field.replace(".", r"\.")):
            parse_campaign(data, source="c.toml").trials()


def test_random_draws_are_seeded_and_inside_their_ranges():
    data = {
        "name": "r", "base": "paper-n4", "set": ["duration=2"],
        "random": {"draws": 20, "seed": 3, "network": {"loss": {"uniform": [0.0, 0.3]}},
                   "team.n": {"integers": [2, 5]}, "controller.rho": {"loguniform": [0.1, 3]}},
    }  # fmt: skip
    a = parse_campaign(data, source="r.toml")
    b = parse_campaign(data, source="r.toml")
    assert [p.params for p in a.points] == [p.params for p in b.points]
    loss = [p.params["network.loss"] for p in a.points]
    n = [p.params["team.n"] for p in a.points]
    rho = [p.params["controller.rho"] for p in a.points]
    assert all(0 <= x <= 0.3 for x in loss) and set(n) <= {2, 3, 4, 5} and len(set(n)) > 1
    assert all(0.1 <= x <= 3 for x in rho)


def test_shipped_campaigns_expand_and_validate():
    from coopmanip.campaign.spec import list_campaigns

    names = list_campaigns()
    assert {"sec5", "sec5-quick"} <= set(names)
    for name in names:
        trials = load_campaign(name, seeds=1).trials()
        assert trials and len({t.trial_id for t in trials}) == len(trials), name


if os.name != "posix":  # pragma: no cover
    pytest.skip("signals and process groups are POSIX", allow_module_level=True)


def test_statuses_metrics_and_provenance_columns(tmp_path, monkeypatch):
    """diverged / estimation-failed come from metrics.json keys (absent = ok); provenance
    becomes columns; lists named explicitly become one column per element."""
    from coopmanip.campaign import trial as trial_mod

    metrics = {
        "ss_rms_error": 0.5, "ss_max_force_per_robot": [1.0, 2.0], "n": 2,
        "estimation": {"ok": False, "diagnosis": ["robots 0: no rotation"],
                       "mass_rel_error": {"median": 0.1, "max": 0.2}},
        "provenance": {"git": "abc", "numpy": "2.0"},
    }  # fmt: skip
    assert trial_mod.classify(metrics) == ("estimation-failed", "robots 0: no rotation")
    assert trial_mod.classify({"status": "diverged", "reason": "p_C at t = 3 s"})[0] == "diverged"
    assert trial_mod.classify({"ss_rms_error": 1.0}) == ("ok", "")
    flat = trial_mod.collect_metrics(metrics, None)
    assert flat["estimation.mass_rel_error.max"] == 0.2 and "ss_max_force_per_robot.0" not in flat
    assert not any(k.startswith("provenance") for k in flat)
    picked = trial_mod.collect_metrics(metrics, ("ss_max_force_per_robot", "missing.key"))
    assert picked == {"ss_max_force_per_robot.0": 1.0, "ss_max_force_per_robot.1": 2.0,
                      "missing.key": None}  # fmt: skip

    class _Run:
        pass

    def fake_run_scenario(scenario, out_dir, plots=False, g_hat=True):
        r = _Run()
        r.metrics = dict(metrics)
        return r

    import coopmanip.runner

    monkeypatch.setattr(coopmanip.runner, "run_scenario", fake_run_scenario)
    camp = parse_campaign({"name": "p", "base": "paper-n4", "seeds": 1}, source="p.toml")
    res = sweep(camp, tmp_path / "p", executor=SerialExecutor(), quiet=True)
    assert res.counts == {"estimation-failed": 1}
    row = read_table(tmp_path / "p").iloc[0]
    assert row["provenance.git"] == "abc" and row["status"] == "estimation-failed"
    assert row["error"] == "robots 0: no rotation" and row["version"]


def test_a_dead_worker_is_replaced_and_its_trial_reported():
    """A worker that dies (here: os._exit) breaks the pool: it is restarted, the trial is
    tried again, and after a second death reported as an exception, not a hang."""
    with LocalExecutor(1) as ex:
        (task, outcome), *rest = list(ex.run(os._exit, [3]))
        assert task == 3 and not rest
        assert isinstance(outcome, RuntimeError) and "died twice" in str(outcome)
        assert sorted(r for _, r in ex.run(abs, [-1, -2])) == [1, 2]  # usable again
