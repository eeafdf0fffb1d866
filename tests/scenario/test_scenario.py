"""Scenario validation: every bad input is a clear, one-line error naming the field."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from builders import preset_spec
from coopmanip.cli import main
from coopmanip.errors import ScenarioError
from coopmanip.scenario.build import build_spec
from coopmanip.scenario.loader import dumps, list_presets, load_scenario

BAD = [
    # (overrides, field named in the message, words in the message)
    (
        [
            'controller.type="partial"',
            'grasp.placement="explicit"',
            "team.n=3",
            "grasp.points=[[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]",
        ],
        "grasp",
        "coincide",
    ),
    (['graph.kind="edges"', "team.n=4", "graph.edges=[[0, 1], [2, 3]]"], "graph", "disconnected"),
    (['graph.kind="disk"', "graph.radius=0.1"], "graph", "disconnected"),
    (["team.n=1"], "team.n", ">= 2"),
    (["load.mass=-1"], "load.mass", "> 0"),
    (["load.mass=0"], "load.mass", "> 0"),
    (["load.mass=nan"], "load.mass", "finite"),
    (["load.inertia=0"], "load.inertia", "> 0"),
    (["load.inertia=-3.0"], "load.inertia", "> 0"),
    (["load.inertia=nan"], "load.inertia", "finite"),
    (['load.colour="red"'], "load.colour", "unknown key"),
    (["controller.gain=1"], "controller.gain", "unknown key"),
    (["bogus=1"], "bogus", "unknown key"),
    (['load.mass="heavy"'], "load.mass", "finite number"),
    (["team.n=2.5"], "team.n", "integer"),
    (["team.n=true"], "team.n", "integer"),
    (['controller.type="magic"'], "controller.type", "one of"),
    (["sensors.sigma=-0.1"], "sensors.sigma", ">= 0"),
    (["network.loss=1.0"], "network.loss", "[0, 1)"),
    (["dt=0"], "dt", "(0, 1]"),
    (["duration=0.0105"], "duration", "whole number"),
    (["load.com=[1.0]"], "load.com", "2 numbers"),
    (["reference.amplitude=[1, 2]"], "reference.amplitude", "3"),
    (["load.width=-2"], "load.width", "> 0"),
    (["load.radius=1.0"], "load.radius", "does not apply"),
]


@pytest.mark.parametrize("overrides,field,words", BAD)
def test_bad_scenarios_are_named(overrides, field, words):
    with pytest.raises(ScenarioError) as exc:
        preset_spec("paper-n10", overrides)
    msg = str(exc.value)
    assert f"'{field}'" in msg, msg
    assert words in msg, msg
    assert "\n" not in msg


@pytest.mark.parametrize("overrides,field,words", BAD)
def test_bad_scenarios_through_the_cli(overrides, field, words, tmp_path, capsys):
    args = ["run", "paper-n10", "--out", str(tmp_path / "r"), "-q"]
    for o in overrides:
        args += ["--set", o]
    code = main(args)
    err = capsys.readouterr().err
    assert code != 0
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("coopmanip: error:") and field in lines[0], err
    assert "Traceback" not in err
    assert not (tmp_path / "r" / "trajectory.npz").exists()


def test_cli_error_in_a_real_process(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper-n4"\n[load]\nmass = -5.0\n')
    p = subprocess.run(
        [sys.executable, "-m", "coopmanip.cli", "run", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0
    assert "load.mass" in p.stderr


def test_unparseable_toml_is_an_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = = 3\n")
    assert main(["show", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_missing_scenario_names_presets(capsys):
    assert main(["show", "no-such-preset"]) == 2
    err = capsys.readouterr().err
    assert "paper-n10" in err


def test_presets_listed_with_descriptions(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    for name in ("paper-n4", "paper-n10", "paper-n4-const", "paper-n10-const"):
        assert name in out
    assert set(list_presets()) >= {"paper-n4", "paper-n10"}


def test_show_is_resolved_and_round_trips(capsys):
    assert main(["show", "paper-n4-const"]) == 0
    text = capsys.readouterr().out
    raw = tomllib.loads(text)
    assert raw["team"]["n"] == 4
    assert raw["load"]["mass"] == 50.0 and raw["load"]["inertia"] == 86.91
    assert raw["controller"]["kv"] > 0 and raw["network"]["latency"] == 1
    assert raw["reference"]["type"] == "constant"
    # the resolved text is itself a valid scenario that resolves to the same thing
    again = load_scenario_from_text(text)
    assert again == load_scenario("paper-n4-const")


def load_scenario_from_text(text):
    from coopmanip.scenario.loader import resolve_table

    return resolve_table(tomllib.loads(text))


def test_paper_presets_match_the_paper():
    for name, n in (("paper-n4", 4), ("paper-n10", 10)):
        s = load_scenario(name)
        spec = build_spec(s)
        assert spec.load.mass == 50.0 and spec.load.inertia == 86.91
        assert spec.n == n and spec.graph.max_degree == 2 and len(spec.graph.edges) == n - 1
        assert spec.sigma == 0.2
        # a rectangle with contacts on its boundary and z_C != 0
        cb = spec.load.contacts_body + [0.25, 0.10]
        on_x = np.isclose(np.abs(cb[:, 0]), 2.0)
        on_y = np.isclose(np.abs(cb[:, 1]), 1.1)
        assert np.all(on_x | on_y)
        assert np.linalg.norm(spec.load.z_C_body) > 0.1


def test_dumps_is_toml():
    tomllib.loads(dumps(load_scenario("paper-n10")))


import numpy as np  # noqa: E402


def test_reference_csv_is_relative_to_the_scenario_file(tmp_path, monkeypatch):
    d = tmp_path / "exp"
    d.mkdir()
    (d / "ref.csv").write_text("t,vx,vy,omega\n0,0,0,0\n10,0.5,0,0.1\n")
    (d / "s.toml").write_text(
        'base = "paper-n4"\nduration = 1.0\n[reference]\ntype = "table"\ncsv = "ref.csv"\n'
    )
    monkeypatch.chdir(tmp_path)  # not the scenario's directory
    s = load_scenario(str(d / "s.toml"), ['controller.type="partial"'])
    assert s.reference.type == "table" and s.reference.values[1][0] == 0.5
