"""Package layout: the lower layers do not read the scenario, no module imports another's
private helpers, modules and functions stay small, the record tables hold."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import coopmanip
from coopmanip.robot.records import (
    Field,
    LayoutError,
    Overlay,
    Record,
    Reserved,
    Segment,
    check_constants,
)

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


#: the limits of the project's guide: module lines, function lines
MAX_MODULE, MAX_FUNCTION = 500, 80
#: exceptions the guide allows: argument parsers (one add_argument per option)
PARSERS = {("cli.py", "_parser")}
#: not split yet (none left: the compiled kernels are split into inlined helpers along
#: the paper's steps); an entry must still be over its limit, so the list can only shrink
PENDING: set = set()


def _too_long() -> set:
    """Modules over MAX_MODULE lines and (module, function) over MAX_FUNCTION lines."""
    out: set = set()
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG).as_posix()
        text = p.read_text(encoding="utf-8")
        if text.count("\n") > MAX_MODULE:
            out.add(rel)
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                if node.end_lineno - node.lineno + 1 > MAX_FUNCTION:
                    out.add((rel, node.name))
    return out


def test_modules_and_functions_are_small():
    """<= 500 lines per module, <= 80 per function; argument parsers excepted (no
    declarative table is over the limit today)."""
    too_long = _too_long()
    assert not too_long - PARSERS - PENDING
    assert not PENDING - too_long, "split: remove it from PENDING"


def test_video_writers_do_not_import_the_renderers():
    """The writers take the Renderer protocol: no animate <-> video cycle."""
    mods = {mod for mod, _ in _imports(PKG / "viz" / "video.py")}
    assert not any(m.startswith("coopmanip.viz") for m in mods)


# ------------------------------------------------------------------ record tables
def test_record_constants_are_their_tables_and_every_slot_is_declared():
    """Each record is tiled by its tables (fields, named holes, declared overlays only),
    and the plain constants the kernels read are the tables' indices."""
    from coopmanip.estimation import layout as E
    from coopmanip.robot import layout as L

    for rec in L.records():
        cover = np.zeros(rec.size, int)
        for name, s in rec.slots.items():
            mod = E if hasattr(E, name) and name not in vars(L) else L
            assert getattr(mod, name) == s.index, name
            if s.overlay_of is None:
                cover[s.index : s.index + s.width] += 1
        holes = [r.width for seg in rec.segments for r in seg.rows if isinstance(r, Reserved)]
        assert cover.max() == 1 and (cover == 0).sum() == sum(holes), rec.name
    assert (L.NCFG, L.NSTATE, E.NSTATE_EST, E.MSG_WIDTH_EST) == (64, 528, 528, 55)


def test_record_tables_refuse_overlap_gap_and_drift():
    f = Field("A", 2, "m", "a")
    with pytest.raises(LayoutError, match="overlaps"):
        Record("r", 3, (Segment("r", 0, (f,)), Segment("r", 1, (Field("B", 1, "", ""),))))
    with pytest.raises(LayoutError, match="gap"):
        Record("r", 4, (Segment("r", 0, (f,)), Segment("r", 3, (Field("B", 1, "", ""),))))
    with pytest.raises(LayoutError, match="does not fit"):
        Record("r", 1, (Segment("r", 0, (f,)),))
    with pytest.raises(LayoutError, match="Reserved"):
        Record("r", 3, (Segment("r", 0, (f,)),))
    with pytest.raises(LayoutError, match="overlay on A takes 3"):
        Segment("r", 0, (f, Overlay("A", (Field("C", 3, "", ""),))))
    with pytest.raises(LayoutError, match="twice"):
        Segment("r", 0, (f, Field("A", 1, "", "")))
    seg = Segment("r", 0, (f, Reserved(1), Field("B", 1, "", "")))
    assert seg.index() == {"A": 0, "B": 3}
    check_constants("m", {"A": 0, "B": 3, "lower": 9}, [seg])
    with pytest.raises(LayoutError, match="B = 2 .table: 3."):
        check_constants("m", {"A": 0, "B": 2}, [seg])
    with pytest.raises(LayoutError, match="X is in no table"):
        check_constants("m", {"A": 0, "B": 3, "X": 7}, [seg])


