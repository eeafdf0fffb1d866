"""Desired twist references ``x^d(t)`` with exact time derivatives.

A reference is a function of time ``x^d(t) = [v_Cx^d, v_Cy^d, omega^d]`` (m/s, m/s, rad/s,
world frame W) together with its exact derivative ``xdot^d(t)`` (m/s^2, m/s^2, rad/s^2),
which the controllers of Prop. III.1 and Prop. IV.1 feed forward. Four building blocks:

- :class:`Constant` -- a constant twist;
- :class:`Sinusoid` -- ``x_k(t) = offset_k + amplitude_k sin(2 pi f_k t + phase_k)``;
- :class:`PiecewiseLinear` -- linear interpolation of a table, held constant outside it,
  optionally with C1 smoothed corners;
- :class:`Sum` -- the sum of references (also built by ``a + b``).

Every reference evaluates in numpy (:meth:`Reference.evaluate`) and compiles to flat arrays
(:meth:`Reference.to_arrays`) for :func:`eval_reference`, a ``numba.njit`` kernel used
inside the simulation loop (:mod:`coopmanip.sim.reference_kernel`; the value checks are in
:mod:`coopmanip.sim.reference_checks`; both re-exported here). Both paths perform the
same floating point operations in the same order, so they agree to rounding (the kernel
may fuse a product and a sum into one rounding, ``coopmanip._jit``: a sinusoid's value can
differ by a few ulps of its phase).

Scenario files describe references as TOML tables; the scenario package
(:mod:`coopmanip.scenario.raw`) validates them and builds these objects.
:func:`bound_xdot` bounds ``||xdot^d||`` over a time interval (for gain tuning, Sec. IV-C).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coopmanip.sim.reference_checks import (
    ReferenceError,
    as_sequence,
    check_table,
    describe_value,
    finite_number,
    is_number,
    vec3,
)
from coopmanip.sim.reference_kernel import (
    KIND_CONSTANT,
    KIND_PWL,
    KIND_SINUSOID,
    TERM_WIDTH,
    TWO_PI,
    eval_reference,
    reference_anchors,
)

__all__ = [
    "KIND_CONSTANT",
    "KIND_PWL",
    "KIND_SINUSOID",
    "TERM_WIDTH",
    "Constant",
    "PiecewiseLinear",
    "Reference",
    "ReferenceError",
    "Sinusoid",
    "Sum",
    "as_sequence",
    "bound_xdot",
    "describe_value",
    "eval_reference",
    "finite_number",
    "is_number",
    "reference_anchors",
    "vec3",
]

_CSV_COLUMNS = ("t", "vx", "vy", "omega")

_Rows = list[np.ndarray]  # term rows being collected by Reference.to_arrays
_Tables = list[np.ndarray]  # table parts being collected by Reference.to_arrays


def _as_time_array(t: float | np.ndarray) -> tuple[np.ndarray, bool]:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim > 1:
        raise ValueError(f"t: expected a scalar or a 1-D array of times, got shape {arr.shape}")
    return np.atleast_1d(arr), arr.ndim == 0


# --------------------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------------------


class Reference:
    """Base class of twist references ``x^d(t) = [v_Cx^d, v_Cy^d, omega^d]``.

    Subclasses are immutable. ``a + b`` builds a :class:`Sum` (nested sums are flattened;
    ``sum([a, b, c])`` also works).
    """

    def evaluate(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate the reference and its exact time derivative.

        Parameters
        ----------
        t : float or numpy.ndarray
            Time (s): a scalar or a 1-D array of K times.

        Returns
        -------
        x : numpy.ndarray
            ``x^d(t)`` (m/s, m/s, rad/s), shape (3,) for scalar ``t`` else (K, 3).
        xdot : numpy.ndarray
            ``xdot^d(t)`` (m/s^2, m/s^2, rad/s^2), same shape as ``x``.
        """
        tt, scalar = _as_time_array(t)
        x = np.zeros((tt.size, 3))
        xd = np.zeros((tt.size, 3))
        self._accumulate(tt, x, xd)
        if scalar:
            return x[0], xd[0]
        return x, xd

    def to_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flatten into the arrays read by :func:`eval_reference`.

        Returns
        -------
        terms : numpy.ndarray
            float64, shape (T, 12), one row per elementary term. Column 0 is the kind code
            (:data:`KIND_CONSTANT` 0, :data:`KIND_SINUSOID` 1, :data:`KIND_PWL` 2); the
            parameters follow in columns 1.. (unused columns are 0):

            - constant: ``value[3]`` (m/s, m/s, rad/s);
            - sinusoid: ``amplitude[3]``, ``frequency_hz[3]`` (Hz), ``phase[3]`` (rad); a
              non-zero offset is emitted as a separate constant row just before it;
            - piecewise linear: start index and number of knots in the shared table, and
              the smoothing width (s).
        table_t : numpy.ndarray
            float64, shape (P,): the knot times (s) of every piecewise-linear term,
            concatenated; a size-1 dummy ``[0.0]`` if there is none (so numba types stay
            fixed).
        table_x : numpy.ndarray
            float64, shape (P, 3): the matching knot values; a (1, 3) dummy if none.
        """
        rows: _Rows = []
        tables_t: _Tables = []
        tables_x: _Tables = []
        self._emit(rows, tables_t, tables_x)
        terms = np.zeros((len(rows), TERM_WIDTH))
        for r, row in enumerate(rows):
            terms[r, : row.size] = row
        if tables_t:
            table_t = np.ascontiguousarray(np.concatenate(tables_t), dtype=np.float64)
            table_x = np.ascontiguousarray(np.concatenate(tables_x), dtype=np.float64)
        else:
            table_t = np.zeros(1)
            table_x = np.zeros((1, 3))
        return terms, table_t, table_x

    # -- to be provided by subclasses -------------------------------------------------
    def _accumulate(self, t: np.ndarray, x: np.ndarray, xd: np.ndarray) -> None:
        """Add this reference's value and derivative at times ``t`` (K,) into ``x``, ``xd``."""
        raise NotImplementedError

    def _emit(self, rows: _Rows, tables_t: _Tables, tables_x: _Tables) -> None:
        """Append this reference's term rows (and table parts) in evaluation order."""
        raise NotImplementedError

    def _xdot_bounds(self, t0: float, t1: float) -> tuple[np.ndarray, float]:
        """(component-wise bound of |xdot_k| (3,), bound of ||xdot||) over [t0, t1]."""
        raise NotImplementedError

    # -- algebra ------------------------------------------------------------------------
    def __add__(self, other: object) -> Sum:
        if not isinstance(other, Reference):
            return NotImplemented
        left = self.terms if isinstance(self, Sum) else (self,)
        right = other.terms if isinstance(other, Sum) else (other,)
        return Sum(left + right)

    def __radd__(self, other: object) -> Reference:
        if isinstance(other, numbers.Number) and other == 0:  # builtin sum() starts at 0
            return self
        return NotImplemented


