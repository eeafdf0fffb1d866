"""Tests for coopmanip.network.graph: structure, distances, networkx, errors."""

from __future__ import annotations

import re

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coopmanip.network.graph import (
    GRAPH_KINDS,
    CommGraph,
    GraphError,
    build_graph,
    connected_components,
)

# --------------------------------------------------------------------------------------
# shared invariant checks
# --------------------------------------------------------------------------------------


def check_structure(g: CommGraph) -> None:
    n, e = g.n, g.edges
    assert e.dtype == np.int64 and e.ndim == 2 and e.shape[1] == 2
    assert e.flags.c_contiguous
    assert np.all(e[:, 0] < e[:, 1])
    assert np.all((e >= 0) & (e < n))
    # sorted lexicographically, no duplicates
    if len(e) > 1:
        d = np.diff(e, axis=0)
        assert np.all((d[:, 0] > 0) | ((d[:, 0] == 0) & (d[:, 1] > 0)))
    for a, dt in ((g.indptr, np.int64), (g.indices, np.int64), (g.degrees, np.int64)):
        assert a.dtype == dt and a.flags.c_contiguous
    assert g.indptr.shape == (n + 1,) and g.indptr[0] == 0 and g.indptr[-1] == 2 * len(e)
    assert g.indices.shape == (2 * len(e),)
    # CSR <-> edges, symmetric, sorted rows
    csr_pairs = set()
    for i in range(n):
        nb = g.neighbors(i)
        assert np.all(np.diff(nb) > 0)
        assert i not in nb
        csr_pairs.update((i, int(j)) for j in nb)
    edge_pairs = {(int(i), int(j)) for i, j in e}
    assert csr_pairs == edge_pairs | {(j, i) for i, j in edge_pairs}
    assert len(csr_pairs) == 2 * len(e)
    # csr_edge_ids point at the right edge rows
    rows = np.repeat(np.arange(n), g.degrees)
    ids = g.csr_edge_ids
    assert np.array_equal(np.minimum(rows, g.indices), e[ids, 0])
    assert np.array_equal(np.maximum(rows, g.indices), e[ids, 1])
    assert np.array_equal(g.degrees, np.bincount(e.ravel(), minlength=n))
    assert g.max_degree == int(g.degrees.max())


def check_all(g: CommGraph) -> None:
    check_structure(g)
    assert nx.is_connected(g.to_networkx())


# --------------------------------------------------------------------------------------
# the named graphs
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 4, 7, 10, 25])
def test_line(n: int) -> None:
    g = CommGraph.line(n)
    assert g.num_edges == n - 1 and g.diameter() == n - 1
    check_all(g)


@pytest.mark.parametrize("n", [3, 4, 5, 8, 13])
def test_ring(n: int) -> None:
    g = CommGraph.ring(n)
    assert g.num_edges == n
    assert np.all(g.degrees == 2) and g.diameter() == n // 2
    check_all(g)


def test_ring_of_two_is_line() -> None:
    assert CommGraph.ring(2) == CommGraph.line(2)


@pytest.mark.parametrize("n", [2, 3, 6, 12])
def test_complete(n: int) -> None:
    g = CommGraph.complete(n)
    assert g.num_edges == n * (n - 1) // 2 and np.all(g.degrees == n - 1)
    assert g.diameter() == 1
    check_all(g)


@pytest.mark.parametrize(("n", "center"), [(3, 0), (5, 2), (9, 8)])
def test_star(n: int, center: int) -> None:
    g = CommGraph.star(n, center=center)
    assert g.degrees[center] == n - 1
    assert g.diameter() == 2
    check_all(g)


def test_grid() -> None:
    g = CommGraph.grid(3, 4)
    assert g.n == 12 and g.num_edges == 3 * 3 + 2 * 4
    assert g.diameter() == 2 + 3
    assert list(g.neighbors(5)) == [1, 4, 6, 9]
    check_all(g)
    assert CommGraph.grid(1, 5) == CommGraph.line(5)


# --------------------------------------------------------------------------------------
# distances, networkx
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 5, 11])
def test_line_distances(n: int) -> None:
    g = CommGraph.line(n)
    i = np.arange(n)
    d = g.distances()
    assert d.dtype == np.int64
    np.testing.assert_array_equal(d, np.abs(i[:, None] - i[None, :]))
    assert g.diameter() == n - 1


def test_ring_distances_match_networkx() -> None:
    g = CommGraph.ring(9)
    ref = dict(nx.all_pairs_shortest_path_length(g.to_networkx()))
    d = g.distances()
    for i in range(9):
        for j in range(9):
            assert d[i, j] == ref[i][j]
    assert g.diameter() == 4


