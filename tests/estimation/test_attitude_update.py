"""The attitude update of Step 2.2 (``estimation.common.propagate_attitude``) against a
plain-Python statement of what it does, and the edge sums it rests on against the sums of
the rotated edge vectors.

The compiled update takes its sums in frame B and rotates them once, and multiplies by
reciprocals taken before the attitude is known; the reference below rotates every edge
vector and divides, in the order the update is described in. The two must agree to
round-off for any attitude, edge set, neighbour messages and gains.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.estimation import layout as E
from coopmanip.estimation.common import edge_sums, propagate_attitude
from coopmanip.estimation.robot import init_state
from coopmanip.robot import layout as L

coord = st.floats(-3.0, 3.0, allow_nan=False)
speed = st.floats(-2.0, 2.0, allow_nan=False)
edge = st.tuples(coord, coord, speed, speed, st.booleans())  # z^B, w, fresh
neighbour = st.tuples(
    st.floats(-4.0, 4.0, allow_nan=False),  # psi_j
    st.floats(-1.0, 1.0, allow_nan=False),  # omega_j (local)
    st.integers(0, 3),  # age of psi_j, rounds
    st.integers(1, 5),  # degree
    st.booleans(),  # psi_j defined
)


def _records(edges, neighbours, psi, w_prev, gain, tau, lat):
    dt = 1e-3
    n_in = len(edges)
    cfg = np.zeros(L.NCFG)
    cfg[L.C_DT] = dt
    cfg[E.C_DEG] = n_in
    cfg[E.C_PSI_GAIN] = gain
    cfg[E.C_PSI_TAU] = tau
    cfg[E.C_PSI_VREF] = 0.05
    cfg[E.C_LAT] = lat
    state = np.zeros(L.NSTATE)
    init_state(state)
    state[E.S_PSI] = psi
    state[E.S_TPSI] = 10.0
    state[E.S_WPAIR] = w_prev
    state[E.S_STAGE] = E.STAGE_TRACK
    inbox = np.zeros((max(n_in, 1), E.MSG_WIDTH_EST))
    ts = 10.0 + dt
    for sl, ((zx, zy, wx, wy, fresh), (pj, wj, age, dj, ok)) in enumerate(
        zip(edges, neighbours, strict=True)
    ):
        b = E.S_EDGE + sl * E.EW
        state[b + E.E_ZB : b + E.E_ZB + 2] = zx, zy
        state[b + E.E_W : b + E.E_W + 2] = wx, wy
        state[b + E.E_FRESH] = 1.0 if fresh else 0.0
        inbox[sl, L.MSG_VALID] = 1.0
        inbox[sl, E.MSG_PSI] = pj
        inbox[sl, E.MSG_WLOC] = wj
        inbox[sl, E.MSG_TPSI] = ts - age * dt
        inbox[sl, E.MSG_DEG] = dj
        inbox[sl, E.MSG_PSI_OK] = 1.0 if ok else 0.0
    return cfg, state, inbox, n_in, ts


def _rotated_sums(edges, psi):
    """The sums over fresh edges of the world-frame edge vectors, each rotated by psi."""
    c, s = math.cos(psi), math.sin(psi)
    cross = dot = zz = cnt = 0.0
    for zx, zy, wx, wy, fresh in edges:
        if not fresh:
            continue
        x, y = c * zx - s * zy, s * zx + c * zy
        cross += x * wy - y * wx
        dot += x * wx + y * wy
        zz += x * x + y * y
        cnt += 1.0
    return cross, dot, zz, cnt


def _reference(edges, neighbours, psi0, w_prev, gain, tau, lat, ts, t_prev=10.0, dt=1e-3):
    """propagate_attitude's update, written out: predict, edge rate, one-hop average,
    trapezoid, consensus on the circle, direction correction."""
    psi_pred = psi0 + w_prev * (ts - t_prev)
    cross, _dot, zz, _cnt = _rotated_sums(edges, psi_pred)
    wl = cross / zz if zz > 0.0 else w_prev
    w = wl
    if gain > 0.0:
        rates = [wl] + [wj for (_pj, wj, _a, _d, ok) in neighbours if ok]
        w = sum(rates) / len(rates)
    psi = psi0 + 0.5 * (ts - t_prev) * (w_prev + w)
    if gain > 0.0:
        corr = 0.0
        for pj, _wj, age, dj, ok in neighbours:
            if not ok or age * dt >= E.NOWN * dt:
                continue
            d = (pj + w * age * dt - psi + math.pi) % (2.0 * math.pi) - math.pi
            corr += d / (1.0 + max(len(edges), dj))
        psi += gain * corr / (2.0 * lat - 1.0)
    if tau > 0.0:
        _cross, dot, zz, cnt = _rotated_sums(edges, psi)
        den = w * w * zz + cnt * 0.05**2
        if den > 0.0:
            psi += min((ts - t_prev) / tau, 1.0) * (-w * dot) / den
    return psi, w, wl


@settings(max_examples=150, deadline=None)
@given(edges=st.lists(edge, min_size=1, max_size=4), psi=st.floats(-20.0, 20.0))
def test_edge_sums_equal_the_sums_of_the_rotated_edge_vectors(edges, psi) -> None:
    nb = [(0.0, 0.0, 0, 1, False)] * len(edges)
    _cfg, state, _inbox, n_in, _ts = _records(edges, nb, 0.0, 0.0, 0.0, 0.0, 1)
    got = edge_sums(state, n_in, math.cos(psi), math.sin(psi))
    want = _rotated_sums(edges, psi)
    scale = 1.0 + sum(abs(a) + abs(b) for a, b, *_ in edges) * (1.0 + 4.0)
    for g, w_ in zip(got, want, strict=True):
        assert abs(g - w_) <= 1e-14 * scale**2


@settings(max_examples=200, deadline=None)
@given(
    data=st.lists(st.tuples(edge, neighbour), min_size=1, max_size=4),
    psi=st.floats(-6.0, 6.0),
    w_prev=st.floats(-1.5, 1.5),
    gain=st.sampled_from([0.0, 0.3, 1.0]),
    tau=st.sampled_from([0.0, 0.05, 2.0]),
    lat=st.sampled_from([1.0, 2.0, 3.0]),
)
def test_attitude_update_matches_its_plain_statement(data, psi, w_prev, gain, tau, lat):
    edges = [e for e, _ in data]
    neighbours = [nb for _, nb in data]
    cfg, state, inbox, n_in, ts = _records(edges, neighbours, psi, w_prev, gain, tau, lat)
    c, s = propagate_attitude(cfg, state, inbox, n_in, ts)
    psi_ref, w_ref, wl_ref = _reference(edges, neighbours, psi, w_prev, gain, tau, lat, ts)
    assert abs(state[E.S_WLOC] - wl_ref) <= 1e-12 * (1.0 + abs(wl_ref))
    assert abs(state[E.S_WPAIR] - w_ref) <= 1e-12 * (1.0 + abs(w_ref))
    assert abs(state[E.S_PSI] - psi_ref) <= 1e-11 * (1.0 + abs(psi_ref))
    assert state[E.S_TPSI] == ts
    # the returned pair is the cosine and sine of the new attitude
    assert abs(c - math.cos(state[E.S_PSI])) <= 1e-14 and abs(s - math.sin(state[E.S_PSI])) <= 1e-14
