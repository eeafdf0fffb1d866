"""Checks of graph input (node counts, edge lists) and connectivity (components, the
radius a disk graph needs), with :class:`GraphError`; used by
:mod:`coopmanip.network.graph` and :mod:`coopmanip.network.kinds`."""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # scipy is imported where it is used (seconds of CPU per process)
    import scipy.sparse as sp

from coopmanip.errors import CoopmanipError

__all__ = [
    "FloatArray",
    "GraphError",
    "IntArray",
    "connected_components",
    "adjacency",
    "as_edge_array",
    "check_int",
    "check_n",
    "check_real",
    "disconnected_message",
    "emst_longest_edge",
    "format_component",
    "round_up_sig",
]

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

_MAX_LISTED_COMPONENTS = 5
_MAX_LISTED_MEMBERS = 8


class GraphError(CoopmanipError):
    """Invalid communication graph or graph parameter (disconnected, bad ``n``, ...)."""


def check_int(value: Any, name: str, minimum: int) -> int:
    """Return ``value`` as ``int`` if it is an integer ``>= minimum``, else raise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise GraphError(f"{name} must be an integer >= {minimum}, got {name}={value!r}")
    ivalue = int(value)
    if ivalue < minimum:
        raise GraphError(f"{name} must be an integer >= {minimum}, got {name}={ivalue}")
    return ivalue


def check_n(n: Any) -> int:
    return check_int(n, "n", 2)


def check_real(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise GraphError(f"{name} must be a real number, got {name}={value!r}")
    fvalue = float(value)
    if not math.isfinite(fvalue):
        raise GraphError(f"{name} must be finite, got {name}={fvalue!r}")
    return fvalue


def as_edge_array(n: int, edges: Any) -> IntArray:
    """Validate and normalise ``edges`` to the canonical ``(E, 2)`` int64 form.

    Accepts an array or any iterable of pairs, in either orientation, with duplicates.
    Raises :class:`GraphError` on self loops, out-of-range or non-integer indices.
    """
    if isinstance(edges, np.ndarray):
        arr = edges
    else:
        if not isinstance(edges, Iterable):
            raise GraphError(f"edges must be an iterable of (i, j) pairs, got {edges!r}")
        try:
            pairs = [tuple(e) for e in edges]
            arr = np.asarray(pairs) if pairs else np.empty((0, 2), dtype=np.int64)
        except (TypeError, ValueError) as exc:
            raise GraphError(f"edges must be an iterable of (i, j) pairs: {exc}") from exc
    if arr.size == 0:
        return np.empty((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise GraphError(f"edges must have shape (E, 2), got shape {arr.shape}")
    if arr.dtype.kind in "iu":
        iarr = arr.astype(np.int64)
    elif arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        iarr = arr.astype(np.int64)
    else:
        raise GraphError(f"edges must contain integer node indices, got dtype {arr.dtype}")
    bad = (iarr < 0) | (iarr >= n)
    if bad.any():
        row = int(np.nonzero(bad.any(axis=1))[0][0])
        raise GraphError(
            f"edge node indices must lie in 0..{n - 1} (n={n}), got edge "
            f"({iarr[row, 0]}, {iarr[row, 1]})"
        )
    loops = iarr[:, 0] == iarr[:, 1]
    if loops.any():
        nodes = sorted({int(v) for v in iarr[loops, 0]})
        raise GraphError(f"self loops are not allowed, got self loops at nodes {nodes}")
    lo = np.minimum(iarr[:, 0], iarr[:, 1])
    hi = np.maximum(iarr[:, 0], iarr[:, 1])
    # unique pairs in (lo, hi) order through one integer key per pair (hi < n): numpy's
    # np.unique(axis=0) compares rows as structured values in Python-level code, where a
    # SIGTERM arriving meanwhile came out as a TypeError (an internal error, exit 70)
    key = np.unique(lo * np.int64(n) + hi)
    return np.ascontiguousarray(np.column_stack([key // n, key % n]), dtype=np.int64)


def adjacency(n: int, edges: IntArray) -> sp.csr_array:
    data = np.ones(edges.shape[0], dtype=np.float64)
    import scipy.sparse as sp

    a = sp.coo_array((data, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    return a + a.T


def _component_roots(n: int, e: IntArray) -> IntArray:
    """Each node's smallest connected node, by hooking and pointer jumping over the edge
    array (numpy, no scipy import: a graph is checked at every scenario's build): every
    round hooks each root to the smallest root across its edges, then points every node
    at its root; a few rounds for any graph, each O(n + edges)."""
    parent = np.arange(n, dtype=np.int64)
    u, v = e[:, 0], e[:, 1]
    while True:
        pu, pv = parent[u], parent[v]
        if np.array_equal(pu, pv):
            return parent
        # roots only (every node points at a root here), always to a smaller one: no cycle
        np.minimum.at(parent, np.maximum(pu, pv), np.minimum(pu, pv))
        while True:
            up = parent[parent]
            if np.array_equal(up, parent):
                break
            parent = up


def connected_components(n: int, edges: Any) -> list[IntArray]:
    """Connected components of the graph ``(n, edges)``.

    Parameters
    ----------
    n : int
        Number of nodes (``>= 1``).
    edges : array_like or iterable of pairs
        Edges in any orientation; validated like :meth:`CommGraph.from_edges`.

    Returns
    -------
    list of ndarray
        One sorted int64 array of node indices per component, components ordered by their
        smallest node.
    """
    n = check_int(n, "n", 1)
    e = as_edge_array(n, edges)
    labels = _component_roots(n, e)
    order = np.argsort(labels, kind="stable")
    splits = np.nonzero(np.diff(labels[order]))[0] + 1
    comps = [np.ascontiguousarray(c, dtype=np.int64) for c in np.split(order, splits)]
    comps.sort(key=lambda c: int(c[0]))
    return comps


def format_component(c: IntArray) -> str:
    if c.size <= _MAX_LISTED_MEMBERS:
        return "{" + ", ".join(str(int(v)) for v in c) + "}"
    head = ", ".join(str(int(v)) for v in c[:3])
    tail = ", ".join(str(int(v)) for v in c[-2:])
    return "{" + f"{head}, ..., {tail}" + "}" + f" ({c.size} nodes)"


def disconnected_message(comps: list[IntArray]) -> str:
    listed = ", ".join(format_component(c) for c in comps[:_MAX_LISTED_COMPONENTS])
    more = len(comps) - _MAX_LISTED_COMPONENTS
    if more > 0:
        listed += f", ... and {more} more"
    return f"communication graph is disconnected: {len(comps)} components {listed}"


def round_up_sig(x: float, digits: int = 6) -> float:
    """Smallest ``digits``-significant-digit decimal not below ``x`` (for messages)."""
    if x <= 0.0:
        return 0.0
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    v = math.ceil(x / scale) * scale
    v = float(f"{v:.{digits}g}")
    while v < x:
        v = float(f"{v + scale:.{digits}g}")
    return v


def emst_longest_edge(points: FloatArray) -> float:
    """Longest edge of the Euclidean minimum spanning tree (Prim, O(n^2) time, O(n) memory).

    This is the smallest radius for which the disk graph on ``points`` is connected.
    """
    n = points.shape[0]
    if n < 2:
        return 0.0
    visited = np.zeros(n, dtype=bool)
    visited[0] = True
    best = np.linalg.norm(points - points[0], axis=1)
    best[0] = np.inf
    longest = 0.0
    for _ in range(n - 1):
        k = int(np.argmin(best))
        longest = max(longest, float(best[k]))
        visited[k] = True
        best[k] = np.inf
        d = np.linalg.norm(points - points[k], axis=1)
        upd = (~visited) & (d < best)
        best[upd] = d[upd]
    return longest