@dataclass(frozen=True)
class Constant(Reference):
    """A constant twist reference; its derivative is zero.

    Parameters
    ----------
    value : tuple of 3 float
        ``[v_Cx^d, v_Cy^d, omega^d]`` (m/s, m/s, rad/s), world frame.
    """

    value: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", vec3(self.value, "value"))

    def _accumulate(self, t: np.ndarray, x: np.ndarray, xd: np.ndarray) -> None:
        x += np.asarray(self.value)

    def _emit(self, rows: _Rows, tables_t: _Tables, tables_x: _Tables) -> None:
        rows.append(np.array([KIND_CONSTANT, *self.value], dtype=np.float64))

    def _xdot_bounds(self, t0: float, t1: float) -> tuple[np.ndarray, float]:
        return np.zeros(3), 0.0


@dataclass(frozen=True)
class Sinusoid(Reference):
    """Component-wise sinusoid ``x_k(t) = offset_k + amplitude_k sin(2 pi f_k t + phase_k)``.

    The derivative is ``xdot_k(t) = 2 pi f_k amplitude_k cos(2 pi f_k t + phase_k)``.

    Parameters
    ----------
    amplitude : tuple of 3 float
        Amplitudes (m/s, m/s, rad/s).
    frequency_hz : tuple of 3 float
        Frequencies f_k (Hz), >= 0.
    phase : tuple of 3 float, optional
        Phases (rad); default 0.
    offset : tuple of 3 float, optional
        Offsets (m/s, m/s, rad/s); default 0.
    """

    amplitude: tuple[float, float, float]
    frequency_hz: tuple[float, float, float]
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency_hz", "phase", "offset"):
            object.__setattr__(self, name, vec3(getattr(self, name), name))
        for k, f in enumerate(self.frequency_hz):
            if f < 0.0:
                raise ReferenceError(f"frequency_hz[{k}]: expected a number >= 0 Hz, got {f!r}")

    def _accumulate(self, t: np.ndarray, x: np.ndarray, xd: np.ndarray) -> None:
        a = np.asarray(self.amplitude)
        w = TWO_PI * np.asarray(self.frequency_hz)
        if any(self.offset):
            x += np.asarray(self.offset)
        arg = w * t[:, None] + np.asarray(self.phase)
        x += a * np.sin(arg)
        xd += (a * w) * np.cos(arg)

    def _emit(self, rows: _Rows, tables_t: _Tables, tables_x: _Tables) -> None:
        if any(self.offset):
            rows.append(np.array([KIND_CONSTANT, *self.offset], dtype=np.float64))
        rows.append(
            np.array(
                [KIND_SINUSOID, *self.amplitude, *self.frequency_hz, *self.phase],
                dtype=np.float64,
            )
        )

    def _xdot_bounds(self, t0: float, t1: float) -> tuple[np.ndarray, float]:
        comp = np.abs(TWO_PI * np.asarray(self.frequency_hz) * np.asarray(self.amplitude))
        return comp, float(np.linalg.norm(comp))


