"""The typed scenario: one validation path, immutable objects, the same identity as before,
the JSON Schema, and the error family the CLI relies on."""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import pkgutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

import coopmanip
from coopmanip.cli import main
from coopmanip.errors import CoopmanipError, ScenarioError
from coopmanip.scenario.loader import (
    apply_overrides,
    dumps,
    list_presets,
    load_raw,
    load_scenario,
    resolve_table,
    scenario_hash,
)
from coopmanip.scenario.models import Scenario
from coopmanip.scenario.schema import json_schema

PKG = Path(coopmanip.__file__).parent

# scenario_hash values of main before the typed scenario (campaign tables and trial
# resumption key on them): (preset, overrides, hash with seed 7, hash without seed)
GOLDEN = [
    ("paper-n4", [], "dd39fb2f01465abf", "ebea25310444709e"),
    ("paper-n10", [], "5cb654272e3b2b87", "7d373f4038166473"),
    ("paper-n4-const", [], "fd62f3fc7d6bfb31", "acbb55b73fed3a51"),
    ("paper-n10-const", [], "4369c20836a52399", "1eeeb8608889b030"),
    ("paper-n4", ['load.shape="disk"', "load.radius=1.5"], "76407ba8cc66c477", "0452b71e201ab6f8"),
    ("paper-n4", ['graph.kind="ring"'], "fe065c226f912651", "0a754cec0324f777"),
    (
        "paper-n4",
        ['controller.type="robust"', "sensors.sigma=0.05"],
        "1a1cd0dc8f2278b6",
        "ec7e222e9737b781",
    ),
    (
        "paper-n10",
        ['reference.type="constant"', "reference.value=[0.1, 0.0, 0.02]"],
        "f5c3574440675ba9",
        "40dfe244871f0104",
    ),
    (
        "paper-n4",
        ['physics.engine="mujoco"', "physics.mujoco.actuator_lag=0.02"],
        "fd804107c3c38603",
        "74de48aa7c8151eb",
    ),
    (
        "paper-n4",
        [
            'grasp.placement="explicit"',
            "grasp.points=[[2,0],[0,1.1],[-2,0],[0,-1.1]]",
            "controller.knowledge.mass=40",
        ],
        "4c1f1bffcce3a6b3",
        "57aba180b1e5a2e8",
    ),
]


@pytest.mark.parametrize("preset,over,h7,h", GOLDEN)
def test_scenario_hash_is_unchanged(preset, over, h7, h):
    s = load_scenario(preset, over)
    assert isinstance(s, Scenario)
    assert scenario_hash(s, 7) == h7 and scenario_hash(s) == h
    assert scenario_hash(s.as_dict(), 7) == h7  # the typed object hashes as its table


def test_scenario_is_immutable():
    s = load_scenario("paper-n4")
    with pytest.raises(ValidationError):
        s.dt = 0.1  # type: ignore[misc]
    with pytest.raises(ValidationError):
        s.load.mass = 1.0  # type: ignore[misc]
    assert isinstance(s.load.com, tuple) and hash(s) == hash(load_scenario("paper-n4"))


def test_tagged_unions_select_the_model():
    from coopmanip.scenario import models as M

    s = load_scenario("paper-n4", ['load.shape="disk"', "load.radius=1.5", 'graph.kind="ring"'])
    assert isinstance(s.load, M.DiskLoad) and isinstance(s.graph, M.RingGraph)
    assert isinstance(s.reference, M.SinusoidRef)
    s = load_scenario("paper-n4", ['reference.type="constant"', "reference.value=[1, 0, 0]"])
    assert isinstance(s.reference, M.ConstantRef) and s.reference.value == (1.0, 0.0, 0.0)


# --------------------------------------------------------------------------------------
# one validation path
# --------------------------------------------------------------------------------------

#: the raw-table validators; only the scenario package may import them
RAW_MODULES = {"coopmanip.scenario.raw", "coopmanip.scenario.rules"}
RAW_NAMES = {
    "reference_from_dict",
    "reference_to_dict",
    "shape_from_dict",
    "read_reference_csv",
    "resolve_reference",
    "check_cross",
}


def _sources():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        yield ".".join(rel.parts), path


