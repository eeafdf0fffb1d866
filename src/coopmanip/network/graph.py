"""Communication graphs between robots.

A :class:`CommGraph` is an undirected, connected, simple graph on robots ``0 .. n-1``.
Communication is bidirectional (robot ``i`` hears ``j`` iff ``j`` hears ``i``), as assumed
by the average-consensus steps of the paper (docs/paper-notes.md, "Consensus"). The
consensus weights are not computed here: each robot computes its own from its degree and
its neighbours' (Metropolis weights, :func:`coopmanip.estimation.common.metropolis`).

Storage
-------
``edges`` is an ``(E, 2)`` int64 array, each row ``(i, j)`` with ``i < j``, rows sorted
lexicographically, without duplicates or self loops. Neighbour lists are exposed in CSR
form: the neighbours of robot ``i`` are ``indices[indptr[i]:indptr[i + 1]]``, sorted
ascending. ``csr_edge_ids[k]`` is the row of ``edges`` that CSR entry ``k`` belongs to,
so both directions of an edge share one id.

All arrays returned by properties (``edges``, ``indptr``, ``indices``, ``csr_edge_ids``,
``degrees``, ``distances()``) are C-contiguous int64 and **read-only** (they are cached
and shared); numba kernels accept them as they are. Use ``np.array(a)`` for a writable
copy.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

# networkx and scipy are imported where they are used: a process that only parses a
# scenario or prints a message does not pay for them (seconds of CPU per process)
if TYPE_CHECKING:
    import networkx as nx
    import scipy.sparse as sp

from coopmanip.network.connectivity import (
    GraphError,
    adjacency,
    as_edge_array,
    check_int,
    check_n,
    check_real,
    connected_components,
    disconnected_message,
    emst_longest_edge,
    round_up_sig,
)
from coopmanip.network.kinds import GRAPH_KINDS, build_graph

__all__ = [
    "GRAPH_KINDS",
    "CommGraph",
    "GraphError",
    "build_graph",
    "connected_components",
]

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


# --------------------------------------------------------------------------------------
# the graph
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class CommGraph:
    """Connected, undirected communication graph on robots ``0 .. n-1``.

    Parameters
    ----------
    n : int
        Number of robots, ``n >= 2``.
    edges : array_like, shape (E, 2)
        Edges; normalised on construction to int64 rows ``(i, j)`` with ``i < j``, sorted
        lexicographically, duplicates removed (either orientation accepted).

    Raises
    ------
    GraphError
        If ``n < 2``, an index is out of range, there is a self loop, or the graph is
        disconnected (the message lists the components).

    Notes
    -----
    Prefer the constructors (:meth:`line`, :meth:`ring`, :meth:`star`, :meth:`complete`,
    :meth:`grid`, :meth:`disk`, :meth:`from_edges`, :meth:`from_networkx`,
    :meth:`random_connected`) or :func:`build_graph`. Instances are immutable and
    hashable; two graphs are equal iff they have the same ``n`` and edge set.
    """

    n: int
    edges: IntArray

    def __post_init__(self) -> None:
        n = check_n(self.n)
        e = as_edge_array(n, self.edges)
        e.setflags(write=False)
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "edges", e)
        comps = connected_components(n, e)
        if len(comps) > 1:
            raise GraphError(disconnected_message(comps))

    # ---- identity ----------------------------------------------------------------------

    def __repr__(self) -> str:
        return f"CommGraph(n={self.n}, num_edges={self.num_edges})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CommGraph):
            return NotImplemented
        return self.n == other.n and np.array_equal(self.edges, other.edges)

    def __hash__(self) -> int:
        return hash((self.n, self.edges.tobytes()))

    # ---- structure ---------------------------------------------------------------------

    @property
    def num_edges(self) -> int:
        """Number of undirected edges ``E``."""
        return int(self.edges.shape[0])

    @cached_property
    def _csr(self) -> tuple[IntArray, IntArray, IntArray]:
        n, e = self.n, self.edges
        m = e.shape[0]
        src = np.concatenate([e[:, 0], e[:, 1]])
        dst = np.concatenate([e[:, 1], e[:, 0]])
        eid = np.concatenate([np.arange(m, dtype=np.int64), np.arange(m, dtype=np.int64)])
        order = np.lexsort((dst, src))
        indices = np.ascontiguousarray(dst[order], dtype=np.int64)
        edge_ids = np.ascontiguousarray(eid[order], dtype=np.int64)
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
        for a in (indptr, indices, edge_ids):
            a.setflags(write=False)
        return indptr, indices, edge_ids

    @property
    def indptr(self) -> IntArray:
        """CSR row pointers, shape ``(n + 1,)``, int64, read-only."""
        return self._csr[0]

    @property
    def indices(self) -> IntArray:
        """CSR neighbour indices, shape ``(2E,)``, int64, each row sorted, read-only."""
        return self._csr[1]

    @property
    def csr_edge_ids(self) -> IntArray:
        """Row of :attr:`edges` for each CSR entry, shape ``(2E,)``, int64, read-only."""
        return self._csr[2]

    def neighbors(self, i: int) -> IntArray:
        """Neighbours of robot ``i``, sorted ascending (read-only view into :attr:`indices`)."""
        if isinstance(i, bool) or not isinstance(i, numbers.Integral) or not 0 <= i < self.n:
            raise GraphError(f"i must be a robot index in 0..{self.n - 1}, got i={i!r}")
        i = int(i)
        return self.indices[self.indptr[i] : self.indptr[i + 1]]

    @cached_property
    def degrees(self) -> IntArray:
        """Node degrees, shape ``(n,)``, int64, read-only."""
        d = np.ascontiguousarray(np.diff(self.indptr), dtype=np.int64)
        d.setflags(write=False)
        return d

    @cached_property
    def max_degree(self) -> int:
        """Maximum degree ``Delta_max``."""
        return int(self.degrees.max())

    @staticmethod
    def components(n: int, edges: Any) -> list[IntArray]:
        """Connected components of ``(n, edges)``; see :func:`connected_components`.

        A constructed :class:`CommGraph` always has exactly one component, so this is a
        static helper for inspecting candidate edge sets before construction.
        """
        return connected_components(n, edges)

    # ---- adjacency and distances ------------------------------------------------------

    def adjacency_sparse(self) -> sp.csr_array:
        """Sparse symmetric adjacency matrix, ``(n, n)`` float64."""
        return adjacency(self.n, self.edges)

    @cached_property
    def _distances(self) -> IntArray:
        import scipy.sparse.csgraph as csgraph

        d = csgraph.shortest_path(self.adjacency_sparse(), directed=False, unweighted=True)
        out = np.ascontiguousarray(d, dtype=np.int64)
        out.setflags(write=False)
        return out

    def distances(self) -> IntArray:
        """Hop distances, shape ``(n, n)``, int64, read-only (BFS; O(n^2) memory)."""
        return self._distances

    def diameter(self) -> int:
        """Largest hop distance between two robots."""
        return int(self._distances.max())

    # ---- constructors ------------------------------------------------------------------

    @classmethod
    def from_edges(cls, n: int, edges: Any) -> CommGraph:
        """Graph from any iterable of ``(i, j)`` pairs (either orientation, duplicates ok).

        Raises
        ------
        GraphError
            On self loops, out-of-range indices, ``n < 2`` or a disconnected graph.
        """
        return cls(check_n(n), edges)

    @classmethod
    def line(cls, n: int) -> CommGraph:
        """Path ``0 - 1 - ... - (n-1)``; ``lambda_2 = 2(1 - cos(pi/n))``."""
        n = check_n(n)
        i = np.arange(n - 1, dtype=np.int64)
        return cls(n, np.column_stack([i, i + 1]))

    @classmethod
    def ring(cls, n: int) -> CommGraph:
        """Cycle on ``n >= 3`` robots; ``lambda_2 = 2(1 - cos(2 pi/n))``.

        For ``n == 2`` the cycle would double the single edge, so the result equals
        :meth:`line` ``(2)``.
        """
        n = check_n(n)
        if n == 2:
            return cls.line(2)
        i = np.arange(n, dtype=np.int64)
        return cls(n, np.column_stack([i, (i + 1) % n]))

    @classmethod
    def star(cls, n: int, center: int = 0) -> CommGraph:
        """Star with hub ``center``; ``lambda_2 = 1``, ``lambda_n = n``."""
        n = check_n(n)
        if isinstance(center, bool) or not isinstance(center, numbers.Integral):
            raise GraphError(f"center must be an integer in 0..{n - 1}, got center={center!r}")
        if not 0 <= center < n:
            raise GraphError(f"center must be an integer in 0..{n - 1}, got center={center}")
        others = np.array([k for k in range(n) if k != center], dtype=np.int64)
        return cls(n, np.column_stack([np.full(n - 1, int(center), dtype=np.int64), others]))

    @classmethod
    def complete(cls, n: int) -> CommGraph:
        """Complete graph; ``lambda_2 = lambda_n = n``."""
        n = check_n(n)
        i, j = np.triu_indices(n, 1)
        return cls(n, np.column_stack([i, j]))

    @classmethod
    def grid(cls, rows: int, cols: int) -> CommGraph:
        """4-neighbour ``rows x cols`` grid, node ``r * cols + c``; ``n = rows * cols >= 2``."""
        rows = check_int(rows, "rows", 1)
        cols = check_int(cols, "cols", 1)
        if rows * cols < 2:
            raise GraphError(f"grid needs n = rows * cols >= 2, got rows={rows}, cols={cols}")
        idx = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
        horiz = np.column_stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()])
        vert = np.column_stack([idx[:-1, :].ravel(), idx[1:, :].ravel()])
        return cls(rows * cols, np.concatenate([horiz, vert]))

    @classmethod
    def disk(cls, points: npt.ArrayLike, radius: float) -> CommGraph:
        """Unit-disk graph: edge ``(i, j)`` iff ``||p_i - p_j|| <= radius``.

        Parameters
        ----------
        points : array_like, shape (n, 2)
            Robot positions, m.
        radius : float
            Communication radius, m, ``> 0``.

        Raises
        ------
        GraphError
            If the graph is disconnected; the message names the components and the
            smallest connecting radius (longest edge of the Euclidean minimum spanning
            tree).
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise GraphError(f"points must have shape (n, 2), got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise GraphError("points must be finite")
        n = check_n(pts.shape[0])
        radius = check_real(radius, "radius")
        if radius <= 0.0:
            raise GraphError(f"radius must be > 0 (m), got radius={radius!r}")
        from scipy.spatial import cKDTree

        tree = cKDTree(pts)
        cand = tree.query_pairs(radius * (1.0 + 1e-9), output_type="ndarray")
        cand = np.asarray(cand, dtype=np.int64).reshape(-1, 2)
        dist = np.linalg.norm(pts[cand[:, 0]] - pts[cand[:, 1]], axis=1)
        edges = cand[dist <= radius]
        comps = connected_components(n, edges)
        if len(comps) > 1:
            need = round_up_sig(emst_longest_edge(pts))
            raise GraphError(
                f"{disconnected_message(comps)}; the disk graph needs radius >= {need:.6g}"
                f" to be connected (longest edge of the Euclidean minimum spanning tree),"
                f" got radius={radius:.6g}"
            )
        return cls(n, edges)

    @classmethod
    def from_networkx(cls, graph: nx.Graph) -> CommGraph:
        """Graph from an undirected networkx graph.

        If the nodes are exactly ``0 .. n-1`` they are kept; otherwise they are relabelled
        ``0 .. n-1`` in sorted order (``sorted(graph.nodes)``, so they must be mutually
        comparable). Directed graphs are rejected; multi-edges collapse to one edge;
        self loops raise :class:`GraphError`.
        """
        import networkx as nx

        if not isinstance(graph, nx.Graph):
            raise GraphError(f"graph must be a networkx.Graph, got {type(graph).__name__}")
        if graph.is_directed():
            raise GraphError(
                "graph must be undirected (communication is bidirectional); "
                "use graph.to_undirected() explicitly"
            )
        nodes = list(graph.nodes)
        n = check_n(len(nodes))
        if set(nodes) == set(range(n)):
            label = {v: v for v in nodes}
        else:
            try:
                ordered = sorted(nodes)
            except TypeError as exc:
                raise GraphError(
                    "networkx node labels must be 0..n-1 or mutually sortable "
                    "(they are relabelled in sorted order)"
                ) from exc
            label = {v: k for k, v in enumerate(ordered)}
        edges = [(label[u], label[v]) for u, v in graph.edges()]
        return cls.from_edges(n, edges)

    def to_networkx(self) -> nx.Graph:
        """The graph as :class:`networkx.Graph` with nodes ``0 .. n-1``."""
        import networkx as nx

        g = nx.Graph()
        g.add_nodes_from(range(self.n))
        g.add_edges_from((int(i), int(j)) for i, j in self.edges)
        return g

    @classmethod
    def random_connected(
        cls, n: int, p: float, seed: int | None = None, *, max_attempts: int = 100
    ) -> CommGraph:
        """Connected Erdos-Renyi ``G(n, p)`` graph, reproducible from ``seed``.

        ``G(n, p)`` is resampled up to ``max_attempts`` times until connected (conditional
        Erdos-Renyi distribution). If no sample is connected, the last one is connected by
        adding one random edge from each further component to a random node of the
        components before it (a random spanning tree over components), so the result is
        then no longer exactly Erdos-Renyi distributed.

        Parameters
        ----------
        n : int
            Number of robots, ``>= 2``.
        p : float
            Edge probability, ``0 < p <= 1``.
        seed : int, optional
            Seed for :func:`numpy.random.default_rng`.
        max_attempts : int
            Resampling budget, ``>= 1``.
        """
        n = check_n(n)
        p = check_real(p, "p")
        if not 0.0 < p <= 1.0:
            raise GraphError(f"p must lie in (0, 1], got p={p!r}")
        max_attempts = check_int(max_attempts, "max_attempts", 1)
        rng = np.random.default_rng(seed)
        edges = np.empty((0, 2), dtype=np.int64)
        comps: list[IntArray] = []
        for _ in range(max_attempts):
            parts = []
            for i in range(n - 1):
                j = np.nonzero(rng.random(n - i - 1) < p)[0] + (i + 1)
                if j.size:
                    parts.append(np.column_stack([np.full(j.size, i, dtype=np.int64), j]))
            edges = np.concatenate(parts) if parts else np.empty((0, 2), dtype=np.int64)
            comps = connected_components(n, edges)
            if len(comps) == 1:
                return cls(n, edges)
        extra = []
        for k in range(1, len(comps)):
            a = int(rng.choice(comps[k]))
            earlier = comps[int(rng.integers(k))]
            extra.append((int(rng.choice(earlier)), a))
        return cls(n, np.concatenate([edges, np.asarray(extra, dtype=np.int64)]))
