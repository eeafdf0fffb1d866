"""The points and trials of a parsed campaign: :class:`Point` (the varied values),
:class:`Campaign` (what :func:`coopmanip.campaign.spec.parse_campaign` builds) and its
expansion into :class:`TrialTask` s, each a resolved scenario whose identity is
``scenario_hash(resolved, seed)``. Re-exported by :mod:`coopmanip.campaign.spec`."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coopmanip.errors import CoopmanipError
from coopmanip.scenario.loader import apply_overrides, load_raw, resolve_table, scenario_hash
from coopmanip.scenario.models import Scenario

__all__ = ["TRANSFORMS", "Campaign", "Point", "TrialTask"]


def _perturb_reference(scenario: dict[str, Any], seed_index: int) -> dict[str, Any]:
    from coopmanip.reproduce import perturb_reference

    return perturb_reference(scenario, seed_index)


#: Named per-trial transforms a campaign may ask for (``transform = "..."``): a function
#: (resolved scenario, seed index) -> scenario, applied before the seed is set.
TRANSFORMS: dict[str, Callable[[dict[str, Any], int], dict[str, Any]]] = {
    "sec5-reference": _perturb_reference,
}


@dataclass(frozen=True)
class Point:
    """One point of the campaign: the varied parameters' values (dotted key -> value)."""

    index: int
    label: str
    params: dict[str, Any]
    base: str


@dataclass(frozen=True)
class TrialTask:
    """Everything a worker needs to run one trial (picklable, no open resources)."""

    campaign: str
    trial_id: str
    point: int
    label: str
    seed_index: int
    seed: int
    params: dict[str, Any]
    scenario: Scenario
    metrics: tuple[str, ...] | None = None
    extra_metrics: tuple[str, ...] = ()
    run_dir: str | None = None
    figures: bool = False
    animation: bool = False


@dataclass
class Campaign:
    """A parsed campaign file; :meth:`trials` expands it (see the module docstring)."""

    name: str
    description: str
    base: str
    overrides: list[str]
    seeds: list[int]
    seeds_absolute: bool
    seed_step: int
    transform: str | None
    metrics: tuple[str, ...] | None
    extra_metrics: tuple[str, ...]
    summary: tuple[str, ...] | None
    points: list[Point]
    keep: str = "none"
    run_dir: str = "runs/{label}/seed-{seed}"
    figures: str = "none"
    animations: str = "none"
    source: str = ""
    text: str = ""
    here: Path | None = None
    varied: list[str] = field(default_factory=list)

    def trials(self) -> list[TrialTask]:
        """Every trial, point-major then seed; resolved and validated (errors name the
        point and the field)."""
        raws: dict[str, dict[str, Any]] = {}
        out: list[TrialTask] = []
        for pt in self.points:
            if pt.base not in raws:
                raws[pt.base] = _load_base(pt.base, self.here, self.source)
            raw = apply_overrides(raws[pt.base], self.overrides)
            for key, value in pt.params.items():
                if key != "base":  # already the point's base
                    _set_path(raw, key, value)
            where = f"campaign {self.source}: point {pt.index} ({pt.label})"
            resolved0 = _validate(raw, where)
            for k, s in enumerate(self.seeds):
                table = resolved0.as_dict()
                if self.transform:
                    table = TRANSFORMS[self.transform](table, k)
                seed = s if self.seeds_absolute else int(resolved0.seed) + s * self.seed_step
                scen = _validate({**table, "seed": seed}, where)
                keep = _selects(self.keep, k) or _selects(self.figures, k)
                keep = keep or _selects(self.animations, k)
                tid = scenario_hash(scen, seed)
                run_dir = None
                if keep:
                    run_dir = self.run_dir.format(
                        label=_safe(pt.label), point=pt.index, seed_index=k, seed=seed,
                        trial_id=tid, campaign=_safe(self.name),
                    )  # fmt: skip
                out.append(TrialTask(
                    campaign=self.name, trial_id=tid, point=pt.index, label=pt.label,
                    seed_index=k, seed=seed, params=dict(pt.params), scenario=scen,
                    metrics=self.metrics, extra_metrics=self.extra_metrics, run_dir=run_dir,
                    figures=_selects(self.figures, k), animation=_selects(self.animations, k),
                ))  # fmt: skip
        _check_unique(out, self.source)
        return out


def _selects(mode: str, seed_index: int) -> bool:
    return mode == "all" or (mode == "first" and seed_index == 0)


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]+", "_", text).strip("_") or "point"


def _check_unique(trials: list[TrialTask], source: str) -> None:
    seen: dict[str, TrialTask] = {}
    dirs: dict[str, TrialTask] = {}
    for t in trials:
        if t.trial_id in seen:
            o = seen[t.trial_id]
            raise CoopmanipError(
                f"campaign {source}: point {t.point} seed {t.seed} and point {o.point} seed "
                f"{o.seed} resolve to the same scenario (trial {t.trial_id}); vary something "
                "that changes the scenario, or drop one"
            )
        seen[t.trial_id] = t
        if t.run_dir is not None:
            if t.run_dir in dirs:
                raise CoopmanipError(
                    f"campaign {source}: field 'runs.dir': trials {dirs[t.run_dir].trial_id} "
                    f"and {t.trial_id} would share the run directory {t.run_dir!r}; add "
                    "{seed} or {trial_id} to the pattern"
                )
            dirs[t.run_dir] = t


def _validate(raw: dict[str, Any], where: str) -> Scenario:
    try:
        return resolve_table(raw)
    except CoopmanipError as exc:
        raise CoopmanipError(f"{where}: {exc}") from None


def _load_base(base: str, here: Path | None, source: str) -> dict[str, Any]:
    candidate = here / base if here is not None else None
    src: str | Path = candidate if candidate is not None and candidate.is_file() else base
    try:
        return load_raw(src)
    except CoopmanipError as exc:
        raise CoopmanipError(f"campaign {source}: field 'base': {exc}") from None


def _set_path(raw: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``raw[a][b]... = value`` for ``dotted = "a.b..."`` (copying the tables on the way)."""
    parts = dotted.split(".")
    node = raw
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = {}
        elif not isinstance(nxt, dict):
            raise CoopmanipError(
                f"scenario field '{'.'.join(parts[: i + 1])}' is not a table, cannot set {dotted!r}"
            )
        node[part] = dict(nxt)
        node = node[part]
    node[parts[-1]] = value