def test_networkx_round_trip() -> None:
    g = CommGraph.random_connected(15, 0.3, seed=4)
    h = g.to_networkx()
    assert sorted(h.nodes) == list(range(15)) and h.number_of_edges() == g.num_edges
    assert CommGraph.from_networkx(h) == g
    assert hash(CommGraph.from_networkx(h)) == hash(g)


def test_from_networkx_relabels_sorted() -> None:
    h = nx.Graph([("c", "a"), ("a", "b")])
    g = CommGraph.from_networkx(h)
    # sorted: a -> 0, b -> 1, c -> 2
    assert g == CommGraph.from_edges(3, [(0, 1), (0, 2)])
    h2 = nx.path_graph([10, 20, 30, 40])
    assert CommGraph.from_networkx(h2) == CommGraph.line(4)
    with pytest.raises(GraphError, match="undirected"):
        CommGraph.from_networkx(nx.DiGraph([(0, 1), (1, 0)]))
    with pytest.raises(GraphError, match="disconnected"):
        CommGraph.from_networkx(nx.Graph([(0, 1), (2, 3)]))
    with pytest.raises(GraphError, match="self loop"):
        CommGraph.from_networkx(nx.Graph([(0, 1), (1, 1)]))
    with pytest.raises(GraphError, match="sortable"):
        CommGraph.from_networkx(nx.Graph([(0, "a"), ("a", (1, 2))]))


def test_arrays_are_read_only_and_cached() -> None:
    g = CommGraph.line(4)
    assert g.indptr is g.indptr and g.indices is g.indices
    for a in (g.edges, g.indptr, g.indices, g.degrees, g.distances()):
        assert not a.flags.writeable
    with pytest.raises(AttributeError):
        g.n = 5  # type: ignore[misc]


# --------------------------------------------------------------------------------------
# construction and errors
# --------------------------------------------------------------------------------------


def test_from_edges_normalises() -> None:
    g = CommGraph.from_edges(4, [(3, 2), (0, 1), (1, 0), (2, 1), (2, 3)])
    np.testing.assert_array_equal(g.edges, [[0, 1], [1, 2], [2, 3]])
    assert g == CommGraph.line(4)
    g2 = CommGraph.from_edges(4, (e for e in [[1, 2], [0, 1], [3, 2]]))
    assert g2 == g
    g3 = CommGraph.from_edges(4, np.array([[1.0, 0.0], [1.0, 2.0], [2.0, 3.0]]))
    assert g3 == g
    assert CommGraph(4, [(1, 0), (2, 1), (3, 2)]) == g
    assert repr(g) == "CommGraph(n=4, num_edges=3)"


def test_from_edges_errors() -> None:
    with pytest.raises(
        GraphError, match=r"disconnected: 2 components \{0, 1, 2\}, \{3, 4\}"
    ) as info:
        CommGraph.from_edges(5, [(0, 1), (1, 2), (3, 4)])
    assert isinstance(info.value, ValueError)
    with pytest.raises(GraphError, match=r"3 components \{0, 1\}, \{2\}, \{3\}"):
        CommGraph.from_edges(4, [(0, 1)])
    with pytest.raises(GraphError, match="disconnected: 3 components"):
        CommGraph.from_edges(3, [])
    with pytest.raises(GraphError, match="self loop"):
        CommGraph.from_edges(3, [(0, 1), (1, 2), (2, 2)])
    with pytest.raises(GraphError, match=r"0\.\.2"):
        CommGraph.from_edges(3, [(0, 1), (1, 3)])
    with pytest.raises(GraphError, match=r"0\.\.2"):
        CommGraph.from_edges(3, [(0, 1), (-1, 2)])
    with pytest.raises(GraphError, match="integer"):
        CommGraph.from_edges(3, [(0, 1), (1.5, 2)])
    with pytest.raises(GraphError, match="shape"):
        CommGraph.from_edges(3, [(0, 1, 2)])
    for ragged in ([(0, 1), (1, 2, 0)], [0, 1], 5):
        with pytest.raises(GraphError, match="edges"):
            CommGraph.from_edges(3, ragged)


def test_many_components_are_elided() -> None:
    edges = [(i, i + 1) for i in range(20)]
    with pytest.raises(GraphError) as info:
        CommGraph.from_edges(30, edges)
    msg = str(info.value)
    assert "10 components" in msg
    assert "{0, 1, 2, ..., 19, 20} (21 nodes)" in msg
    assert "... and 5 more" in msg
    assert len(msg) < 200