def test_no_module_outside_the_scenario_package_imports_the_raw_validators():
    offenders = []
    for mod, path in _sources():
        if mod.startswith("coopmanip.scenario."):
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = {a.name for a in node.names}
                if node.module in RAW_MODULES or names & RAW_NAMES:
                    offenders.append(f"{mod}:{node.lineno} from {node.module} import {names}")
                if node.module == "coopmanip.scenario.schema" and "validate" in names:
                    offenders.append(f"{mod}:{node.lineno} imports schema.validate")
                if node.module == "coopmanip.scenario" and names & {"raw", "schema"}:
                    offenders.append(f"{mod}:{node.lineno} imports scenario.{names}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in RAW_MODULES:
                        offenders.append(f"{mod}:{node.lineno} import {a.name}")
            elif isinstance(node, ast.FunctionDef) and node.name in RAW_NAMES:
                offenders.append(f"{mod}:{node.lineno} defines {node.name}")
    assert not offenders, "\n".join(offenders)


def test_every_exception_the_cli_prints_on_one_line_is_a_coopmanip_error():
    # the handlers of cli.main that print one line and exit with a usage status
    tree = ast.parse((PKG / "cli.py").read_text(encoding="utf-8"))
    fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main")
    caught = []
    for node in ast.walk(fn):
        if isinstance(node, ast.ExceptHandler) and node.type is not None:
            text = ast.unparse(node)
            if "EXIT_USAGE" in text or "EXIT_DIVERGED" in text:
                caught.append(ast.unparse(node.type))
    assert caught == ["errors.CoopmanipError"]
    # every error class the package defines for user input belongs to that family
    classes = []
    for info in pkgutil.walk_packages([str(PKG)], "coopmanip."):
        if info.name.endswith("__main__"):
            continue
        try:
            mod = importlib.import_module(info.name)
        except ImportError:  # an optional dependency (e.g. mujoco) is missing
            continue
        for _, obj in inspect.getmembers(mod, inspect.isclass):
            if obj.__module__ == mod.__name__ and issubclass(obj, ValueError):
                classes.append(obj)
    names = {c.__name__ for c in classes}
    assert {"ScenarioError", "ShapeError", "GraphError", "ReferenceError"} <= names
    assert all(issubclass(c, CoopmanipError) for c in classes), [
        c for c in classes if not issubclass(c, CoopmanipError)
    ]


def test_pydantic_text_never_reaches_the_user(capsys):
    # a type error deep in a tagged union, and one in a list of points
    for over in (["load.com=[1, 2, 3]"], ['graph.kind="grid"', "graph.rows=[1]"]):
        with pytest.raises(ScenarioError) as info:
            load_scenario("paper-n4", over)
        assert "\n" not in str(info.value) and "pydantic" not in str(info.value)
    assert main(["show", "paper-n4", "--set", "load.vertices=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "does not apply to shape 'rectangle'" in err


# --------------------------------------------------------------------------------------
# parse -> dump -> parse
# --------------------------------------------------------------------------------------

OVERRIDES = st.one_of(
    st.floats(1e-3, 1e3).map(lambda x: f"load.mass={x!r}"),
    st.floats(0.1, 50.0).map(lambda x: f"controller.kv={x!r}"),
    st.floats(0.0, 0.999).map(lambda x: f"grasp.start={x!r}"),
    st.floats(0.0, 0.9).map(lambda x: f"network.loss={x!r}"),
    st.integers(0, 2**63 - 1).map(lambda x: f"seed={x}"),
    st.integers(1, 7).map(lambda x: f"network.latency={x}"),
    st.sampled_from(["line", "ring", "complete", "star"]).map(lambda k: f'graph.kind="{k}"'),
    st.floats(0.2, 5.0).map(lambda r: f'load.shape="disk"\0load.radius={r!r}'),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).map(
        lambda v: f'reference.type="constant"\0reference.value=[{v[0]!r}, {v[1]!r}, {v[2]!r}]'
    ),
    st.sampled_from(["RK4", "Euler"]).map(
        lambda i: f'physics.engine="mujoco"\0physics.mujoco.integrator="{i}"'
    ),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(preset=st.sampled_from(sorted(list_presets())), over=st.lists(OVERRIDES, max_size=4))
def test_parse_dump_parse_is_the_identity(preset, over):
    items = [part for o in over for part in o.split("\0")]
    s = load_scenario(preset, items)
    import tomllib

    again = resolve_table(tomllib.loads(dumps(s)))
    assert again == s and scenario_hash(again, 3) == scenario_hash(s, 3)
    assert resolve_table(s.as_dict()) == s


# --------------------------------------------------------------------------------------
# JSON Schema
# --------------------------------------------------------------------------------------


def test_schema_names_the_tagged_unions_and_choices(tmp_path, capsys):
    assert main(["schema", "-o", str(tmp_path / "s.json")]) == 0
    schema = json.loads((tmp_path / "s.json").read_text())
    assert schema == json_schema()
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == schema
    props, defs = schema["properties"], schema["$defs"]
    assert schema["additionalProperties"] is False and schema["if"] == {"required": ["base"]}
    assert set(schema["else"]["required"]) == {"duration"}
    for field, tag, tags in (
        ("load", "shape", {"rectangle", "polygon", "disk"}),
        ("graph", "kind", {"line", "ring", "star", "complete", "grid", "disk", "edges", "random"}),
        ("reference", "type", {"constant", "sinusoid", "table", "sum"}),
    ):
        disc = props[field]["discriminator"]
        assert disc["propertyName"] == tag and set(disc["mapping"]) == tags
    ctrl = defs["Controller"]["properties"]
    assert set(ctrl["type"]["enum"]) == {"partial", "robust", "none"}
    assert ctrl["kv"]["exclusiveMinimum"] == 0.0 and defs["Team"]["properties"]["n"]["minimum"] == 2
    assert defs["Network"]["properties"]["loss"]["exclusiveMaximum"] == 1.0
    assert defs["SumRef"]["properties"]["terms"]["items"]["discriminator"]["propertyName"] == "type"


def _check(value, schema, defs, path="$"):
    """A small JSON Schema checker for the keywords the emitted schema uses (jsonschema
    is not a dependency): type, enum, const, bounds, items, properties, required,
    additionalProperties, anyOf/oneOf, $ref and discriminator."""
    if "$ref" in schema:
        return _check(value, defs[schema["$ref"].split("/")[-1]], defs, path)
    if "if" in schema:
        cond = all(k in value for k in schema["if"].get("required", []))
        _check(value, schema.get("then" if cond else "else", {}), defs, path)
    if "discriminator" in schema:
        tag = value.get(schema["discriminator"]["propertyName"])
        ref = schema["discriminator"]["mapping"][tag]
        return _check(value, defs[ref.split("/")[-1]], defs, path)
    for key in ("anyOf", "oneOf"):
        if key in schema:
            errs = []
            for sub in schema[key]:
                try:
                    _check(value, sub, defs, path)
                    break
                except AssertionError as exc:
                    errs.append(str(exc))
            else:
                raise AssertionError(f"{path}: no alternative matches: {errs}")
    types = {
        "object": dict, "array": list, "string": str, "boolean": bool,
        "integer": int, "number": (int, float), "null": type(None),
    }  # fmt: skip
    t = schema.get("type")
    if t is not None:
        assert isinstance(value, types[t]), f"{path}: {value!r} is not {t}"
        assert t == "boolean" or not isinstance(value, bool), f"{path}: bool for {t}"
    if "const" in schema:
        assert value == schema["const"], path
    if "enum" in schema:
        assert value in schema["enum"], path
    for key, op in (
        ("minimum", float.__ge__), ("maximum", float.__le__),
        ("exclusiveMinimum", float.__gt__), ("exclusiveMaximum", float.__lt__),
    ):  # fmt: skip
        if key in schema:
            assert op(float(value), float(schema[key])), f"{path}: {value} vs {key}"
    if isinstance(value, list):
        if "minItems" in schema:
            assert len(value) >= schema["minItems"], path
        if "maxItems" in schema:
            assert len(value) <= schema["maxItems"], path
        for i, sub in enumerate(schema.get("prefixItems", [])):
            _check(value[i], sub, defs, f"{path}[{i}]")
        if "items" in schema:
            for i, x in enumerate(value):
                _check(x, schema["items"], defs, f"{path}[{i}]")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for k in schema.get("required", []):
            assert k in value, f"{path}.{k} is required"
        for k, v in value.items():
            if k in props:
                _check(v, props[k], defs, f"{path}.{k}")
            else:
                assert schema.get("additionalProperties", True) is not False, f"{path}.{k}"


def test_every_shipped_scenario_validates_against_the_schema():
    import tomllib
    from importlib import resources

    schema = json_schema()
    defs = schema["$defs"]
    files = [p for p in resources.files("coopmanip.scenario.presets").iterdir()]
    files = [p for p in files if p.name.endswith(".toml")]
    assert len(files) >= 4
    for p in files:
        _check(tomllib.loads(p.read_text(encoding="utf-8")), schema, defs, p.name)
    for name in list_presets():  # and every resolved preset (what `show` prints)
        _check(load_scenario(name).as_dict(), schema, defs, name)
    with pytest.raises(AssertionError):  # the checker can fail
        _check({"duration": 1.0, "load": {"shape": "disk", "mass": -1.0}}, schema, defs)
    with pytest.raises(AssertionError):
        _check({"duration": 1.0, "graph": {"kind": "line", "radius": 2.0}}, schema, defs)
    with pytest.raises(AssertionError):
        _check({"dt": 0.01}, schema, defs)  # no base: duration is required


def test_override_of_a_kind_keeps_validation_in_one_place():
    raw = apply_overrides(load_raw("paper-n4"), ['load.shape="disk"', "load.radius=2"])
    s = resolve_table(raw)
    assert s.load.shape == "disk" and "length" not in s.as_dict()["load"]