@dataclass(frozen=True, eq=False)
class PiecewiseLinear(Reference):
    """Linear interpolation of a table of twists, held constant outside the table.

    Without smoothing the reference is continuous but **not C1**: its derivative is
    piecewise constant (the segment slope; 0 before the first and after the last knot) and
    jumps at the knots, where the **right** derivative is returned. The paper's Props.
    III.1/IV.1 assume a C1 reference; use ``smoothing > 0`` for that.

    With ``smoothing = s > 0`` each corner (including those at the first and last knot,
    where the slope meets the held-constant ends) is replaced over ``[t_i - s/2, t_i + s/2]``
    by a blend whose derivative moves from the incoming slope ``a`` to the outgoing slope
    ``b`` along a smoothstep: ``xdot = a + (b - a)(3u^2 - 2u^3)``, ``u = (t - t_i + s/2)/s``.
    The reference is then C1 (indeed C2 in x) and its derivative is still exact. The
    smoothed curve cuts each corner: at the knot it differs from ``values[i]`` by
    ``3/32 (b - a) s``; outside the blend windows it equals the unsmoothed interpolant.

    Parameters
    ----------
    times : array_like, shape (P,)
        Knot times (s), strictly increasing, P >= 1.
    values : array_like, shape (P, 3)
        Twist at each knot ``[v_Cx^d, v_Cy^d, omega^d]`` (m/s, m/s, rad/s).
    smoothing : float, optional
        Width s (s) of the C1 blend around each knot; 0 (default) means none. Must not
        exceed the shortest knot interval.

    Notes
    -----
    ``times`` and ``values`` are stored as read-only float64 arrays; equality compares
    them element-wise.
    """

    times: np.ndarray
    values: np.ndarray
    smoothing: float = 0.0

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=np.float64)
        values = np.array(self.values, dtype=np.float64)
        if not is_number(self.smoothing):
            raise ReferenceError(
                f"smoothing: expected a number >= 0 s, got {describe_value(self.smoothing)}"
            )
        smoothing = float(self.smoothing)
        check_table(times, values, smoothing, "")
        times.flags.writeable = False
        values.flags.writeable = False
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "smoothing", smoothing)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PiecewiseLinear):
            return NotImplemented
        return (
            self.smoothing == other.smoothing
            and np.array_equal(self.times, other.times)
            and np.array_equal(self.values, other.values)
        )

    def __hash__(self) -> int:
        return hash((self.times.tobytes(), self.values.tobytes(), self.smoothing))

    # -- CSV ------------------------------------------------------------------------------
    def to_csv(self, path: str | Path, header: bool = True) -> None:
        """Write the table as CSV (``t, vx, vy, omega``), exactly round-tripping floats.

        Parameters
        ----------
        path : str or pathlib.Path
            Output file.
        header : bool, optional
            Write the ``t,vx,vy,omega`` header line (default True).

        Notes
        -----
        The smoothing width is not part of the file.
        """
        out = [",".join(_CSV_COLUMNS)] if header else []
        for t, v in zip(self.times, self.values, strict=True):
            out.append(",".join(repr(float(a)) for a in (t, *v)))
        Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")

    # -- evaluation -----------------------------------------------------------------------
    def _slopes_ext(self) -> np.ndarray:
        """Slopes with zero ends: row j is the slope of segment j - 1 (shape (P+1, 3))."""
        p = self.times.size
        ext = np.zeros((p + 1, 3))
        if p > 1:
            ext[1:p] = (self.values[1:] - self.values[:-1]) / (self.times[1:] - self.times[:-1])[
                :, None
            ]
        return ext

    def _accumulate(self, t: np.ndarray, x: np.ndarray, xd: np.ndarray) -> None:
        # Mirrors _accumulate_pwl (same operations, same order).
        times, vals = self.times, self.values
        p = times.size
        h = 0.5 * self.smoothing
        ext = self._slopes_ext()
        i = np.searchsorted(times, t, side="right") - 1  # last knot <= t; -1 if none
        vx = np.empty((t.size, 3))
        vd = np.zeros((t.size, 3))
        before = i < 0
        after = i >= p - 1
        mid = ~(before | after)
        vx[before] = vals[0]
        vx[after] = vals[p - 1]
        im = i[mid]
        s = ext[im + 1]
        vx[mid] = vals[im] + s * (t[mid] - times[im])[:, None]
        vd[mid] = s
        if h > 0.0:
            ic = np.clip(i, 0, p - 1)
            ic1 = np.clip(i + 1, 0, p - 1)
            in_left = (i >= 0) & (t - times[ic] < h)
            in_right = ~in_left & (i + 1 <= p - 1) & (times[ic1] - t < h)
            win = in_left | in_right
            j = np.where(in_left, ic, ic1)[win]
            d = t[win] - times[j]
            u = (d + h) / (2.0 * h)
            u2 = u * u
            u3 = u2 * u
            w1 = u3 - 0.5 * (u3 * u)
            w2 = 3.0 * u2 - 2.0 * u3
            sp = ext[j]
            ds = ext[j + 1] - sp
            vx[win] = vals[j] + sp * d[:, None] + (ds * (2.0 * h)) * w1[:, None]
            vd[win] = sp + ds * w2[:, None]
        x += vx
        xd += vd

    def _emit(self, rows: _Rows, tables_t: _Tables, tables_x: _Tables) -> None:
        start = sum(a.size for a in tables_t)
        rows.append(np.array([KIND_PWL, start, self.times.size, self.smoothing], dtype=np.float64))
        tables_t.append(np.asarray(self.times))
        tables_x.append(np.asarray(self.values))

    def _xdot_bounds(self, t0: float, t1: float) -> tuple[np.ndarray, float]:
        # xdot is a slope of a segment or (in a blend) a convex combination of two
        # adjacent ones; segment j influences [t_j - h, t_{j+1} + h].
        if self.times.size < 2:
            return np.zeros(3), 0.0
        h = 0.5 * self.smoothing
        slopes = self._slopes_ext()[1:-1]
        live = (self.times[:-1] - h <= t1) & (self.times[1:] + h >= t0)
        if not np.any(live):
            return np.zeros(3), 0.0
        s = slopes[live]
        return np.abs(s).max(axis=0), float(np.linalg.norm(s, axis=1).max())


