"""Load scenarios: from a TOML file, a shipped preset, ``base`` inheritance and overrides.

A scenario may say ``base = "paper-n10"`` (a preset name or a path relative to the file):
its tables are deep-merged over the base's. ``--set dotted.key=value`` overrides are
applied last; the value is parsed as a TOML literal (``3``, ``0.2``, ``"line"``,
``[1, 2]``, ``true``) and, failing that, taken as a string.

Fields that select a kind (``load.shape``, ``graph.kind``, ``grasp.placement``,
``reference.type``) own the fields of that kind: when a scenario or an override changes
the kind, the inherited fields of the old kind are dropped (a disk load can inherit from a
rectangle preset; ``--set reference.type=constant`` on a sinusoid drops its amplitude).
``base`` cannot be overridden with ``--set`` (it is resolved when the file is read).

This is the edge of the package: :func:`load_scenario` returns the typed, immutable
:class:`~coopmanip.scenario.models.Scenario` (validated once, by
:func:`coopmanip.scenario.schema.validate`); everything downstream reads that object.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from coopmanip.errors import InputFileError, ScenarioError
from coopmanip.scenario.models import KIND_MODELS, Scenario, kind_fields
from coopmanip.scenario.schema import validate

__all__ = [
    "list_presets",
    "load_raw",
    "load_scenario",
    "resolve_table",
    "apply_overrides",
    "parse_override",
    "dumps",
    "scenario_hash",
]

_PRESET_PKG = "coopmanip.scenario.presets"
#: longest chain of ``base`` scenarios followed
MAX_BASE_DEPTH = 32

#: tables whose ``key`` selects a kind -> the fields owned by each kind (the tagged
#: unions of the models; ``grasp.placement`` is one model with optional fields)
_KIND_FIELDS: dict[tuple[str, str], dict[str, tuple[str, ...]]] = {
    **{key: kind_fields(*key) for key in KIND_MODELS},
    ("grasp", "placement"): {"boundary": ("start",), "explicit": ("points",)},
}


def _drop_other_kinds(
    table: dict[str, Any], section: str, key: str, keep: set[str] | None = None
) -> dict[str, Any]:
    """``table`` without the fields of kinds other than its current ``table[key]`` (fields
    named in ``keep``, e.g. given explicitly next to the new kind, stay)."""
    kinds = _KIND_FIELDS[(section, key)]
    kind = table.get(key)
    if not isinstance(kind, str) or kind not in kinds:
        return table
    own = set(kinds[kind])
    others = {f for k, fs in kinds.items() if k != kind for f in fs} - own - (keep or set())
    return {k: v for k, v in table.items() if k not in others}


def _read_text(path: Path | Any, origin: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(
            f"{origin}: not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8"
        ) from None
    except OSError as exc:
        raise InputFileError(f"{origin}: cannot be read ({exc.strerror or exc})") from None


def list_presets() -> dict[str, str]:
    """Shipped presets, name -> one-line description."""
    out: dict[str, str] = {}
    for entry in sorted(resources.files(_PRESET_PKG).iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            name = entry.name[: -len(".toml")]
            raw = _resolve_base(_parse(entry.read_text(encoding="utf-8"), entry.name), None, 0)
            out[name] = str(raw.get("description", ""))
    return out


def _parse(text: str, origin: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(f"{origin}: not valid TOML ({exc})") from None


def _read_preset(name: str) -> dict[str, Any] | None:
    entry = resources.files(_PRESET_PKG).joinpath(f"{name}.toml")
    if not entry.is_file():
        return None
    return _parse(_read_text(entry, f"preset {name}"), f"preset {name}")


def _deep_merge(base: dict[str, Any], over: dict[str, Any], path: str = "") -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k != "reference":
            merged = _deep_merge(out[k], v, f"{path}.{k}" if path else k)
            for section, key in _KIND_FIELDS:
                if section == k and not path and key in v and v[key] != out[k].get(key):
                    merged = _drop_other_kinds(merged, section, key, keep=set(v))
            out[k] = merged
        else:
            out[k] = v
    return out


def _absolute_csv(ref: Any, here: Path | None) -> Any:
    """A reference table's ``csv`` path is relative to the scenario file that names it."""
    if here is None or not isinstance(ref, dict):
        return ref
    out = dict(ref)
    csv = out.get("csv")
    if isinstance(csv, str) and not Path(csv).is_absolute():
        out["csv"] = str((here / csv).resolve())
    if isinstance(out.get("terms"), list):
        out["terms"] = [_absolute_csv(t, here) for t in out["terms"]]
    return out


