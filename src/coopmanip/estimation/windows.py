"""Whether the estimator's consensus windows are long enough for the communication graph.

Two of the estimator's iterations must have converged when their window ends: Step 2.1's
centroid iteration (``estimation.inertia.centroid_step``, Metropolis weights, gain
``1 / (2L - 1)`` for a latency of ``L`` rounds) and the ratio consensus of the averaging
windows (``estimation.averaging.avg_step``, each robot keeping ``1 / (d_i + 1)`` of its
mass and weight). How far they get in a window depends on the graph: on a line graph of
``n`` robots the slowest disagreement shrinks by about ``1 - 3.3 / n^2`` per round. With
paper-n10's schedule (5 s windows, 5,000 rounds) and load, a line of 50 robots leaves
1.1 % of the disagreement of Step 2.1's averaging, and its estimates were as accurate as
those of 10 robots; a line of 70 leaves 8 %, and its robots' ``z_i`` came out nine times
worse (0.18 m against 0.02 m, median over the robots) although every robot finished the
schedule and nothing was flagged.

:func:`consensus_residuals` runs both iterations, without noise or packet loss, on the
team's graph for a window's rounds, from the disagreement they meet in the estimator
(the contact points), and returns the fraction of it each leaves. Packet loss only slows
them further, so a window this finds too short is too short under any loss; with loss,
other parts of the estimator degrade too, which this does not see (paper-n10 with
``network.loss = 0.3``: z_i within 0.21 m for 30 robots, 0.028 m without loss, although
the centroid iteration, noise-free, ends within 2e-4 of its loss-free values). For a
window too short (:data:`MAX_RESIDUAL`), ``coopmanip.scenario.checks.consensus_failure``
gives the line that ``coopmanip run`` prints as a warning, and the run's ``estimation``
is marked failed (``coopmanip.runner``; ``coopmanip run`` exits with status 3).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from coopmanip._jit import njit
from coopmanip.estimation.common import metropolis
from coopmanip.network.graph import CommGraph

__all__ = [
    "MAX_RESIDUAL", "NEED_MARGIN", "ConsensusResiduals", "consensus_residuals", "rounds_needed",
]  # fmt: skip

#: the largest fraction of the initial disagreement a window may leave (see above: 1.1 %
#: gave the accuracy of a small team, 8 % did not)
MAX_RESIDUAL = 0.02


class ConsensusResiduals(NamedTuple):
    """The fraction of the initial disagreement (2-norm about the team mean) that each
    iteration leaves after the rounds asked for."""

    centroid: float  #: Step 2.1's centroid iteration
    averaging: float  #: the ratio consensus of the averaging windows


@njit
def _spread(x: np.ndarray, mean: np.ndarray) -> float:
    """The 2-norm of ``x`` (n, k) about ``mean`` (k,)."""
    acc = 0.0
    for i in range(x.shape[0]):
        for c in range(x.shape[1]):
            acc += (x[i, c] - mean[c]) ** 2
    return np.sqrt(acc)


@njit
def _centroid(indptr, indices, deg, hist, nxt, zero, rounds, stop_below):
    """The centroid iteration's error ``e(k+1) = e(k) - g W e(k - L + 1)`` (``W`` the
    Laplacian of Metropolis weights, ``g = 1 / (2L - 1)``; a message carries the value
    after its round's update, the inbox holds the messages of ``L`` rounds ago).
    ``hist`` (L, n, k): every slot the zero-mean initial error; ``nxt`` (n, k) scratch;
    ``zero`` (k,) zeros. Returns the error's 2-norm after ``rounds`` rounds (or once below
    ``stop_below`` times the initial one)."""
    lat, n, kk = hist.shape
    g = 1.0 / (2.0 * lat - 1.0)
    s0 = _spread(hist[0], zero)
    cur = lat - 1  # ring buffer: hist[cur] = e(k), hist[cur + 1] = e(k - L + 1)
    for r in range(rounds):
        old = hist[(cur + 1) % lat]
        now = hist[cur]
        for i in range(n):
            for c in range(kk):
                acc = 0.0
                for p in range(indptr[i], indptr[i + 1]):
                    j = indices[p]
                    acc += metropolis(deg[i], deg[j]) * (old[i, c] - old[j, c])
                nxt[i, c] = now[i, c] - g * acc
        cur = (cur + 1) % lat
        for i in range(n):
            for c in range(kk):
                hist[cur, i, c] = nxt[i, c]
        if stop_below > 0.0 and r % 50 == 49 and _spread(nxt, zero) < stop_below * s0:
            break
    return _spread(hist[cur], zero)


@njit
def _averaging(indptr, indices, deg, y, z, ny, nz, sent_y, sent_z, mean, rounds, stop_below):
    """The ratio consensus ``y(k+1) = s y(k) + A (s y(k - L))``, ``z`` alike
    (``s_i = 1 / (d_i + 1)``). ``y`` (n, k): the initial values; ``z`` (n,): ones;
    ``sent_y`` (L, n, k), ``sent_z`` (L, n): zeros (nothing in flight at the start);
    ``ny``, ``nz``: scratch; ``mean`` (k,) the mean of ``y``. Returns the 2-norm of
    ``y / z`` about it after ``rounds`` rounds (or once below ``stop_below`` times the
    initial spread)."""
    lat = sent_z.shape[0]
    n, kk = y.shape
    s0 = _spread(y, mean)
    spread = s0
    for r in range(rounds):
        slot = r % lat  # holds s y(k - L); s y(k) replaces it
        for i in range(n):
            az = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                az += sent_z[slot, indices[p]]
            nz[i] = z[i] / (deg[i] + 1.0) + az
            for c in range(kk):
                ay = 0.0
                for p in range(indptr[i], indptr[i + 1]):
                    ay += sent_y[slot, indices[p], c]
                ny[i, c] = y[i, c] / (deg[i] + 1.0) + ay
        acc = 0.0
        for i in range(n):
            sent_z[slot, i] = z[i] / (deg[i] + 1.0)
            z[i] = nz[i]
            for c in range(kk):
                sent_y[slot, i, c] = y[i, c] / (deg[i] + 1.0)
                y[i, c] = ny[i, c]
                acc += (y[i, c] / z[i] - mean[c]) ** 2
        spread = np.sqrt(acc)
        if stop_below > 0.0 and r % 50 == 49 and spread < stop_below * s0:
            break
    return spread


#: largest lifted state (robots x (latency + 1)) of the dense path: matrix powers by
#: squaring cost about 13 products of this size for 5,000 rounds, microseconds for the
#: presets; larger graphs run the compiled iterations round by round
DENSE_MAX = 160


def _dense(indptr, indices, deg, e0, cols, lat, rounds):
    """:func:`consensus_residuals` by powers of the iterations' lifted matrices (small
    graphs): the 2-norm of the centroid iteration's error from ``e0`` (n, 2), and per
    column of ``cols`` (n, k) the 2-norm of the ratio consensus's ``y / z`` about its
    mean."""
    n, k = cols.shape
    a = np.zeros((n, n))
    src = np.repeat(np.arange(n), np.diff(indptr))
    a[src, indices] = 1.0
    w = a / (1.0 + np.maximum(deg[:, None], deg[None, :]))
    lap = np.diag(w.sum(axis=1)) - w
    g = 1.0 / (2.0 * lat - 1.0)
    # centroid: [e(k), e(k-1), .., e(k-L+1)] -> e(k+1) = e(k) - g W e(k-L+1)
    m = np.zeros((lat * n, lat * n))
    m[:n, :n] = np.eye(n)
    m[:n, (lat - 1) * n :] -= g * lap
    for q in range(1, lat):
        m[q * n : (q + 1) * n, (q - 1) * n : q * n] = np.eye(n)
    e = (np.linalg.matrix_power(m, rounds) @ np.tile(e0, (lat, 1)))[:n]
    # ratio consensus: [y(k), s y(k-1), .., s y(k-L)] -> y(k+1) = s y(k) + A s y(k-L)
    sh = np.diag(1.0 / (deg + 1.0))
    p = np.zeros(((lat + 1) * n, (lat + 1) * n))
    p[:n, :n] = sh
    p[:n, lat * n :] = a
    p[n : 2 * n, :n] = sh
    for q in range(2, lat + 1):
        p[q * n : (q + 1) * n, (q - 1) * n : q * n] = np.eye(n)
    v = np.zeros(((lat + 1) * n, k + 1))
    v[:n, :k] = cols
    v[:n, k] = 1.0
    yz = (np.linalg.matrix_power(p, rounds) @ v)[:n]
    ratio = yz[:, :k] / yz[:, k : k + 1]
    return float(np.linalg.norm(e)), np.linalg.norm(ratio - cols.mean(axis=0), axis=0)


def consensus_residuals(
    graph: CommGraph, latency: int, rounds: int, points: np.ndarray, *, stop_below: float = 0.0
) -> ConsensusResiduals:
    """Run Step 2.1's two iterations on ``graph`` for ``rounds`` rounds, a message taking
    ``latency`` (>= 1) rounds, without noise or loss, from the disagreement they meet in
    the estimator, given by ``points`` (n, 2), the contact points (any frame of the load):
    the centroid iteration from ``x_i = 0``, whose error is ``-z_i`` (the point relative to
    the points' centroid G), and the ratio consensus of ``(x_i, |x_i|^2)`` (each of the
    three values its own consensus). Both are smooth along the boundary, the slowest kind
    of disagreement on a line or ring graph.

    Returns the fraction of its initial disagreement (2-norm about the team mean) each
    leaves: the centroid's over both coordinates, the averaging's the largest of its three
    values'. On a large graph (more than :data:`DENSE_MAX` lifted states) an iteration
    stops early once it leaves less than ``stop_below`` (its value is then that smaller
    figure). A graph without edges, of one robot or of coincident points: ``(0, 0)``.
    """
    n = graph.n
    pts = np.asarray(points, dtype=np.float64).reshape(n, 2)
    e0 = np.ascontiguousarray(pts - pts.mean(axis=0))
    cols = np.column_stack([e0, np.sum(e0 * e0, axis=1)])
    s0 = float(np.linalg.norm(e0))
    s_cols = np.linalg.norm(cols - cols.mean(axis=0), axis=0)
    if n < 2 or len(graph.indices) == 0 or not s0 > 0.0:
        return ConsensusResiduals(0.0, 0.0)
    lat = max(int(latency), 1)
    indptr = np.ascontiguousarray(graph.indptr, dtype=np.int64)
    indices = np.ascontiguousarray(graph.indices, dtype=np.int64)
    deg = np.diff(indptr).astype(np.float64)
    rounds, stop = int(rounds), float(stop_below)
    live = s_cols > 1e-12 * max(float(s_cols.max()), 1e-300)  # (a column all equal: none)
    if (lat + 1) * n <= DENSE_MAX:
        c_norm, a_norms = _dense(indptr, indices, deg, e0, cols, lat, rounds)
        averaging = float(np.max(a_norms[live] / s_cols[live]))
        return ConsensusResiduals(float(c_norm / s0), averaging)
    hist = np.repeat(e0[None], lat, axis=0)
    centroid = _centroid(indptr, indices, deg, hist, np.empty_like(e0), np.zeros(2), rounds, stop)
    averaging = 0.0
    for c in np.flatnonzero(live):
        col = np.ascontiguousarray(cols[:, c : c + 1])
        res = _averaging(
            indptr, indices, deg, col.copy(), np.ones(n), np.empty_like(col), np.empty(n),
            np.zeros((lat, n, 1)), np.zeros((lat, n)), col.mean(axis=0), rounds, stop,
        )  # fmt: skip
        averaging = max(averaging, res / float(s_cols[c]))
    return ConsensusResiduals(float(centroid / s0), float(averaging))


#: the margin on an extrapolated number of rounds (:func:`rounds_needed`)
NEED_MARGIN = 1.2


def rounds_needed(
    graph: CommGraph, latency: int, points: np.ndarray, target: float, rounds: int, left: float
) -> int | None:
    """About how many rounds the iterations of :func:`consensus_residuals` need to leave at
    most ``target``, for a window of ``rounds`` rounds that left ``left`` (> ``target``):
    they run once more for ``2 rounds``, the decay per round between the two is taken as
    the slowest mode's (the one that is left by then), extrapolated, and given a margin of
    :data:`NEED_MARGIN`. None when the second run shows no decay."""
    r2 = 2 * max(int(rounds), 1)
    left2 = max(consensus_residuals(graph, latency, r2, points))
    if left2 <= target:
        return r2
    if not 0.0 < left2 < left:
        return None
    per_round = np.log(left2 / left) / (r2 - rounds)  # < 0
    return int(np.ceil(NEED_MARGIN * (r2 + np.log(target / left2) / per_round)))