@dataclass(frozen=True)
class Sum(Reference):
    """The sum of references: ``x^d = sum_j x_j^d`` and ``xdot^d = sum_j xdot_j^d``.

    Parameters
    ----------
    terms : tuple of Reference
        At least one term; nested sums are allowed (and flattened by
        :meth:`Reference.to_arrays`).
    """

    terms: tuple[Reference, ...]

    def __post_init__(self) -> None:
        terms = tuple(self.terms)
        if not terms:
            raise ReferenceError("terms: expected at least one reference")
        for k, term in enumerate(terms):
            if not isinstance(term, Reference):
                raise ReferenceError(
                    f"terms[{k}]: expected a Reference, got {describe_value(term)}"
                )
        object.__setattr__(self, "terms", terms)

    def _accumulate(self, t: np.ndarray, x: np.ndarray, xd: np.ndarray) -> None:
        for term in self.terms:
            term._accumulate(t, x, xd)

    def _emit(self, rows: _Rows, tables_t: _Tables, tables_x: _Tables) -> None:
        for term in self.terms:
            term._emit(rows, tables_t, tables_x)

    def _xdot_bounds(self, t0: float, t1: float) -> tuple[np.ndarray, float]:
        comp = np.zeros(3)
        total = 0.0
        for term in self.terms:
            c, n = term._xdot_bounds(t0, t1)
            comp += c
            total += n
        return comp, min(float(np.linalg.norm(comp)), total)


# --------------------------------------------------------------------------------------
# bounds
# --------------------------------------------------------------------------------------


def bound_xdot(ref: Reference, t0: float, t1: float) -> float:
    """An upper bound of ``||xdot^d(t)||`` over ``t0 <= t <= t1``.

    Sinusoids contribute ``|2 pi f_k A_k|`` per component (whatever the interval),
    piecewise-linear terms the largest absolute slope of the segments acting on the
    interval (blends included), constants 0. For a sum the smaller of ``||sum of the
    component bounds||`` and ``sum of the terms' norm bounds`` is returned. The bound is
    never below the true maximum; it is attained e.g. by a table without smoothing, or by a
    sinusoid whose components peak together within the interval.

    Parameters
    ----------
    ref : Reference
        The reference.
    t0, t1 : float
        Interval (s), ``t0 <= t1`` (infinite ends allowed).

    Returns
    -------
    float
        Bound (in the units of ``xdot^d``: m/s^2 and rad/s^2 mixed, Euclidean norm).
    """
    t0 = float(t0)
    t1 = float(t1)
    if math.isnan(t0) or math.isnan(t1) or t0 > t1:
        raise ValueError(f"bound_xdot: expected t0 <= t1, got t0 = {t0!r}, t1 = {t1!r}")
    comp, norm = ref._xdot_bounds(t0, t1)
    return min(float(np.linalg.norm(comp)), norm)