def _resolve_base(
    raw: dict[str, Any], here: Path | None, depth: int, chain: tuple[str, ...] = ()
) -> dict[str, Any]:
    if "reference" in raw:
        raw = {**raw, "reference": _absolute_csv(raw["reference"], here)}
    base = raw.get("base")
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ScenarioError("base", f"must be a preset name or a path, got {base!r}")
    parent = _read_preset(base)
    parent_dir = None
    ident = f"preset {base}"
    if parent is None:
        p = Path(base) if here is None else (here / base)
        if not p.is_file():
            raise ScenarioError("base", f"no preset or file named {base!r}")
        ident = str(p.resolve())
        if ident in chain:
            loop = " -> ".join([*chain[chain.index(ident) :], ident])
            raise ScenarioError("base", f"scenarios inherit from each other in a cycle: {loop}")
        parent = _parse(_read_text(p, str(p)), str(p))
        parent_dir = p.parent
    elif ident in chain:
        raise ScenarioError("base", f"preset {base!r} inherits from itself")
    if depth >= MAX_BASE_DEPTH:
        raise ScenarioError(
            "base", f"more than {MAX_BASE_DEPTH} nested 'base' scenarios (last: {base!r})"
        )
    parent = _resolve_base(parent, parent_dir, depth + 1, (*chain, ident))
    merged = _deep_merge(parent, {k: v for k, v in raw.items() if k != "base"})
    merged.pop("base", None)
    return merged


def load_raw(source: str | Path) -> dict[str, Any]:
    """Read a scenario file or preset into a raw dict (``base`` resolved, not validated)."""
    src = str(source)
    preset = _read_preset(src) if not src.endswith(".toml") else None
    if preset is not None:
        raw, here = preset, None
    else:
        p = Path(src)
        if not p.is_file():
            names = ", ".join(list_presets())
            raise ScenarioError(
                "scenario", f"{src!r} is neither a scenario file nor a preset ({names})"
            )
        raw, here = _parse(_read_text(p, str(p)), str(p)), p.parent
        return _resolve_base(raw, here, 0, (str(p.resolve()),))
    return _resolve_base(raw, here, 0, (f"preset {src}",))


def parse_override(item: str) -> tuple[list[str], Any]:
    """Parse ``dotted.key=value`` into (path, value)."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ScenarioError("--set", f"expected dotted.key=value, got {item!r}")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    return key.split("."), value


def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``--set`` overrides to a raw scenario (returns a new dict)."""
    out = _deep_merge(raw, {})
    for item in overrides:
        path, value = parse_override(item)
        if path[0] == "base":
            raise ScenarioError(
                "base",
                "cannot be set with --set (it is resolved when the file is read); write "
                f"base = {value!r} in a scenario file, or run that scenario directly",
            )
        node = out
        for part in path[:-1]:
            nxt = node.get(part)
            if nxt is None:
                nxt = {}
            elif not isinstance(nxt, dict):
                raise ScenarioError(".".join(path), f"'{part}' is not a table")
            else:
                nxt = dict(nxt)
            node[part] = nxt
            node = nxt
        changed = (
            len(path) == 2 and (path[0], path[1]) in _KIND_FIELDS and node.get(path[1]) != value
        )
        node[path[-1]] = value
        if changed:
            out[path[0]] = _drop_other_kinds(node, path[0], path[1])
    return out


def load_scenario(source: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, merge, override and validate: the resolved, typed scenario."""
    raw = load_raw(source)
    if overrides:
        raw = apply_overrides(raw, overrides)
    return validate(raw)


def resolve_table(raw: Mapping[str, Any], overrides: list[str] | None = None) -> Scenario:
    """A scenario given as a table (e.g. built in code, or a resolved scenario's
    :meth:`~Scenario.as_dict` with fields changed): ``base`` resolved (a preset name or a
    path relative to the current directory), ``overrides`` applied, validated."""
    if not isinstance(raw, Mapping):
        raise ScenarioError("<root>", f"must be a table, got {raw!r}")
    table = _resolve_base(dict(raw), None, 0)
    if overrides:
        table = apply_overrides(table, overrides)
    return validate(table)


def dumps(resolved: Scenario | Mapping[str, Any]) -> str:
    """The resolved scenario as TOML text (what ``coopmanip show`` prints)."""
    if isinstance(resolved, Scenario):
        resolved = resolved.as_dict()
    top = {k: v for k, v in resolved.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in resolved.items() if isinstance(v, dict)}
    return tomli_w.dumps({**top, **tables})


def scenario_hash(resolved: Scenario | Mapping[str, Any], seed: int | None = None) -> str:
    """Identity of a resolved scenario (and, if given, a seed): 16 hex digits of SHA-256.

    Computed over canonical JSON (sorted keys, no whitespace), so it does not depend on
    key order or on how the TOML was written; two scenarios that resolve to the same
    fields have the same hash. This is the key of a run in campaigns, in the network
    runtime's handshake and in provenance records. A :class:`Scenario` hashes as its
    :meth:`~Scenario.as_dict` (the resolved table), so the value does not depend on
    whether the caller holds the typed object or the table.
    """
    table = resolved.as_dict() if isinstance(resolved, Scenario) else dict(resolved)
    payload: dict[str, Any] = {"scenario": table}
    if seed is not None:
        payload["seed"] = int(seed)
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
