"""The campaign file (TOML) and its expansion into trials.

A campaign is a base scenario, parameters to vary (by dotted scenario key), seeds per
point and what to collect::

    name = "n-scaling"                 # the campaign id (default: the file's stem)
    description = "estimation error against the team size"
    base = "paper-n4"                  # preset or scenario file (relative to this file)
    set = ["duration=60"]              # overrides applied to every trial
    seeds = 3                          # per point: base seed + k * seed_step, k = 0, 1, 2
    seed_step = 1                      #   (or a list of seeds: seeds = [0, 7, 11])
    metrics = ["ss_rms_error", "estimation"]   # keys of metrics.json; default: all
    extra_metrics = ["chattering"]     # computed from the run: see trial.EXTRA_METRICS
    summary = ["ss_rms_error"]         # what `coopmanip summarize` shows (default: metrics)

    [grid]                             # every combination (the last key varies fastest)
    "team.n" = [2, 4, 8]
    "graph.kind" = ["line", "ring"]

    [zip]                              # lists of one length, taken together
    "sensors.sigma" = [0.05, 0.2]
    "controller.rho" = [0.3, 0.6]

    [random]                           # random draws, seeded
    draws = 10
    seed = 1
    "network.loss" = { uniform = [0.0, 0.3] }   # also loguniform, integers (inclusive), choice

    [runs]                             # run directories (default: none, only the table)
    keep = "none"                      # "none", "first" (seed index 0 of each point), "all"
    dir = "runs/{label}/seed-{seed}"   # placeholders: label point seed_index seed trial_id
    figures = "none"                   # "none", "first", "all" (implies keeping the run)
    animations = "none"                # "none", "first"

The points are the product of the grid's combinations, the zip's rows and the random
draws (each factor present). Two keys are special in ``grid`` and ``zip``: ``base`` (the
point's own base scenario) and ``label`` (a name for the point, a table column; default
``key=value ...``). A value may be a whole table, e.g. ``graph = [{kind = "line"},
{kind = "random", p = 0.3, seed = 1}]``. Dotted keys may be written quoted
(``"team.n" = [...]``) or as TOML dotted keys (``team.n = [...]``).

Each trial's identity is ``coopmanip.scenario.loader.scenario_hash(resolved, seed)``: a
trial whose resolved scenario or seed changes is a new trial.
"""

from __future__ import annotations

import itertools
import json
import re
import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.campaign.points import TRANSFORMS, Campaign, Point, TrialTask
from coopmanip.errors import CoopmanipError

__all__ = [
    "Campaign",
    "Point",
    "TrialTask",
    "TRANSFORMS",
    "format_value",
    "list_campaigns",
    "load_campaign",
    "parse_campaign",
]

_CAMPAIGN_PKG = "coopmanip.campaign.campaigns"
_TOP_KEYS = {
    "name", "description", "base", "set", "seeds", "seed_step", "transform", "metrics",
    "extra_metrics", "summary", "grid", "zip", "random", "runs",
}  # fmt: skip
_RUN_KEYS = {"keep", "dir", "figures", "animations"}
_DISTRIBUTIONS = ("uniform", "loguniform", "integers", "choice")
_MAX_TRIALS = 1_000_000


# ----------------------------------------------------------------------------------------
# parsing
# ----------------------------------------------------------------------------------------


def _err(source: str, key: str, problem: str) -> CoopmanipError:
    return CoopmanipError(f"campaign {source}: field '{key}': {problem}")


def _flatten(table: dict[str, Any], is_leaf: Callable[[Any], bool], prefix: str = "") -> dict:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not is_leaf(v):
            out.update(_flatten(v, is_leaf, key + "."))
        else:
            out[key] = v
    return out


def format_value(value: Any) -> str:
    """A parameter value as a short string (labels, table cells): compact JSON for
    lists and tables."""
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return f"{value:.6g}"
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def _lists(source: str, section: str, table: Any) -> dict[str, list]:
    if not isinstance(table, dict):
        raise _err(source, section, "must be a table of dotted.key = [values]")
    flat = _flatten(table, lambda v: False)
    for k, v in flat.items():
        if not isinstance(v, list) or not v:
            raise _err(source, f"{section}.{k}", f"must be a non-empty list, got {v!r}")
        if k == "seed":
            raise _err(source, f"{section}.seed", "vary seeds with the top-level 'seeds'")
    return flat