@pytest.mark.parametrize("bad", [0, 1, -3, 2.0, True, "4", None])
def test_n_below_two_raises(bad: object) -> None:
    for ctor in (CommGraph.line, CommGraph.ring, CommGraph.complete, CommGraph.star):
        with pytest.raises(GraphError, match="n"):
            ctor(bad)  # type: ignore[arg-type]
    with pytest.raises(GraphError, match="n must be an integer >= 2"):
        CommGraph.from_edges(bad, [])  # type: ignore[arg-type]


def test_other_parameter_errors() -> None:
    with pytest.raises(GraphError, match="center"):
        CommGraph.star(4, center=4)
    with pytest.raises(GraphError, match="rows"):
        CommGraph.grid(0, 3)
    with pytest.raises(GraphError, match="rows \\* cols >= 2"):
        CommGraph.grid(1, 1)
    with pytest.raises(GraphError, match="i must be a robot index"):
        CommGraph.line(3).neighbors(3)
    for p in (0.0, -0.2, 1.5):
        with pytest.raises(GraphError, match="p must lie in"):
            CommGraph.random_connected(5, p, seed=0)


def test_components_helper() -> None:
    comps = CommGraph.components(6, [(5, 4), (0, 2)])
    assert [c.tolist() for c in comps] == [[0, 2], [1], [3], [4, 5]]
    assert [c.tolist() for c in connected_components(3, [(0, 1), (1, 2)])] == [[0, 1, 2]]


def test_disk_graph() -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [3.0, 1.0]])
    g = CommGraph.disk(pts, 2.0)  # 0-1, 0-2 (1.414), 1-2, 2-3 (exactly 2: included)
    np.testing.assert_array_equal(g.edges, [[0, 1], [0, 2], [1, 2], [2, 3]])
    check_all(g)


def test_disk_disconnected_names_components_and_radius() -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [5.5, 0.0], [5.5, 3.0]])
    with pytest.raises(GraphError) as info:
        CommGraph.disk(pts, 1.0)
    msg = str(info.value)
    assert "disconnected: 3 components {0, 1}, {2, 3}, {4}" in msg
    assert "radius >= 4" in msg  # EMST longest edge: 1 -> 2 is 4.0 (4 -> 3 is 3.0)
    g = CommGraph.disk(pts, 4.0)
    assert g.n == 5


def test_disk_suggested_radius_connects() -> None:
    rng = np.random.default_rng(7)
    pts = rng.uniform(0.0, 10.0, size=(40, 2))
    with pytest.raises(GraphError, match=r"needs radius >= ([0-9.e+-]+)") as info:
        CommGraph.disk(pts, 0.5)
    need = float(re.search(r"needs radius >= ([0-9.e+-]+)", str(info.value)).group(1))
    ref = max(d["weight"] for *_, d in nx.minimum_spanning_edges(_complete_euclid(pts)))
    assert ref <= need <= ref * (1 + 1e-5)
    CommGraph.disk(pts, need)  # connected
    with pytest.raises(GraphError, match="disconnected"):
        CommGraph.disk(pts, ref * (1 - 1e-9))


def _complete_euclid(pts: np.ndarray) -> nx.Graph:
    h = nx.Graph()
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            h.add_edge(i, j, weight=float(np.linalg.norm(pts[i] - pts[j])))
    return h


def test_disk_errors() -> None:
    with pytest.raises(GraphError, match="radius"):
        CommGraph.disk(np.zeros((3, 2)), 0.0)
    with pytest.raises(GraphError, match="points"):
        CommGraph.disk(np.zeros((3, 3)), 1.0)
    with pytest.raises(GraphError, match="n must be"):
        CommGraph.disk(np.zeros((1, 2)), 1.0)
    # coincident points are always connected
    assert CommGraph.disk(np.zeros((3, 2)), 1e-3) == CommGraph.complete(3)


def test_random_connected_reproducible_and_fallback() -> None:
    a = CommGraph.random_connected(30, 0.15, seed=11)
    b = CommGraph.random_connected(30, 0.15, seed=11)
    assert a == b
    check_structure(a)
    # p tiny: resampling fails, spanning-tree fallback still yields a connected graph
    c = CommGraph.random_connected(20, 0.01, seed=3, max_attempts=2)
    assert c.n == 20 and c.num_edges >= 19
    assert CommGraph.random_connected(6, 1.0, seed=0) == CommGraph.complete(6)


# --------------------------------------------------------------------------------------
# build_graph
# --------------------------------------------------------------------------------------


