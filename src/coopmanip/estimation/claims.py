"""The Cramér–Rao bounds put beside accuracy claims (the Sec. V report, ``reproduce``):
computed from :func:`coopmanip.estimation.bound.bound_for_scenario`, kept in a JSON file
with what they were computed from, and computed in a process of their own beside other
work (:func:`bounds_beside`)."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.estimation.bound import bound_for_scenario

if TYPE_CHECKING:
    from coopmanip.scenario.models import Scenario

__all__ = ["bounds_beside", "claim_bounds", "kept_claim_bounds"]


def claim_bounds(scenario: Scenario, kept: Path | None = None) -> dict[str, dict[str, Any]]:
    """Bounds to put beside accuracy claims about m, J and z_C (absolute, SI units).

    ``{"m": {"window": .., "schedule": .., "note": ..}, "J": .., "z_C": {"window": [x, y],
    "schedule": [x, y], "note": ..}}``: the bound of the estimator's own window (Step 4,
    Step 2.3, Step 3) and of the whole schedule. :func:`coopmanip.estimation.bound.attainable`
    tells whether a quoted error can be reached at all.

    With ``kept`` (a JSON file), the bounds are written there with the scenario's hash and
    the package's source hash, and read from it instead of integrated again (a few s)
    while both are the same.
    """
    if kept is None:
        return _claim_bounds(scenario)
    saved = kept_claim_bounds(scenario, kept)
    if saved is not None:
        return saved
    out = _claim_bounds(scenario)
    text = json.dumps(
        {"key": _kept_key(scenario), "bounds": out}, indent=2,
        default=lambda a: np.asarray(a).tolist(),
    )  # fmt: skip
    tmp = kept.with_name(f".{kept.name}.{os.getpid()}.tmp")
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, kept)
    return json.loads(text)["bounds"]  # the same values as a later read gives


def _kept_key(scenario: Scenario) -> dict[str, str]:
    from coopmanip.provenance import source_hash
    from coopmanip.scenario.loader import scenario_hash

    return {"scenario_hash": scenario_hash(scenario, scenario.seed), "source_hash": source_hash()}


def kept_claim_bounds(scenario: Scenario, kept: Path) -> dict[str, dict[str, Any]] | None:
    """The bounds :func:`claim_bounds` kept in ``kept`` for ``scenario`` and these sources,
    or None (none kept, another scenario or other sources, an unreadable file)."""
    try:
        saved = json.loads(kept.read_text(encoding="utf-8"))
        if saved["key"] == _kept_key(scenario):
            return saved["bounds"]
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return None


def _claim_bounds(scenario: Scenario) -> dict[str, dict[str, Any]]:
    b = bound_for_scenario(scenario)["windows"]
    out: dict[str, dict[str, Any]] = {}
    for q, w, unit in (("m", "step4_m", "kg"), ("J", "step2_J", "kg m^2")):
        win, sch = b[w][q]["abs"], b["schedule"][q]["abs"]
        out[q] = {
            "window": win,
            "schedule": sch,
            "note": f"Cramér–Rao bound {win:.3g} {unit} (its window), {sch:.3g} {unit} "
            "(whole schedule)",
        }
    win, sch = b["step3_zC"]["z_C"]["abs"], b["schedule"]["z_C"]["abs"]
    out["z_C"] = {
        "window": win,
        "schedule": sch,
        "note": f"Cramér–Rao bound ({win[0]:.2g}, {win[1]:.2g}) m (Step 3 window)",
    }
    return out


@contextlib.contextmanager
def bounds_beside(scenario: Scenario, kept: Path) -> Iterator[None]:
    """Unless ``kept`` holds them already, compute :func:`claim_bounds` of ``scenario``
    into ``kept`` in a process of its own while the block runs (``reproduce`` draws the
    paper's figures meanwhile: both take seconds of one core). Should that process fail,
    a later ``claim_bounds(scenario, kept)`` computes them itself; an interrupt of the
    block stops it."""
    if kept_claim_bounds(scenario, kept) is not None:
        yield
        return
    import multiprocessing

    proc = multiprocessing.get_context("spawn").Process(
        target=claim_bounds, args=(scenario, kept), daemon=True
    )
    try:
        proc.start()
    except OSError:  # no process to be had: computed afterwards, in this one
        yield
        return
    try:
        yield
        proc.join()
    finally:
        if proc.is_alive():
            proc.terminate()
            proc.join()