def _random_points(source: str, table: Any) -> list[dict[str, Any]]:
    if not isinstance(table, dict):
        raise _err(source, "random", "must be a table")
    table = dict(table)
    draws = table.pop("draws", None)
    seed = table.pop("seed", 0)
    if not isinstance(draws, int) or isinstance(draws, bool) or not 1 <= draws <= _MAX_TRIALS:
        raise _err(
            source, "random.draws", f"must be an integer in [1, {_MAX_TRIALS}], got {draws!r}"
        )
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise _err(source, "random.seed", f"must be an integer >= 0, got {seed!r}")
    dists = _flatten(table, lambda v: isinstance(v, dict) and len(v) == 1 and
                     next(iter(v)) in _DISTRIBUTIONS)  # fmt: skip
    if not dists:
        raise _err(source, "random", "names no parameter to draw")
    checked: list[tuple[str, str, Any]] = []
    for key, d in dists.items():
        name = f"random.{key}"
        if not (isinstance(d, dict) and len(d) == 1 and next(iter(d)) in _DISTRIBUTIONS):
            raise _err(source, name, f"must be one of {{{', '.join(_DISTRIBUTIONS)} = ...}}")
        kind, arg = next(iter(d.items()))
        if kind == "choice":
            if not isinstance(arg, list) or not arg:
                raise _err(source, name, "choice needs a non-empty list")
        else:
            ok = isinstance(arg, list) and len(arg) == 2
            ok = ok and all(isinstance(a, int | float) and not isinstance(a, bool) for a in arg)
            if not ok or not arg[0] <= arg[1]:
                raise _err(source, name, f"{kind} needs [low, high] with low <= high, got {arg!r}")
            if kind == "loguniform" and arg[0] <= 0:
                raise _err(source, name, f"loguniform needs low > 0, got {arg[0]!r}")
            if kind == "integers" and not all(isinstance(a, int) for a in arg):
                raise _err(source, name, f"integers needs integer bounds, got {arg!r}")
        checked.append((key, kind, arg))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        point: dict[str, Any] = {}
        for key, kind, arg in checked:
            if kind == "uniform":
                point[key] = float(rng.uniform(arg[0], arg[1]))
            elif kind == "loguniform":
                point[key] = float(np.exp(rng.uniform(np.log(arg[0]), np.log(arg[1]))))
            elif kind == "integers":
                point[key] = int(rng.integers(arg[0], arg[1], endpoint=True))
            else:
                point[key] = arg[int(rng.integers(len(arg)))]
        out.append(point)
    return out


