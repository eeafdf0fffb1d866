"""Graphs by name: :func:`build_graph` (``kind`` and its parameters, as a scenario's
``[graph]`` table gives them) -> :class:`coopmanip.network.graph.CommGraph`.
Re-exported by :mod:`coopmanip.network.graph`."""

from __future__ import annotations

import numbers
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from coopmanip.network.connectivity import GraphError, check_int, check_n

if TYPE_CHECKING:
    from coopmanip.network.graph import CommGraph

__all__ = ["GRAPH_KINDS", "build_graph"]

#: Kinds accepted by :func:`build_graph`.
GRAPH_KINDS = ("line", "ring", "star", "complete", "grid", "disk", "edges", "random")

_KIND_PARAMS: dict[str, frozenset[str]] = {
    "line": frozenset(),
    "ring": frozenset(),
    "star": frozenset({"center"}),
    "complete": frozenset(),
    "grid": frozenset({"rows", "cols"}),
    "disk": frozenset({"points", "radius"}),
    "edges": frozenset({"edges"}),
    "random": frozenset({"p", "seed"}),
}


def build_graph(
    kind: str,
    n: int,
    *,
    points: npt.ArrayLike | None = None,
    radius: float | None = None,
    edges: Any = None,
    rows: int | None = None,
    cols: int | None = None,
    center: int = 0,
    p: float | None = None,
    seed: int | None = None,
) -> CommGraph:
    """Build a :class:`CommGraph` by name (used by the scenario layer).

    Parameters
    ----------
    kind : str
        One of :data:`GRAPH_KINDS`: ``"line"``, ``"ring"``, ``"star"`` (uses ``center``),
        ``"complete"``, ``"grid"`` (``rows`` and/or ``cols``; a missing one is inferred
        from ``n``; ``rows * cols`` must equal ``n``), ``"disk"`` (``points`` of shape
        ``(n, 2)`` and ``radius``), ``"edges"`` (``edges``), ``"random"`` (``p``,
        optional ``seed``).
    n : int
        Number of robots, ``>= 2``.

    Raises
    ------
    GraphError
        On an unknown kind (the message lists the allowed kinds), a missing, unused or
        out-of-range parameter (the message names it), or a disconnected graph.
    """
    if not isinstance(kind, str) or kind.strip().lower() not in GRAPH_KINDS:
        raise GraphError(f"graph kind must be one of {', '.join(GRAPH_KINDS)}; got kind={kind!r}")
    from coopmanip.network.graph import CommGraph  # graph.py re-exports build_graph

    kind = kind.strip().lower()
    n = check_n(n)
    given = {
        "points": points is not None,
        "radius": radius is not None,
        "edges": edges is not None,
        "rows": rows is not None,
        "cols": cols is not None,
        "center": not (isinstance(center, numbers.Integral) and center == 0),
        "p": p is not None,
        "seed": seed is not None,
    }
    unused = sorted(k for k, v in given.items() if v and k not in _KIND_PARAMS[kind])
    if unused:
        raise GraphError(f"parameter(s) {', '.join(unused)} not used by kind={kind!r}")

    if kind == "line":
        return CommGraph.line(n)
    if kind == "ring":
        return CommGraph.ring(n)
    if kind == "star":
        return CommGraph.star(n, center=center)
    if kind == "complete":
        return CommGraph.complete(n)
    if kind == "grid":
        return _grid(n, rows, cols)
    if kind == "disk":
        return _disk(n, points, radius)
    if kind == "edges":
        if edges is None:
            raise GraphError("edges graph needs edges (iterable of (i, j) pairs)")
        return CommGraph.from_edges(n, edges)
    # kind == "random"
    if p is None:
        raise GraphError("random graph needs p, the edge probability in (0, 1]")
    return CommGraph.random_connected(n, p, seed)


def _grid(n: int, rows: int | None, cols: int | None) -> CommGraph:
    """The ``rows x cols`` grid of ``n`` robots; a missing side is inferred from ``n``."""
    from coopmanip.network.graph import CommGraph

    if rows is None and cols is None:
        raise GraphError("grid needs rows and/or cols (rows * cols == n)")
    if rows is None:
        c = check_int(cols, "cols", 1)
        if n % c:
            raise GraphError(f"cols must divide n={n}, got cols={c}")
        rows = n // c
    elif cols is None:
        r = check_int(rows, "rows", 1)
        if n % r:
            raise GraphError(f"rows must divide n={n}, got rows={r}")
        cols = n // r
    g = CommGraph.grid(rows, cols)  # type: ignore[arg-type]  # both set above
    if g.n != n:
        raise GraphError(f"grid needs rows * cols == n={n}, got rows={rows}, cols={cols}")
    return g


def _disk(n: int, points: npt.ArrayLike | None, radius: float | None) -> CommGraph:
    """The disk graph of ``n`` robots at ``points`` (m) with communication ``radius`` (m)."""
    from coopmanip.network.graph import CommGraph

    if points is None or radius is None:
        missing = [k for k, v in (("points", points), ("radius", radius)) if v is None]
        raise GraphError(f"disk graph needs {' and '.join(missing)}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape != (n, 2):
        raise GraphError(f"points must have shape (n, 2) = ({n}, 2), got shape {pts.shape}")
    return CommGraph.disk(pts, radius)