def test_build_graph_dispatch() -> None:
    assert build_graph("line", 4) == CommGraph.line(4)
    assert build_graph("ring", 5) == CommGraph.ring(5)
    assert build_graph("star", 5, center=3) == CommGraph.star(5, center=3)
    assert build_graph("complete", 4) == CommGraph.complete(4)
    assert build_graph("grid", 6, rows=2, cols=3) == CommGraph.grid(2, 3)
    assert build_graph("grid", 6, rows=2) == CommGraph.grid(2, 3)
    assert build_graph("grid", 6, cols=2) == CommGraph.grid(3, 2)
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert build_graph("disk", 3, points=pts, radius=1.0) == CommGraph.line(3)
    assert build_graph("edges", 3, edges=[(1, 2), (0, 1)]) == CommGraph.line(3)
    assert build_graph("random", 8, p=0.5, seed=2) == CommGraph.random_connected(8, 0.5, 2)
    assert build_graph(" Line ", 3) == CommGraph.line(3)
    assert set(GRAPH_KINDS) == {"line", "ring", "star", "complete", "grid", "disk", "edges"} | {
        "random"
    }


def test_build_graph_errors() -> None:
    with pytest.raises(GraphError, match="line, ring, star, complete, grid, disk, edges, random"):
        build_graph("tree", 4)
    with pytest.raises(GraphError, match="n must be"):
        build_graph("line", 1)
    with pytest.raises(GraphError, match="radius"):
        build_graph("disk", 3, points=np.zeros((3, 2)))
    with pytest.raises(GraphError, match=r"points must have shape \(n, 2\) = \(4, 2\)"):
        build_graph("disk", 4, points=np.zeros((3, 2)), radius=1.0)
    with pytest.raises(GraphError, match="edges"):
        build_graph("edges", 3)
    with pytest.raises(GraphError, match="p"):
        build_graph("random", 5)
    with pytest.raises(GraphError, match="rows and/or cols"):
        build_graph("grid", 6)
    with pytest.raises(GraphError, match="rows must divide"):
        build_graph("grid", 7, rows=2)
    with pytest.raises(GraphError, match="rows \\* cols == n"):
        build_graph("grid", 7, rows=2, cols=3)
    with pytest.raises(GraphError, match="radius not used by kind='line'"):
        build_graph("line", 3, radius=1.0)
    with pytest.raises(GraphError, match="center not used"):
        build_graph("ring", 4, center=1)
    with pytest.raises(GraphError, match="center"):
        build_graph("star", 4, center=7)


# --------------------------------------------------------------------------------------
# property-based: random connected graphs
# --------------------------------------------------------------------------------------


@st.composite
def connected_edge_sets(draw: st.DrawFn) -> tuple[int, list[tuple[int, int]]]:
    n = draw(st.integers(min_value=2, max_value=18))
    perm = draw(st.permutations(list(range(n))))
    edges = []
    for k in range(1, n):  # random spanning tree on the permuted labels
        parent = draw(st.integers(min_value=0, max_value=k - 1))
        edges.append((perm[k], perm[parent]))
    extra = draw(
        st.lists(
            st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(lambda e: e[0] != e[1]),
            max_size=2 * n,
        )
    )
    return n, edges + extra


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(connected_edge_sets())
def test_random_connected_graph_invariants(data: tuple[int, list[tuple[int, int]]]) -> None:
    n, edges = data
    g = CommGraph.from_edges(n, edges)
    check_all(g)
    ref = nx.Graph(edges)
    assert g.num_edges == ref.number_of_edges()
    assert {tuple(e) for e in g.edges.tolist()} == {tuple(sorted(e)) for e in ref.edges}
    assert list(g.degrees) == [ref.degree[i] for i in range(n)]
    assert g.diameter() == nx.diameter(ref)
    assert CommGraph.from_networkx(g.to_networkx()) == g


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(min_value=2, max_value=25),
    p=st.floats(min_value=0.05, max_value=1.0),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
)
def test_random_connected_invariants(n: int, p: float, seed: int) -> None:
    g = CommGraph.random_connected(n, p, seed=seed)
    check_all(g)


@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(min_value=1, max_value=30),
    edges=st.lists(st.tuples(st.integers(0, 29), st.integers(0, 29)), max_size=40),
)
def test_components_equal_networkx_for_any_edge_set(n: int, edges: list) -> None:
    edges = [(a % n, b % n) for a, b in edges if a % n != b % n]
    ref = nx.Graph()
    ref.add_nodes_from(range(n))
    ref.add_edges_from(edges)
    expected = sorted(sorted(c) for c in nx.connected_components(ref))
    assert [c.tolist() for c in connected_components(n, edges)] == expected


def test_components_of_a_long_line_in_reverse_and_two_halves() -> None:
    n = 5000
    line = [(i + 1, i) for i in reversed(range(n - 1))]
    assert [c.size for c in connected_components(n, line)] == [n]
    cut = [e for e in line if e != (n // 2, n // 2 - 1)]
    comps = connected_components(n, cut)
    assert [c.tolist() for c in comps] == [list(range(n // 2)), list(range(n // 2, n))]
