"""``coopmanip bound SCENARIO``: the Cramér–Rao bounds of the scenario's estimation.

Prints, for each window of the estimator and for the whole schedule, the bound (1-sigma
std of any unbiased estimator that knows every applied wrench and sees every robot's
samples) of m, J, z_C and the edge lengths, absolute and relative to the true value.
``--json FILE`` also writes the numbers (``bound.bound_for_scenario``'s dict).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "format_bounds"]

_LABELS = {
    "step1_edges": "Step 1 fit (edges)",
    "step2_J": "Step 2.3 (J)",
    "step3_zC": "Step 3 (z_C)",
    "step4_m": "Step 4 (m)",
    "schedule": "whole schedule",
}


def _pct(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "inf"
    return f"{100 * x:.3g} %"


def _num(x: float | None, unit: str) -> str:
    if x is None or not math.isfinite(x):
        return "inf"
    return f"{x:.3g} {unit}"


def format_bounds(b: dict[str, Any]) -> str:
    """A plain-text table of :func:`coopmanip.estimation.bound.bound_for_scenario`'s dict."""
    lines = [
        f"Cramér–Rao bounds (1 sigma), n = {b['n']}, sigma = {b['sigma']:g} m/s, "
        f"m = {b['mass']:g} kg, J = {b['inertia']:g} kg m^2",
        f"{'window':<20} {'t (s)':>13} {'m':>20} {'J':>22} {'J, geometry known':>20} "
        f"{'z_C (x, y)':>20} {'worst edge':>11}",
    ]
    for name, w in b["windows"].items():
        t = f"{w['t'][0]:g}-{w['t'][1]:g}"
        m = f"{_num(w['m']['abs'], 'kg')} ({_pct(w['m']['rel'])})"
        J = f"{_num(w['J']['abs'], 'kg m^2')} ({_pct(w['J']['rel'])})"
        Jk = _pct(w["J_geometry_known"]["rel"])
        zc = ", ".join(_num(v, "m") for v in w["z_C"]["abs"])
        ed = _pct(w["edges"]["rel_max"])
        lines.append(
            f"{_LABELS.get(name, name):<20} {t:>13} {m:>20} {J:>22} {Jk:>20} {zc:>20} {ed:>11}"
        )
    return "\n".join(lines) + "\n"


def _cmd_bound(args: argparse.Namespace) -> int:
    from coopmanip.estimation.bound import bound_for_scenario
    from coopmanip.results import to_jsonable
    from coopmanip.scenario.loader import load_scenario

    scenario = load_scenario(args.scenario, args.set)
    b = bound_for_scenario(scenario)
    sys.stdout.write(format_bounds(b))
    if args.json:
        Path(args.json).write_text(json.dumps(to_jsonable(b), indent=1) + "\n")
    return 0


def add_parser(sub: Any) -> None:
    """Add the ``bound`` subcommand to the CLI's sub-parsers."""
    p = sub.add_parser(
        "bound",
        help="Cramér–Rao bounds of the estimates (m, J, z_C, edge lengths) for a scenario",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scenario", help="preset name or scenario TOML file")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a field"
    )
    p.add_argument("--json", metavar="FILE", help="also write the bounds as JSON")
    p.set_defaults(func=_cmd_bound)
