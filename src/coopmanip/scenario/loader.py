"""Load scenarios: from a TOML file, a shipped preset, ``base`` inheritance and overrides.

A scenario may say ``base = "paper-n10"`` (a preset name or a path relative to the file):
its tables are deep-merged over the base's. ``--set dotted.key=value`` overrides are
applied last; the value is parsed as a TOML literal (``3``, ``0.2``, ``"line"``,
``[1, 2]``, ``true``) and, failing that, taken as a string.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from coopmanip.errors import ScenarioError
from coopmanip.scenario.schema import validate

__all__ = [
    "list_presets",
    "load_raw",
    "load_scenario",
    "apply_overrides",
    "parse_override",
    "dumps",
    "scenario_hash",
]

_PRESET_PKG = "coopmanip.scenario.presets"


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
        raise ScenarioError(origin, f"is not valid TOML: {exc}") from None


def _read_preset(name: str) -> dict[str, Any] | None:
    entry = resources.files(_PRESET_PKG).joinpath(f"{name}.toml")
    if not entry.is_file():
        return None
    return _parse(entry.read_text(encoding="utf-8"), f"preset {name}")


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k != "reference":
            out[k] = _deep_merge(out[k], v)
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


def _resolve_base(raw: dict[str, Any], here: Path | None, depth: int) -> dict[str, Any]:
    if "reference" in raw:
        raw = {**raw, "reference": _absolute_csv(raw["reference"], here)}
    base = raw.get("base")
    if base is None:
        return raw
    if depth > 8:
        raise ScenarioError("base", "too many nested 'base' scenarios (a cycle?)")
    if not isinstance(base, str):
        raise ScenarioError("base", f"must be a preset name or a path, got {base!r}")
    parent = _read_preset(base)
    parent_dir = None
    if parent is None:
        p = Path(base) if here is None else (here / base)
        if not p.is_file():
            raise ScenarioError("base", f"no preset or file named {base!r}")
        parent = _parse(p.read_text(encoding="utf-8"), str(p))
        parent_dir = p.parent
    parent = _resolve_base(parent, parent_dir, depth + 1)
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
        raw, here = _parse(p.read_text(encoding="utf-8"), str(p)), p.parent
    return _resolve_base(raw, here, 0)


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
        node[path[-1]] = value
    return out


def load_scenario(source: str | Path, overrides: list[str] | None = None) -> dict[str, Any]:
    """Read, merge, override and validate: the resolved scenario dict."""
    raw = load_raw(source)
    if overrides:
        raw = apply_overrides(raw, overrides)
    return validate(raw)


def dumps(resolved: dict[str, Any]) -> str:
    """The resolved scenario as TOML text (what ``coopmanip show`` prints)."""
    top = {k: v for k, v in resolved.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in resolved.items() if isinstance(v, dict)}
    return tomli_w.dumps({**top, **tables})


def scenario_hash(resolved: dict[str, Any], seed: int | None = None) -> str:
    """Identity of a resolved scenario (and, if given, a seed): 16 hex digits of SHA-256.

    Computed over canonical JSON (sorted keys, no whitespace), so it does not depend on
    key order or on how the TOML was written; two scenarios that resolve to the same
    fields have the same hash. This is the key of a run in campaigns, in the network
    runtime's handshake and in provenance records.
    """
    payload = {"scenario": resolved}
    if seed is not None:
        payload["seed"] = int(seed)
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
