"""The one way from a raw scenario table to a typed :class:`~coopmanip.scenario.models.Scenario`.

``validate(raw) -> Scenario`` checks every field (through the pydantic models of
:mod:`coopmanip.scenario.models`, which delegate the reference table and the cross-field
rules to :mod:`coopmanip.scenario.raw`) and fills every default. Errors are
:class:`coopmanip.errors.ScenarioError` with a one-line message naming the dotted field,
what is allowed and what was given; pydantic's own (multi-line) error text never reaches a
user. Unknown keys are errors (a typo must not be ignored).

:func:`json_schema` is the JSON Schema of a scenario file (``coopmanip schema``).
"""

from __future__ import annotations

import json
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import annotated_types as at
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from coopmanip.errors import CoopmanipError, ScenarioError
from coopmanip.scenario.models import KIND_TAGS, Scenario

__all__ = ["validate", "json_schema", "SCHEMA_ID"]

#: ``$id`` of the emitted JSON Schema
SCHEMA_ID = "https://coopmanip.invalid/scenario.schema.json"

_KIND_WORD = {"shape": "shape", "kind": "graph kind", "type": "reference type"}


def validate(raw: Any) -> Scenario:
    """Validate a raw scenario table (after ``base`` merging) into a :class:`Scenario`.

    Raises :class:`ScenarioError` (one line: field, what is allowed, what was given)."""
    if not isinstance(raw, dict):
        raise ScenarioError("<root>", f"must be a table, got {raw!r}")
    try:
        return Scenario.model_validate(raw)
    except ValidationError as exc:
        raise _translate(exc, raw) from None


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a scenario file, generated from the models.

    It describes the input: fields with defaults may be omitted, tagged sections
    (``load.shape``, ``graph.kind``, ``reference.type``) carry a ``discriminator``. A
    ``base`` key (a preset or file to inherit from) is allowed at the top level; with it,
    the top-level required fields may come from the base (``if``/``else``). A section
    that a file only partly overrides (e.g. ``[load]`` with ``mass`` alone over a base)
    is checked as if complete: the schema cannot see the base."""
    schema = Scenario.model_json_schema(mode="validation")
    schema["properties"] = {
        "base": {"type": "string", "description": "preset or file this scenario extends"},
        **schema["properties"],
    }
    # a file with a ``base`` may leave the base's required fields out
    required = schema.pop("required", [])
    schema["if"] = {"required": ["base"]}
    schema["else"] = {"required": required}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        **schema,
    }


def json_schema_text() -> str:
    """:func:`json_schema` as indented JSON text."""
    return json.dumps(json_schema(), indent=2, sort_keys=False) + "\n"


# --------------------------------------------------------------------------------------
# pydantic errors -> one-line ScenarioError
# --------------------------------------------------------------------------------------


class _Where:
    """Where an error's ``loc`` points: the dotted path, the model field there, the raw
    value given, and the tagged-union member it is in (if any)."""

    def __init__(self) -> None:
        self.path = ""
        self.field: FieldInfo | None = None
        self.owner: type[BaseModel] | None = None
        self.tag: tuple[str, str] | None = None  # (tag key, tag value) of the member
        self.union: tuple[type[BaseModel], ...] = ()  # members of that tagged union
        self.value: Any = None
        self.inner: Any = None  # annotation at the loc (after the field)
        self.index_depth = 0
        self.whole: Any = None  # the raw value of the whole field


def _strip(tp: Any) -> Any:
    """``tp`` without ``Annotated`` and without ``| None``."""
    while True:
        if get_origin(tp) is Annotated:
            tp = get_args(tp)[0]
            continue
        if get_origin(tp) in (Union, types.UnionType):
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp


def _members(tp: Any) -> tuple[Any, ...]:
    tp = _strip(tp)
    if get_origin(tp) in (Union, types.UnionType):
        return tuple(_strip(a) for a in get_args(tp) if a is not type(None))
    return ()


def _tag_of(cls: Any) -> tuple[str, str] | None:
    if not (isinstance(cls, type) and issubclass(cls, BaseModel)):
        return None
    for key in ("shape", "kind", "type"):
        f = cls.model_fields.get(key)
        if f is not None and get_origin(f.annotation) is Literal:
            args = get_args(f.annotation)
            if len(args) == 1:
                return key, str(args[0])
    return None


def _locate(loc: tuple[Any, ...], raw: Any) -> _Where:
    w = _Where()
    parts: list[str] = []
    tp: Any = Scenario
    value: Any = raw
    for el in loc:
        cur = _strip(tp)
        members = _members(cur)
        if members:
            tagged = [m for m in members if _tag_of(m) and _tag_of(m)[1] == el]  # type: ignore[index]
            if tagged:
                w.tag = _tag_of(tagged[0])
                w.union = tuple(m for m in members if isinstance(m, type))
                tp = tagged[0]
                continue
            # a plain union (one number or a list of them): the member is named by its
            # type in the loc, not by a key of the input
            seq = [m for m in members if get_origin(m) is tuple]
            other = [m for m in members if get_origin(m) is not tuple]
            tp = (seq if "tuple" in str(el) else other or seq)[0]
            continue
        if isinstance(cur, type) and issubclass(cur, BaseModel):
            name = str(el)
            parts.append(name)
            w.owner, w.field = cur, cur.model_fields.get(name)
            w.index_depth = 0
            if isinstance(value, dict) and name in value:
                value = value[name]
            else:
                value = None
            w.whole = value
            tp = w.field.annotation if w.field is not None else Any
            if w.field is not None and tp is not None:
                tp = _field_type(w.field)
            continue
        if isinstance(el, int):
            parts[-1] = f"{parts[-1]}[{el}]" if parts else f"[{el}]"
            w.index_depth += 1
            value = value[el] if isinstance(value, list | tuple) and el < len(value) else None
            args = get_args(cur)
            tp = (
                args[0]
                if len(args) == 2 and args[1] is Ellipsis
                else (args[el] if el < len(args) else Any)
            )
            continue
        # unexpected loc element (a union member label): keep the type
    w.path = ".".join(parts)
    w.value, w.inner = value, tp
    return w


def _field_type(f: FieldInfo) -> Any:
    ann = f.annotation
    if f.metadata:
        return Annotated[(ann, *f.metadata)]  # type: ignore[misc]
    return ann


def _bounds(f: FieldInfo | None, tp: Any) -> list[Any]:
    meta: list[Any] = list(f.metadata) if f is not None else []
    t = tp
    while get_origin(t) is Annotated:
        meta += list(get_args(t)[1:])
        t = get_args(t)[0]
    for a in get_args(_strip_none(t)):
        if get_origin(a) is Annotated:
            meta += list(get_args(a)[1:])
    out: list[Any] = []
    for m in meta:
        if isinstance(m, at.Gt | at.Ge | at.Lt | at.Le):
            out.append(m)
        elif isinstance(m, FieldInfo):
            out += [x for x in m.metadata if isinstance(x, at.Gt | at.Ge | at.Lt | at.Le)]
    return out


def _strip_none(tp: Any) -> Any:
    if get_origin(tp) in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _num_text(x: float, integer: bool) -> str:
    return str(int(x)) if integer else f"{x:g}"


def _range_text(bounds: list[Any], integer: bool, unit: str) -> str:
    lo: Any = None
    hi: Any = None
    lo_open = hi_open = False
    for b in bounds:
        if isinstance(b, at.Gt):
            lo, lo_open = b.gt, True
        elif isinstance(b, at.Ge):
            lo = b.ge
        elif isinstance(b, at.Lt):
            hi, hi_open = b.lt, True
        elif isinstance(b, at.Le):
            hi = b.le
    parts = []
    if lo is not None and hi is not None:
        lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
        parts.append(f"in {lb}{_num_text(lo, integer)}, {_num_text(hi, integer)}{rb}")  # type: ignore[arg-type]
    elif lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {_num_text(lo, integer)}")  # type: ignore[arg-type]
    elif hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {_num_text(hi, integer)}")  # type: ignore[arg-type]
    text = " ".join(parts) + (f" {unit}" if unit else "")
    return text.strip()


def _unit(f: FieldInfo | None) -> str:
    extra = f.json_schema_extra if f is not None else None
    return str(extra.get("x-unit", "")) if isinstance(extra, dict) else ""


def _base_kind(tp: Any) -> str:
    """``float``, ``int``, ``bool``, ``str``, ``literal``, ``vecN``, ``seq`` or ``model``."""
    t = _strip(tp)
    members = _members(t)
    if members and all(m in (int, float) for m in members):
        return "float"
    if members:
        return "float" if float in members else "other"
    if t is bool:
        return "bool"
    if t is int:
        return "int"
    if t is float:
        return "float"
    if t is str:
        return "str"
    if get_origin(t) is Literal:
        return "literal"
    if get_origin(t) is tuple:
        args = get_args(t)
        if len(args) == 2 and args[1] is Ellipsis:
            return "seq"
        return f"vec{len(args)}"
    if isinstance(t, type) and issubclass(t, BaseModel):
        return "model"
    return "other"


def _allowed_keys(w: _Where) -> str:
    keys: set[str] = set()
    for m in w.union or ((w.owner,) if w.owner is not None else ()):
        if m is not None:
            keys |= set(m.model_fields)
    if w.owner is Scenario:
        keys.add("base")
    return ", ".join(sorted(keys))


def _plausible(err: Any, raw: Any) -> bool:
    """False for the error of a union member that does not match the kind of value given
    (a list given where one number or a list of numbers is allowed: the list's error)."""
    loc = tuple(err["loc"])
    for i, el in enumerate(loc):
        if isinstance(el, str) and ("-" in el or "[" in el):
            given = raw_at(raw, loc[:i])
            return ("tuple" in el) == isinstance(given, list | tuple)
    return True


def _translate(exc: ValidationError, raw: Any) -> CoopmanipError:
    errors = exc.errors(include_url=False)
    err = next((e for e in errors if _plausible(e, raw)), errors[0])
    ctx = err.get("ctx") or {}
    inner = ctx.get("error")
    if isinstance(inner, CoopmanipError):
        return inner
    loc = tuple(err["loc"])
    kind = err["type"]
    w = _locate(loc, raw)
    path = w.path or "<root>"
    got = w.value
    if kind == "union_tag_invalid":
        key = str(ctx.get("discriminator", "")).strip("'")
        section = path
        tags = KIND_TAGS.get((section, key), ())
        given = raw_at(raw, (*[p for p in loc if isinstance(p, str | int)], key))
        allowed = ", ".join(repr(t) for t in tags)
        if not isinstance(given, str):
            return ScenarioError(f"{section}.{key}", f"must be a string, got {given!r}")
        return ScenarioError(f"{section}.{key}", f"must be one of {allowed}, got {given!r}")
    if kind in ("model_type", "model_attributes_type", "dict_type") or (
        kind == "union_tag_not_found"
    ):
        return ScenarioError(path, f"must be a table, got {got!r}")
    if kind == "missing" and w.index_depth == 0:
        if w.tag is not None and _owns(w, path.rsplit(".", 1)[-1]):
            key, tag = w.tag
            return ScenarioError(path, f"is required for {_KIND_WORD[key]} '{tag}'")
        return ScenarioError(path, "is required")
    if kind == "extra_forbidden":
        name = path.rsplit(".", 1)[-1]
        if w.tag is not None and any(name in m.model_fields for m in w.union):
            key, tag = w.tag
            return ScenarioError(path, f"does not apply to {_KIND_WORD[key]} '{tag}'")
        return ScenarioError(path, f"unknown key (allowed here: {_allowed_keys(w)})")
    return _value_error(w, path, kind, got)


def _owns(w: _Where, name: str) -> bool:
    """The field belongs to some members of the tagged union, not to all."""
    has = [name in m.model_fields for m in w.union]
    return any(has) and not all(has)


def raw_at(raw: Any, loc: tuple[Any, ...]) -> Any:
    """The raw value at ``loc`` (keys and indices; other elements skipped), or None."""
    v = raw
    for el in loc:
        if isinstance(v, dict) and isinstance(el, str):
            if el in v:
                v = v[el]
            continue
        if isinstance(v, list | tuple) and isinstance(el, int) and el < len(v):
            v = v[el]
    return v


def _value_error(w: _Where, path: str, kind: str, got: Any) -> ScenarioError:
    f = w.field
    field_tp = _field_type(f) if f is not None else w.inner
    base = _base_kind(field_tp)
    if w.index_depth == 0:
        return _scalar_message(path, base, field_tp, f, got)
    # inside a list-valued field: point at the element for lists of points or pairs
    outer = path.split("[")[0]
    whole = w.whole
    if base in ("vec2", "vec3"):
        dim = int(base[-1])
        return _vec_message(outer, dim, whole)
    elem = _strip(get_args(_strip(field_tp))[0]) if base == "seq" else None
    if elem is not None and get_origin(elem) is tuple:
        dims = get_args(elem)
        first = path[: path.index("]") + 1]
        item = _item(whole, first)
        if all(_strip(d) is int for d in dims):
            return ScenarioError(first, f"must be a pair of integers, got {item!r}")
        if w.index_depth >= 1:
            return _vec_message(first, len(dims), item)
    if base in ("float", "other", "seq"):
        bounds = _bounds(f, field_tp)
        rng = _range_text(bounds, False, _unit(f))
        return ScenarioError(
            path, f"must be a finite number{' ' + rng if rng else ''}, got {got!r}"
        )
    return ScenarioError(path, f"is not allowed: {got!r}")


def _item(whole: Any, first: str) -> Any:
    try:
        i = int(first[first.rindex("[") + 1 : -1])
        return whole[i]
    except (TypeError, ValueError, IndexError, KeyError):
        return None


def _vec_message(path: str, dim: int, v: Any) -> ScenarioError:
    if isinstance(v, list | tuple) and len(v) == dim and all(_is_num(x) for x in v):
        return ScenarioError(path, f"must contain finite numbers, got {list(v)!r}")
    return ScenarioError(path, f"must be a list of {dim} numbers, got {v!r}")


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _scalar_message(path: str, base: str, tp: Any, f: FieldInfo | None, got: Any) -> ScenarioError:
    if base in ("float", "int"):
        integer = base == "int"
        if _is_num(got) and not integer:
            got = float(got)  # as the value was read: a number of the field's kind
        elif integer and isinstance(got, float) and got.is_integer():
            got = int(got)
        what = "an integer" if integer else "a finite number"
        rng = _range_text(_bounds(f, tp), integer, _unit(f))
        return ScenarioError(path, f"must be {what}{' ' + rng if rng else ''}, got {got!r}")
    if base == "bool":
        return ScenarioError(path, f"must be true or false, got {got!r}")
    if base == "str":
        return ScenarioError(path, f"must be a string, got {got!r}")
    if base == "literal":
        if not isinstance(got, str):
            return ScenarioError(path, f"must be a string, got {got!r}")
        allowed = ", ".join(repr(c) for c in get_args(_strip(tp)))
        return ScenarioError(path, f"must be one of {allowed}, got {got!r}")
    if base in ("vec2", "vec3"):
        return _vec_message(path, int(base[-1]), got)
    if base == "seq":
        elem = _strip(get_args(_strip(tp))[0])
        if get_origin(elem) is tuple and all(_strip(d) is int for d in get_args(elem)):
            return ScenarioError(path, f"must be a list of [i, j] index pairs, got {got!r}")
        if get_origin(elem) is tuple:
            return ScenarioError(path, f"must be a non-empty list of [x, y] points, got {got!r}")
        return ScenarioError(path, f"must be a list of numbers, got {got!r}")
    if base == "model":
        return ScenarioError(path, f"must be a table, got {got!r}")
    return ScenarioError(path, f"is not allowed: {got!r}")
