"""Provenance: every field in metrics.json, printed by ``show DIR``; the source hash
follows the sources."""

from __future__ import annotations

import datetime
import json
import shutil
from importlib.metadata import version
from pathlib import Path

import pytest

import coopmanip
from coopmanip.cli import main
from coopmanip.provenance import FIELDS, source_hash
from coopmanip.results import METRICS_FILE
from coopmanip.runner import run_scenario
from coopmanip.scenario.loader import load_scenario, scenario_hash


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("prov") / "run"
    scenario = load_scenario("paper-n4", ["duration=0.5", "seed=7"])
    before = datetime.datetime.now(datetime.UTC)
    run_scenario(scenario, d, plots=False)
    after = datetime.datetime.now(datetime.UTC)
    return d, scenario, before, after


def test_metrics_json_carries_every_field(run_dir):
    import numba
    import numpy

    d, scenario, before, after = run_dir
    prov = json.loads((d / METRICS_FILE).read_text())["provenance"]
    assert list(prov) == list(FIELDS)
    assert all(prov[k] is not None for k in FIELDS), prov  # mujoco is a test dependency
    assert prov["numpy"] == numpy.__version__ and prov["numba"] == numba.__version__
    assert prov["package_version"] == version("coopmanip")
    assert prov["seed"] == 7
    assert prov["scenario_hash"] == scenario_hash(scenario, 7)
    assert prov["source_hash"] == source_hash()
    start = datetime.datetime.fromisoformat(prov["start_time"])
    assert before <= start <= after
    assert 0 < prov["wall_time"] <= (after - before).total_seconds()
    assert isinstance(prov["command"], str)


def test_show_dir_prints_the_provenance(run_dir, capsys):
    d, *_ = run_dir
    prov = json.loads((d / METRICS_FILE).read_text())["provenance"]
    assert main(["show", str(d)]) == 0
    out = capsys.readouterr().out
    for k in FIELDS:
        assert f"# {k}" in out
    assert prov["scenario_hash"] in out and prov["source_hash"] in out
    assert "[team]" in out  # followed by the run's scenario


def test_changed_source_changes_the_hash(tmp_path):
    src = Path(coopmanip.__file__).parent
    copy = tmp_path / "coopmanip"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert source_hash(copy) == source_hash()  # the hash is of the sources, not the place
    target = copy / "model" / "load.py"
    target.write_text(target.read_text() + "\n# edited\n")
    edited = source_hash(copy)
    assert edited != source_hash()
    (copy / "model" / "load.py").rename(copy / "model" / "load2.py")  # a rename counts too
    assert source_hash(copy) not in (edited, source_hash())
