"""A generated corpus of bad scenarios: seeded mutations of the shipped presets (types,
ranges, missing and extra keys, broken TOML, bad references, shapes and graphs). Each goes
through ``coopmanip show`` and through every check a run makes before simulating: no
traceback ever, and every message is one line that names the field or the file."""

from __future__ import annotations

import copy
import math
import random

import pytest
import tomli_w

from coopmanip.cli import main
from coopmanip.errors import CoopmanipError
from coopmanip.runner import check_run
from coopmanip.scenario.loader import list_presets, load_raw, load_scenario

N_MUTANTS = 1300

WRONG_TYPES = ["text", True, [1, 2], [[1, "a"]], {"x": 1}, -1, 0, 0.5, 1e308, -1e308,
               math.nan, math.inf, -math.inf, 2**64, 2**63 - 1, "", [], 1e-300]  # fmt: skip
BAD_REFERENCES = [
    {"type": "spiral"},
    {"type": "constant"},
    {"type": "constant", "value": [0.1, 0.2]},
    {"type": "constant", "value": [0.1, "a", 0.0]},
    {"type": "sinusoid", "amplitude": [0.1, 0.1, 0.1], "frequency_hz": [-1, 0, 0]},
    {"type": "sinusoid", "amplitude": [0.1, 0.1, 0.1]},
    {"type": "table", "times": [0.0, 0.0], "values": [[0, 0, 0], [1, 1, 1]]},
    {"type": "table", "times": [0.0, 1.0], "values": [[0, 0, 0]]},
    {"type": "table", "csv": "no-such-file.csv"},
    {"type": "sum", "terms": []},
    {"type": "sum", "terms": [{"type": "constant", "value": [0, 0, math.nan]}]},
    {"type": "constant", "value": [0, 0, 0], "amplitude": [1, 1, 1]},
    "sinusoid",
]
BAD_LOADS = [
    {"shape": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]},
    {"shape": "polygon", "vertices": [[0, 0], [2, 2], [2, 0], [0, 2]]},
    {"shape": "polygon", "vertices": [[0, 0], [1, 0]]},
    {"shape": "disk", "radius": 0.0},
    {"shape": "disk"},
    {"shape": "triangle"},
    {"shape": "rectangle", "length": 4.0},
    {"shape": "rectangle", "length": 4.0, "width": 2.0, "radius": 1.0},
    {"shape": "disk", "radius": 1.0, "com": [50.0, 0.0], "inertia": -1.0},
]
BAD_GRAPHS = [
    {"kind": "grid", "rows": 3, "cols": 3},
    {"kind": "edges", "edges": [[0, 99]]},
    {"kind": "edges", "edges": [[0, 0]]},
    {"kind": "edges", "edges": [[0, 1]]},
    {"kind": "star", "center": 99},
    {"kind": "disk", "radius": 1e-6},
    {"kind": "random", "p": 0.0},
    {"kind": "line", "radius": 2.0},
    {"kind": "mesh"},
]


def _leaves(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict) and k != "reference":
            yield from _leaves(v, (*prefix, k))
        else:
            yield (*prefix, k), v


def _tables(d, prefix=()):
    yield prefix
    for k, v in d.items():
        if isinstance(v, dict) and k != "reference":
            yield from _tables(v, (*prefix, k))


def _set(d, path, value):
    for k in path[:-1]:
        d = d.setdefault(k, {})
    d[path[-1]] = value


def _delete(d, path):
    for k in path[:-1]:
        d = d[k]
    del d[path[-1]]


def _mutants(rng: random.Random):
    presets = [load_raw(p) for p in list_presets()]
    required = [("duration",), ("load", "mass"), ("team", "n"), ("load", "length")]
    kinds = ["type", "type", "type", "missing", "extra", "toml", "reference", "load", "graph",
             "base", "table"]  # fmt: skip
    while True:
        raw = copy.deepcopy(rng.choice(presets))
        raw.pop("base", None)
        kind = rng.choice(kinds)
        if kind == "type":
            path, _ = rng.choice(list(_leaves(raw)))
            if path == ("name",) or path == ("description",):
                continue
            _set(raw, path, rng.choice(WRONG_TYPES))
        elif kind == "missing":
            _delete(raw, rng.choice(required))
        elif kind == "extra":
            table = rng.choice(list(_tables(raw)))
            _set(raw, (*table, rng.choice(["colour", "kv2", "Duration", "massa"])), 1.0)
        elif kind == "reference":
            raw["reference"] = copy.deepcopy(rng.choice(BAD_REFERENCES))
        elif kind == "load":
            raw["load"] = {"mass": 50.0, **copy.deepcopy(rng.choice(BAD_LOADS))}
        elif kind == "graph":
            raw["graph"] = copy.deepcopy(rng.choice(BAD_GRAPHS))
        elif kind == "base":
            raw["base"] = rng.choice(["no-such-preset", "missing.toml", 3])
        elif kind == "table":
            raw[rng.choice(["load", "team", "controller", "log"])] = rng.choice([1, "x", [1]])
        if kind == "toml":
            text = tomli_w.dumps(raw)
            i = rng.randrange(len(text))
            text = text[:i] + rng.choice(["= =", "[", "]]", '"', "\x00", "\n[load]\n"]) + text[i:]
            yield kind, text
        else:
            try:
                yield kind, tomli_w.dumps(raw)
            except (TypeError, ValueError):  # not representable in TOML: nothing to test
                continue


@pytest.mark.slow(10)
def test_generated_bad_scenarios_are_one_line_errors(tmp_path, capsys):
    rng = random.Random(20261216)
    refused = 0
    problems: list[str] = []
    gen = _mutants(rng)
    for j in range(N_MUTANTS):
        kind, text = next(gen)
        path = tmp_path / f"m{j}.toml"
        path.write_text(text, encoding="utf-8")
        code = main(["show", str(path)])
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
        if code == 0:
            assert not lines, err
            try:  # valid for show: the run's own checks, without simulating
                check_run(load_scenario(path))
                assert not capsys.readouterr().err  # no warnings either
                continue
            except CoopmanipError as exc:
                assert not capsys.readouterr().err
                err = f"coopmanip: error: {' '.join(str(exc).split())}"
                lines = [err]
            except Exception as exc:  # noqa: BLE001 - any other exception is a bug
                problems.append(f"{kind} {path.name}: {type(exc).__name__}: {exc}")
                continue
        elif code != 2 or "Traceback" in err or len(lines) != 1:
            problems.append(f"{kind} {path.name}: exit {code}: {err[-300:]}")
            continue
        msg = lines[0]
        if not ("scenario field '" in msg or path.name in msg or "preset" in msg):
            problems.append(f"{kind} {path.name}: names no field or file: {msg}")
        refused += 1
    assert not problems, "\n".join(problems[:20])
    assert refused >= 1000
