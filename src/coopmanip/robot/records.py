"""Declarative tables of the fixed-size float64 records (``robot/layout.py``,
``estimation/layout.py``).

A record (cfg, state, meas, msg, task, and the sub-records repeated inside state: the
per-edge block and the ring-buffer slot) is declared once as a list of rows in slot order:

- :class:`Field` ``(name, width, unit, doc)``: ``width`` consecutive float64 slots; its
  index is the sum of the widths before it, so fields cannot overlap or leave gaps;
- :class:`Reserved` ``(width, doc)``: slots deliberately left unused (named holes);
- :class:`Overlay` ``(base, rows)``: fields that reuse the slots of the field ``base`` while
  it is not in use (its ``rows`` are laid out from ``base``'s index and must fit in it);
- :class:`Codes`: named integer values stored in a slot (controller kind, stage, flags).

A :class:`Segment` is the part of a record one module owns, from a start index; a
:class:`Record` is its segments, which must tile ``[0, size)`` exactly. Every check raises
:class:`LayoutError` at import (not ``assert``: it holds under ``python -O`` too).

The layout modules keep their indices as plain ``NAME = value`` integers (numba folds
module-level ints into the compiled code; mypy and readers see them) and call
:func:`check_constants` at import: each constant must equal its table's index, and every
UPPERCASE integer of the module must come from a table, so a constant cannot drift from
its row. :func:`tables_hash` is the hash of the tables; :meth:`Record.dtype` is a numpy
structured view of a record for debugging and the docs.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "Codes",
    "Field",
    "LayoutError",
    "Overlay",
    "Record",
    "Reserved",
    "Segment",
    "check_constants",
    "tables_hash",
]


class LayoutError(RuntimeError):
    """A record table is inconsistent (overlap, gap, size) or disagrees with a constant.

    A defect of the package, not of the user's input: raised at import."""


@dataclass(frozen=True)
class Field:
    """``width`` consecutive float64 slots named ``name`` (the index constant's name).

    ``unit`` is the SI unit of the values ("" when dimensionless, a code or a count);
    ``sub`` is the record repeated ``width // sub.size`` times in these slots, if any;
    ``shape`` the numpy shape of the slots in :meth:`Record.dtype` (default ``(width,)``)."""

    name: str
    width: int
    unit: str
    doc: str
    sub: Record | None = None
    shape: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Reserved:
    """``width`` slots left unused on purpose."""

    width: int
    doc: str = "unused"


@dataclass(frozen=True)
class Overlay:
    """Fields that reuse the slots of field ``base`` (laid out from its index)."""

    base: str
    rows: tuple[Field, ...]
    doc: str = ""


@dataclass(frozen=True)
class Codes:
    """Named integer values (not indices) stored in a slot: ``values`` maps name -> value."""

    name: str
    values: Mapping[str, int]
    doc: str = ""


Row = Field | Reserved | Overlay


@dataclass(frozen=True)
class Slot:
    """Where a field ended up: index, width and the row that declared it."""

    index: int
    width: int
    field: Field
    overlay_of: str | None = None


@dataclass(frozen=True)
class Segment:
    """The rows one module owns in a record, from index ``start`` on."""

    record: str
    start: int
    rows: tuple[Row, ...]
    slots: dict[str, Slot] = field(init=False, compare=False, repr=False)
    end: int = field(init=False, compare=False)

    def __post_init__(self) -> None:
        slots: dict[str, Slot] = {}
        i = self.start
        for row in self.rows:
            if isinstance(row, Field | Reserved) and row.width <= 0:
                raise LayoutError(f"{self.record}: a row has width {row.width} (must be > 0)")
            if isinstance(row, Field):
                _add(slots, self.record, Slot(i, row.width, row))
                i += row.width
            elif isinstance(row, Reserved):
                i += row.width
            else:
                base = slots.get(row.base)
                if base is None:
                    raise LayoutError(
                        f"{self.record}: overlay on {row.base!r}, which is not a field above it"
                    )
                j = base.index
                for f in row.rows:
                    _add(slots, self.record, Slot(j, f.width, f, overlay_of=row.base))
                    j += f.width
                if j > base.index + base.width:
                    raise LayoutError(
                        f"{self.record}: the overlay on {row.base} takes {j - base.index} "
                        f"slots, {row.base} has {base.width}"
                    )
        object.__setattr__(self, "slots", slots)
        object.__setattr__(self, "end", i)

    def index(self) -> dict[str, int]:
        """name -> index of every field of the segment."""
        return {name: s.index for name, s in self.slots.items()}


def _add(slots: dict[str, Slot], record: str, slot: Slot) -> None:
    if slot.field.name in slots:
        raise LayoutError(f"{record}: field {slot.field.name} is declared twice")
    if slot.field.sub is not None and slot.width % slot.field.sub.size:
        raise LayoutError(
            f"{record}: {slot.field.name} has width {slot.width}, not a multiple of "
            f"{slot.field.sub.name}'s size {slot.field.sub.size}"
        )
    slots[slot.field.name] = slot


