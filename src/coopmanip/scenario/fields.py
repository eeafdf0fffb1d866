"""Field types and helpers of the scenario models: the constraints live in pydantic's
metadata (the JSON Schema and the messages of :mod:`coopmanip.scenario.schema` both read
them from there); units go in the description (``[m]``) and in ``x-unit``."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, FiniteFloat

__all__ = [
    "FrozenModel",
    "Int",
    "Vec2",
    "Vec3",
    "Points",
    "Pair",
    "Edges",
    "Floats",
    "describe",
    "integer",
    "integral",
    "listlike",
    "num",
    "section",
    "with_tag",
]


def integral(v: Any) -> Any:
    """An integral float (``3.0``) is the integer it names; anything else is left as is."""
    if isinstance(v, float) and not isinstance(v, bool) and v.is_integer():
        return int(v)
    return v


def listlike(v: Any) -> Any:
    """TOML arrays (lists) become tuples, so that the models are immutable."""
    return tuple(v) if isinstance(v, list) else v


def describe(doc: str, unit: str) -> str:
    return f"{doc} [{unit}]" if unit else doc


def num(
    default: Any = ...,
    doc: str = "",
    unit: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """A finite float field (unit in the description and in ``x-unit``)."""
    extra: Any = {"x-unit": unit} if unit else None
    return Field(  # type: ignore[misc]  # (mypy gives up on the overloads' unions)
        default, description=describe(doc, unit), gt=gt, ge=ge, lt=lt, le=le,
        allow_inf_nan=False, json_schema_extra=extra,
    )  # fmt: skip


def integer(
    default: Any = ..., doc: str = "", *, ge: int | None = None, le: int | None = None
) -> Any:
    """An integer field (an integral float such as ``3.0`` is accepted as ``3``)."""
    return Field(default, description=doc, ge=ge, le=le)


Int = Annotated[int, BeforeValidator(integral)]
Vec2 = Annotated[tuple[FiniteFloat, FiniteFloat], BeforeValidator(listlike)]
Vec3 = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat], BeforeValidator(listlike)]
Points = Annotated[tuple[Vec2, ...], BeforeValidator(listlike), Field(min_length=1)]
Pair = Annotated[tuple[int, int], BeforeValidator(listlike)]
Edges = Annotated[tuple[Pair, ...], BeforeValidator(listlike)]
Floats = Annotated[tuple[FiniteFloat, ...], BeforeValidator(listlike)]


class FrozenModel(BaseModel):
    """Frozen, strict (no string-to-number coercion), unknown keys refused."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)


def section() -> Any:
    """A sub-table that may be absent (then all its defaults)."""
    return Field(default_factory=dict, validate_default=True)


def with_tag(key: str, default: str) -> Any:
    """Before-validator of a tagged union whose tag may be omitted (then ``default``)."""

    def fill(v: Any) -> Any:
        if isinstance(v, dict) and key not in v:
            return {key: default, **v}
        return v

    return BeforeValidator(fill)