def _str_list(source: str, key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise _err(source, key, f"must be a list of strings, got {value!r}")
    return tuple(value)


def _choice(source: str, key: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise _err(source, key, f"must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def _seeds(source: str, seeds_v: Any) -> tuple[list[int], bool]:
    """The ``seeds`` field: (seeds, absolute); a count gives offsets 0..count-1."""
    if isinstance(seeds_v, int) and not isinstance(seeds_v, bool):
        if not 1 <= seeds_v <= _MAX_TRIALS:
            raise _err(source, "seeds", f"must be in [1, {_MAX_TRIALS}], got {seeds_v}")
        seeds, absolute = list(range(seeds_v)), False
    elif (
        isinstance(seeds_v, list)
        and seeds_v
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_v)
    ):
        if len(set(seeds_v)) != len(seeds_v):
            raise _err(source, "seeds", "lists a seed twice")
        seeds, absolute = list(seeds_v), True
    else:
        raise _err(
            source, "seeds", f"must be a count >= 1 or a list of seeds >= 0, got {seeds_v!r}"
        )
    return seeds, absolute


def _runs(source: str, runs: Any) -> tuple[str, str, str, str]:
    """The ``[runs]`` table: (keep, figures, animations, dir pattern), checked."""
    if not isinstance(runs, dict):
        raise _err(source, "runs", "must be a table")
    for k in runs:
        if k not in _RUN_KEYS:
            raise _err(source, f"runs.{k}", f"unknown key; allowed: {', '.join(sorted(_RUN_KEYS))}")
    keep = _choice(source, "runs.keep", runs.get("keep", "none"), ("none", "first", "all"))
    figures = _choice(source, "runs.figures", runs.get("figures", "none"), ("none", "first", "all"))
    anim = _choice(source, "runs.animations", runs.get("animations", "none"), ("none", "first"))
    run_dir = runs.get("dir", "runs/{label}/seed-{seed}")
    if not isinstance(run_dir, str) or not run_dir.strip():
        raise _err(source, "runs.dir", "must be a non-empty path pattern")
    try:
        run_dir.format(label="l", point=0, seed_index=0, seed=0, trial_id="t", campaign="c")
    except (KeyError, IndexError, ValueError) as exc:
        raise _err(source, "runs.dir", f"bad placeholder {exc}; allowed: label, point, "
                   "seed_index, seed, trial_id, campaign") from None  # fmt: skip
    if Path(run_dir).is_absolute() or ".." in Path(run_dir).parts:
        raise _err(source, "runs.dir", "must be a relative path inside the output directory")
    return keep, figures, anim, run_dir


def _combinations(source: str, data: dict[str, Any]) -> tuple[list[str], list[dict[str, Any]]]:
    """(varied keys, one dict of values per point): the product of the grid's
    combinations, the zip's rows and the random draws (each factor present)."""
    factors: list[list[dict[str, Any]]] = []
    varied: list[str] = []
    if "grid" in data:
        grid = _lists(source, "grid", data["grid"])
        varied += list(grid)
        factors.append([dict(zip(grid, combo, strict=True))
                        for combo in itertools.product(*grid.values())])  # fmt: skip
    if "zip" in data:
        z = _lists(source, "zip", data["zip"])
        lengths = {len(v) for v in z.values()}
        if len(lengths) != 1:
            raise _err(source, "zip", f"lists must have one length, got {sorted(lengths)}")
        varied += [k for k in z if k not in varied]
        factors.append([dict(zip(z, row, strict=True)) for row in zip(*z.values(), strict=True)])
    if "random" in data:
        draws = _random_points(source, data["random"])
        varied += [k for k in draws[0] if k not in varied]
        factors.append(draws)
    combos = [{}] if not factors else [
        {k: v for part in parts for k, v in part.items()} for parts in itertools.product(*factors)
    ]  # fmt: skip
    return varied, combos


def parse_campaign(
    data: dict[str, Any], *, source: str, here: Path | None = None, text: str = ""
) -> Campaign:
    """Check a campaign dict (a parsed TOML file) and build its points."""
    from coopmanip.campaign.trial import EXTRA_METRICS

    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise _err(source, unknown[0], f"unknown key; allowed: {', '.join(sorted(_TOP_KEYS))}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}", name):
        raise _err(source, "name", f"must be letters, digits, '.', '_' or '-', got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _err(source, "description", "must be a string")
    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise _err(source, "base", "is required: a preset name or a scenario file")
    overrides = list(_str_list(source, "set", data.get("set", [])))
    seeds, absolute = _seeds(source, data.get("seeds", 1))
    step = data.get("seed_step", 1)
    if not isinstance(step, int) or isinstance(step, bool) or step < 1:
        raise _err(source, "seed_step", f"must be an integer >= 1, got {step!r}")
    transform = data.get("transform")
    if transform is not None and transform not in TRANSFORMS:
        raise _err(
            source, "transform", f"must be one of {', '.join(TRANSFORMS)}, got {transform!r}"
        )
    metrics = _str_list(source, "metrics", data["metrics"]) if "metrics" in data else None
    extra = _str_list(source, "extra_metrics", data.get("extra_metrics", []))
    for e in extra:
        if e not in EXTRA_METRICS:
            raise _err(
                source, "extra_metrics", f"unknown {e!r}; allowed: {', '.join(EXTRA_METRICS)}"
            )
    summary = _str_list(source, "summary", data["summary"]) if "summary" in data else None
    keep, figures, anim, run_dir = _runs(source, data.get("runs", {}))

    varied, combos = _combinations(source, data)
    if len(combos) * len(seeds) > _MAX_TRIALS:
        raise _err(source, "grid", f"{len(combos) * len(seeds)} trials; at most {_MAX_TRIALS}")
    points = []
    for i, combo in enumerate(combos):
        params = {k: v for k, v in combo.items() if k != "label"}
        label = combo.get("label")
        if label is None:
            label = " ".join(f"{k}={format_value(v)}" for k, v in combo.items()) or name
        pbase = combo.get("base", base)
        if not isinstance(label, str) or not isinstance(pbase, str):
            raise _err(source, "label" if not isinstance(label, str) else "base",
                       "values must be strings")  # fmt: skip
        points.append(Point(i, label, params, pbase))
    return Campaign(
        name=name, description=description, base=base, overrides=overrides, seeds=seeds,
        seeds_absolute=absolute, seed_step=step, transform=transform, metrics=metrics,
        extra_metrics=extra, summary=summary, points=points, keep=keep, run_dir=run_dir,
        figures=figures, animations=anim, source=source, text=text, here=here,
        varied=[k for k in varied if k != "label"],
    )  # fmt: skip


def list_campaigns() -> dict[str, str]:
    """Shipped campaign files, name -> description."""
    out = {}
    for entry in sorted(resources.files(_CAMPAIGN_PKG).iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[: -len(".toml")]] = str(data.get("description", ""))
    return out


def load_campaign(
    source: str | Path, *, overrides: list[str] | None = None, seeds: int | None = None
) -> Campaign:
    """Read a campaign file or a shipped campaign by name (see :func:`list_campaigns`).

    ``overrides`` (``key=value``) are applied to every trial after the file's ``set``;
    ``seeds`` replaces the file's seed count.
    """
    src = str(source)
    entry = resources.files(_CAMPAIGN_PKG).joinpath(f"{src}.toml")
    here: Path | None
    if not src.endswith(".toml") and entry.is_file():
        text, here = entry.read_text(encoding="utf-8"), None
    else:
        p = Path(src)
        if not p.is_file():
            raise CoopmanipError(
                f"campaign {src!r}: no such file and no shipped campaign of that name "
                f"({', '.join(list_campaigns())})"
            )
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise CoopmanipError(f"campaign {src}: cannot read: {exc}") from None
        here = p.parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CoopmanipError(f"campaign {src}: not valid TOML: {exc}") from None
    if overrides:
        data["set"] = [*data.get("set", []), *overrides]
    if seeds is not None:
        if seeds < 1:
            raise CoopmanipError(f"--seeds must be >= 1, got {seeds}")
        data["seeds"] = seeds
    return parse_campaign(data, source=src, here=here, text=text)
