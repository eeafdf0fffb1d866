"""The rules of a scenario that relate fields of different sections.

Run by the :class:`~coopmanip.scenario.models.Scenario` model once every field is valid
(so that a valid scenario builds): grasp points against ``team.n``, graph parameters
against the team, a whole number of steps, the MuJoCo options only with that engine, the
estimator's schedule. Errors are :class:`~coopmanip.errors.ScenarioError` naming a field.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from coopmanip.errors import ScenarioError

if TYPE_CHECKING:
    from coopmanip.scenario.models import Scenario

__all__ = ["check_cross"]


def check_cross(s: Scenario) -> None:
    """Rules that relate fields of different sections, so that a valid scenario builds."""
    n = s.team.n
    g = s.grasp
    if g.placement == "explicit":
        if g.points is None:
            raise ScenarioError("grasp.points", "is required when grasp.placement = 'explicit'")
        if len(g.points) != n:
            raise ScenarioError("grasp.points", f"has {len(g.points)} points but team.n = {n}")
    elif g.points is not None:
        raise ScenarioError("grasp.points", "only applies when grasp.placement = 'explicit'")
    gr = s.graph
    if gr.kind == "grid" and gr.rows * gr.cols != n:
        raise ScenarioError(
            "graph.rows", f"rows * cols = {gr.rows * gr.cols} must equal team.n = {n}"
        )
    if gr.kind == "star" and gr.center is not None and gr.center >= n:
        raise ScenarioError("graph.center", f"must be a robot index in [0, {n - 1}]")
    if gr.kind == "edges":
        for i, (a, b) in enumerate(gr.edges):
            if not (0 <= a < n and 0 <= b < n):
                raise ScenarioError(f"graph.edges[{i}]", f"indices must be in [0, {n - 1}]")
    if s.dt > s.duration:
        raise ScenarioError("dt", f"must not exceed duration = {s.duration:g} s")
    steps = s.duration / s.dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError(
            "duration", f"must be a whole number of steps dt = {s.dt:g} s (got {steps:g})"
        )
    _check_mujoco(s)
    _check_estimator(s)


def _check_estimator(s: Scenario) -> None:
    """Estimator schedule must be increasing and leave room for each consensus window."""
    e = s.estimator
    if not e.enabled:
        return
    w = e.window
    if not e.t1 + 3 * w < e.t2:
        raise ScenarioError("estimator.t2", f"must exceed t1 + 3 window = {e.t1 + 3 * w:g} s")
    if not e.t2 + 2 * w < e.t3:
        raise ScenarioError("estimator.t3", f"must exceed t2 + 2 window = {e.t2 + 2 * w:g} s")
    if not e.t3 + 2 * w < e.t4:
        raise ScenarioError("estimator.t4", f"must exceed t3 + 2 window = {e.t3 + 2 * w:g} s")
    if s.network.latency > 7:
        raise ScenarioError("network.latency", "must be <= 7 rounds with the estimator on")
    if s.network.period_steps != 1:
        raise ScenarioError("network.period_steps", "must be 1 with the estimator on")
    if s.controller.type == "partial" and s.controller.twist_source == "sensors":
        raise ScenarioError(
            "controller.twist_source",
            "does not apply with the estimator (robots use their estimates)",
        )


def _check_mujoco(s: Scenario) -> None:
    """``physics.mujoco``: only with engine = "mujoco"; lag and payload change consistent."""
    from coopmanip.scenario.models import Mujoco

    mj = s.physics.mujoco
    if s.physics.engine != "mujoco":
        given = mj.model_dump(mode="python", exclude_none=True)
        defaults = Mujoco().model_dump(mode="python", exclude_none=True)
        for path, v, d in _diff(given, defaults, "physics.mujoco"):
            raise ScenarioError(
                path,
                f"only applies when physics.engine = 'mujoco' (got {_plain(v)!r}, default "
                f"{_plain(d)!r}); " + 'set physics.engine = "mujoco" or remove it',
            )
    n = s.team.n
    lag = mj.actuator_lag
    if isinstance(lag, tuple) and len(lag) != n:
        raise ScenarioError(
            "physics.mujoco.actuator_lag", f"has {len(lag)} values but team.n = {n}"
        )
    pc = mj.payload_change
    if pc.time is not None or pc.mass is not None or pc.inertia is not None:
        if pc.time is None:
            raise ScenarioError("physics.mujoco.payload_change.time", "is required")
        if pc.mass is None and pc.inertia is None:
            raise ScenarioError("physics.mujoco.payload_change", "needs a new mass and/or inertia")
        if pc.time >= s.duration:
            raise ScenarioError(
                "physics.mujoco.payload_change.time",
                f"must be before the end of the run (duration = {s.duration:g} s)",
            )


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


def _diff(a: Any, b: Any, path: str):
    """``(path, a_value, b_value)`` for every leaf where two tables differ."""
    absent = object()
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, absent), b.get(k, absent)
        if isinstance(va, dict) and isinstance(vb, dict):
            yield from _diff(va, vb, f"{path}.{k}")
        elif va != vb:
            yield f"{path}.{k}", (None if va is absent else va), (None if vb is absent else vb)