@dataclass(frozen=True)
class Record:
    """A fixed-size float64 record of ``size`` slots made of ``segments``.

    The segments, in order, must tile ``[0, size)``: each starts where the previous one
    ended and the last ends at ``size`` (unused slots are :class:`Reserved` rows).
    ``size_name`` is the name of the module constant that holds ``size``."""

    name: str
    size: int
    segments: tuple[Segment, ...]
    size_name: str = ""

    def __post_init__(self) -> None:
        at = 0
        for seg in self.segments:
            if seg.start != at:
                what = "overlaps" if seg.start < at else "leaves a gap before"
                raise LayoutError(
                    f"{self.name}: the segment at {seg.start} {what} index {at} "
                    "(declare unused slots with Reserved)"
                )
            at = seg.end
        if at != self.size:
            raise LayoutError(
                f"{self.name}: the fields end at {at}, the record has {self.size} slots"
                + (" (does not fit)" if at > self.size else " (declare the rest Reserved)")
            )
        names: set[str] = set()
        for seg in self.segments:
            dup = names & set(seg.slots)
            if dup:
                raise LayoutError(f"{self.name}: field(s) {sorted(dup)} declared twice")
            names |= set(seg.slots)

    @property
    def slots(self) -> dict[str, Slot]:
        """name -> :class:`Slot` of every field, in slot order."""
        out: dict[str, Slot] = {}
        for seg in self.segments:
            out.update(seg.slots)
        return out

    def dtype(self) -> np.dtype:
        """numpy structured dtype of the record (overlays included: they share bytes).

        ``arr.view(rec.dtype())[0]`` shows a float64 record field by field; a field with
        a sub-record is an array of that record's dtype."""
        names: list[str] = []
        formats: list[Any] = []
        offsets: list[int] = []
        for name, s in self.slots.items():
            names.append(name)
            if s.field.sub is not None:
                formats.append((s.field.sub.dtype(), (s.width // s.field.sub.size,)))
            elif s.field.shape is not None:
                formats.append((np.float64, s.field.shape))
            elif s.width == 1:
                formats.append(np.dtype(np.float64))
            else:
                formats.append((np.float64, (s.width,)))
            offsets.append(8 * s.index)
        spec: dict[str, Any] = {
            "names": names,
            "formats": formats,
            "offsets": offsets,
            "itemsize": 8 * self.size,
        }
        return np.dtype(spec)  # type: ignore[call-overload]

    def canonical(self) -> str:
        """Text that identifies the layout: size, then ``name@index:width`` per field."""
        fields = ",".join(f"{n}@{s.index}:{s.width}" for n, s in self.slots.items())
        return f"{self.name}[{self.size}]({fields})"

    def describe(self) -> list[tuple[str, int, int, str, str]]:
        """(name, index, width, unit, doc) per field, for the docs."""
        return [(n, s.index, s.width, s.field.unit, s.field.doc) for n, s in self.slots.items()]


def tables_hash(records: Sequence[Record], codes: Sequence[Codes]) -> str:
    """16 hex digits of SHA-256 over the records' :meth:`Record.canonical` texts and the
    named codes (name and value)."""
    parts = [r.canonical() for r in records]
    parts += [f"{c.name}({','.join(f'{k}={v}' for k, v in c.values.items())})" for c in codes]
    return hashlib.sha256(";".join(parts).encode("ascii")).hexdigest()[:16]


def check_constants(
    module: str,
    namespace: Mapping[str, object],
    segments: Iterable[Segment],
    records: Iterable[Record] = (),
    codes: Iterable[Codes] = (),
    sizes: Mapping[str, int] | None = None,
) -> None:
    """Raise :class:`LayoutError` unless the module's plain constants are its tables.

    Every field of ``segments`` must be a module constant equal to its index; every
    record's ``size_name`` equal to its size; every code equal to its value; every entry
    of ``sizes`` (other widths: counts, segment ends) as given. Conversely every
    UPPERCASE ``int`` of ``namespace`` must be one of these."""
    expected: dict[str, int] = {}
    for seg in segments:
        expected.update(seg.index())
    for rec in records:
        if rec.size_name:
            expected[rec.size_name] = rec.size
    for c in codes:
        expected.update(c.values)
    expected.update(sizes or {})
    wrong = [
        f"{n} = {namespace.get(n)!r} (table: {v})"
        for n, v in expected.items()
        if namespace.get(n) != v or isinstance(namespace.get(n), bool)
    ]
    extra = [
        n
        for n, v in namespace.items()
        if n.isupper() and isinstance(v, int) and not isinstance(v, bool) and n not in expected
    ]
    if wrong or extra:
        raise LayoutError(
            f"{module}: constants disagree with the record tables: "
            + "; ".join(wrong + [f"{n} is in no table (add a row)" for n in extra])
        )
