"""Package layout: the lower layers do not read the scenario, viz/ imports no private
helper of another module, viz/ modules and functions stay small."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import coopmanip

PKG = Path(coopmanip.__file__).parent
#: layers that take plain values or typed parameters from their caller, never the scenario
LOWER = ("control", "viz", "io")


def _modules(sub: str) -> list[Path]:
    return sorted((PKG / sub).rglob("*.py"))


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, imported names) of every ``import`` / ``from ... import`` in ``path``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append((node.module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
    return out


def _scenario_imports(paths: list[Path]) -> list[str]:
    return [
        f"{p.relative_to(PKG)}: {mod}"
        for p in paths
        for mod, _ in _imports(p)
        if mod == "coopmanip.scenario" or mod.startswith("coopmanip.scenario.")
    ]


@pytest.mark.parametrize("sub", LOWER)
def test_lower_layers_do_not_import_the_scenario(sub):
    assert not _scenario_imports(_modules(sub))


def test_mjcf_does_not_import_the_scenario():
    assert not _scenario_imports([PKG / "sim" / "mjcf.py"])


def test_no_module_imports_another_modules_private_names():
    """What one module shares with another has a public name (viz/ included)."""
    bad = [
        f"{p.relative_to(PKG)}: {mod}.{name}"
        for p in sorted(PKG.rglob("*.py"))
        for mod, names in _imports(p)
        if mod.startswith("coopmanip")
        for name in names
        if name.startswith("_") and not name.startswith("__")
    ]
    assert not bad


def test_viz_modules_and_functions_are_small():
    too_long = []
    for p in _modules("viz"):
        text = p.read_text(encoding="utf-8")
        if text.count("\n") > 500:
            too_long.append(f"{p.name}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > 80:
                    too_long.append(f"{p.name}:{node.lineno} {node.name}: {n} lines")
    assert not too_long


def test_video_writers_do_not_import_the_renderers():
    """The writers take the Renderer protocol: no animate <-> video cycle."""
    mods = {mod for mod, _ in _imports(PKG / "viz" / "video.py")}
    assert not any(m.startswith("coopmanip.viz") for m in mods)
