"""Checks of reference values (numbers, 3-vectors, tables) and :class:`ReferenceError`,
shared by :mod:`coopmanip.sim.reference` and the scenario's reference tables
(:mod:`coopmanip.scenario.raw`)."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from coopmanip.errors import CoopmanipError

__all__ = [
    "ReferenceError",
    "as_sequence",
    "check_table",
    "describe_value",
    "finite_number",
    "is_number",
    "vec3",
]


class ReferenceError(CoopmanipError):
    """An invalid reference description or parameter.

    The message starts with the dotted path of the offending field (e.g.
    ``reference.terms[1].amplitude``) and, where applicable, lists the allowed values.
    Note that this class shadows the builtin ``ReferenceError`` (a weakref error) inside
    this module; import it by its qualified name.
    """


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------


def is_number(v: Any) -> bool:
    """A real number that is not a bool."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def finite_number(v: Any, where: str) -> float:
    """A finite float, or a ReferenceError naming ``where``."""
    if not is_number(v):
        raise ReferenceError(f"{where}: expected a finite number, got {describe_value(v)}")
    x = float(v)
    if not math.isfinite(x):
        raise ReferenceError(f"{where}: expected a finite number, got {x!r}")
    return x


def describe_value(v: Any) -> str:
    """``"<type> <repr>"`` of a given value, cut to about 60 characters, for messages."""
    text = repr(v)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(v).__name__} {text}"


def as_sequence(v: Any, where: str, what: str) -> Sequence[Any]:
    """``v`` as a sequence (a list for an array), or a ReferenceError naming ``where`` and
    what was expected (``what``)."""
    if isinstance(v, np.ndarray):
        return list(v)
    if isinstance(v, str | bytes) or not isinstance(v, Sequence):
        raise ReferenceError(f"{where}: expected {what}, got {describe_value(v)}")
    return v


def vec3(v: Any, where: str) -> tuple[float, float, float]:
    """Three finite floats, or a ReferenceError naming ``where``."""
    seq = as_sequence(v, where, "3 numbers")
    if len(seq) != 3:
        raise ReferenceError(f"{where}: expected 3 numbers, got {len(seq)}")
    a, b, c = (finite_number(x, f"{where}[{k}]") for k, x in enumerate(seq))
    return (a, b, c)


def check_table(times: np.ndarray, values: np.ndarray, smoothing: float, where: str) -> None:
    """Raise :class:`ReferenceError` (field path ``where`` + name) unless ``times`` (s) are
    finite and strictly increasing, ``values`` (m/s, rad/s) finite of shape ``(len, 3)``
    and ``smoothing`` (s) finite, >= 0 and at most the shortest knot interval."""
    if times.ndim != 1 or times.size < 1:
        raise ReferenceError(f"{where}times: expected a non-empty 1-D array, got {times.shape}")
    if values.shape != (times.size, 3):
        raise ReferenceError(
            f"{where}values: expected shape ({times.size}, 3) (one row [vx, vy, omega] per "
            f"time), got {values.shape}"
        )
    for name, arr in (("times", times), ("values", values)):
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            idx = "".join(f"[{int(k)}]" for k in bad[0])
            raise ReferenceError(
                f"{where}{name}{idx}: expected a finite number, got {arr[tuple(bad[0])]!r}"
            )
    steps = np.diff(times)
    if steps.size and np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0)) + 1
        raise ReferenceError(
            f"{where}times[{k}]: times must be strictly increasing, got {times[k]!r} after "
            f"{times[k - 1]!r}"
        )
    if not math.isfinite(smoothing) or smoothing < 0.0:
        raise ReferenceError(
            f"{where}smoothing: expected a finite number >= 0 s, got {smoothing!r}"
        )
    # A relative slack of 1e-9 lets smoothing equal a nominal spacing that rounding made
    # a hair shorter (e.g. times 0, 0.1, 0.2, 0.3 with smoothing 0.1); such an overlap
    # is harmless (the left knot's blend is used there).
    if steps.size and smoothing > float(steps.min()) * (1.0 + 1e-9):
        raise ReferenceError(
            f"{where}smoothing: must not exceed the shortest knot interval "
            f"({float(steps.min())!r} s) so that blends do not overlap, got {smoothing!r}"
        )