def test_layout_modules_check_with_raise_not_assert():
    """The checks hold under ``python -O`` (no ``assert`` statement in the layouts)."""
    for path in (PKG / "robot" / "layout.py", PKG / "estimation" / "layout.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        assert not any(isinstance(n, ast.Assert) for n in ast.walk(tree)), path


def test_structured_view_shows_a_record_field_by_field():
    from coopmanip.estimation import layout as E
    from coopmanip.robot import layout as L

    state = np.arange(L.NSTATE, dtype=np.float64)
    v = L.record_view("state", state)
    assert v["S_M_HAT"] == L.S_M_HAT and list(v["S_ZI_HAT"]) == [L.S_ZI_HAT, L.S_ZI_HAT + 1]
    b = E.S_EDGE + 3 * E.EW
    assert list(v["S_EDGE"][3]["E_ZB"]) == [b + E.E_ZB, b + E.E_ZB + 1]
    assert v["S_EDGE"][3]["E_TM"] == v["S_EDGE"][3]["E_RHOZ"] == b + E.E_RHOZ  # overlay
    assert v["S_OWN"][5]["OWN_CX"][1] == E.S_OWN + 5 * E.OWN_W + E.OWN_CX + 1
    msg = np.arange(E.MSG_WIDTH_EST, dtype=np.float64)
    assert L.record_view("msg", msg)["MSG_EDGES"][2, 1] == E.MSG_EDGES + 7
    with pytest.raises(ValueError, match="shape"):
        L.record_view("cfg", state)


def test_stage_names_follow_the_schedule():
    """stage_of walks the named stages in order at the schedule's boundaries."""
    from coopmanip.estimation import layout as E
    from coopmanip.estimation.robot import PHASE_OF_STAGE, stage_of

    cfg = np.zeros(64)
    cfg[[E.C_T1, E.C_T2, E.C_T3, E.C_T4, E.C_WIN]] = (10.0, 40.0, 70.0, 100.0, 5.0)
    starts = (0.0, 10.0, 15.0, 20.0, 35.0, 40.0, 65.0, 70.0, 95.0, 100.0)
    got = [stage_of(t + 0.5, cfg) for t in starts]
    assert got == list(E.STAGES.values()) == list(range(len(PHASE_OF_STAGE)))


#: numba compiles a call of more than 30 arguments as a ``*args`` call, which it cannot
#: inline; the engine's kernels take the run's bundles (``sim/bundles.py``) instead
MAX_KERNEL_ARGS = 16


def test_engine_kernels_take_bundles_and_the_loop_inlines_the_control_step():
    kernels = {}
    for name in ("loops.py", "control_step.py"):
        tree = ast.parse((PKG / "sim" / name).read_text(encoding="utf-8"))
        kernels |= {
            f.name: f
            for f in tree.body
            if isinstance(f, ast.FunctionDef)
            and any(isinstance(d, ast.Name) and d.id.startswith("njit") for d in f.decorator_list)
        }
        # the loops: built by loops.loop_with, one per set of the robot step's paths
        kernels |= {
            g.name: g
            for f in tree.body
            if isinstance(f, ast.FunctionDef) and f.name == "loop_with"
            for g in f.body
            if isinstance(g, ast.FunctionDef)
        }
    assert {"sense_step", "robots_step", "log_step", "control_step", "loop"} <= set(kernels)
    wide = {name: len(f.args.args) for name, f in kernels.items()}
    assert max(wide.values()) <= MAX_KERNEL_ARGS, wide
    called = {
        c.func.id
        for c in ast.walk(kernels["loop"])
        if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)
    }
    assert "control_step" in called and not called & {"sense_step", "robots_step", "log_step"}
