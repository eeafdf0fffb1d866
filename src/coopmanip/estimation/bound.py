"""Cramér–Rao lower bound of the load estimation, for the scenario as run.

A *centralized* estimator that knows every applied force and torque and sees every
robot's noisy contact-velocity sample is a lower bound for any decentralized one. Its
data model (world frame, SI units)::

    v~_i(t_k) = v_C(t_k) + omega(t_k) (R(theta(t_k)) r_i)^perp + n_ik,  n_ik ~ N(0, sigma^2 I)
    m dv_C/dt = sum_i f_i,   J domega/dt = sum_i [(R(theta) r_i)^perp . f_i + tau_i],
    dtheta/dt = omega

with ``r_i`` the contact points relative to the CoM in the load's frame at the start of the
window. The parameters are ``p = (m, J, v_C(t_w), omega(t_w), r_1, ..., r_n)``: the
velocity, rotation rate and attitude at the window's start and the whole geometry are
nuisance parameters (the attitude is absorbed in ``r_i``: rotating every ``r_i`` and the
initial attitude together leaves the data unchanged). The Fisher information
``I = sum_k sum_i (dh_ik/dp)^T (dh_ik/dp) / sigma^2`` is accumulated along the true
trajectory with the logged wrenches (zero-order hold, 1 sample per sensor period), the
derivatives by central differences of the integrated model (all parameters in lockstep).
The bound of a quantity ``q(p)`` is ``sqrt(g^T I^+ g)``, ``g = dq/dp`` (infinite when
``g`` is outside the range of ``I``: the window does not determine it).

Quantities: ``m``, ``J``, ``z_C = mean(r_i)`` (the CoM seen from the contacts' centroid,
body frame), the length ``|r_i - r_j|`` of every graph edge; also ``m`` and ``J`` with the
geometry known (the information a window holds beyond the geometry).

Windows are those of the estimator (``estimation/schedule.py``): Step 1's fit window, Step
2.3's J regression, Step 3's z_C window, Step 4's mass regression, and the whole schedule
``[0, t4]``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip._jit import njit, njit_inline

if TYPE_CHECKING:
    from coopmanip.scenario.models import Scenario

__all__ = [
    "attainable",
    "bound_for_scenario",
    "bounds_from_fisher",
    "fisher_information",
    "windows_of",
]

#: names of the parameters in the order of ``fisher_information``
BASE_PARAMS = ("m", "J", "v_x", "v_y", "omega")


@njit_inline
def _perturbed_copies(p0: np.ndarray, par: np.ndarray, delta: np.ndarray, st: np.ndarray) -> None:
    """The central-difference copies of ``p0``: ``par[2j] = p0 + delta_j e_j``,
    ``par[2j+1] = p0 - delta_j e_j`` (steps relative to each parameter's scale), and each
    copy's state ``st = (v_x, v_y, omega, theta)`` at the window's start."""
    P = p0.shape[0]
    n = (P - 5) // 2
    scale_r = 0.0
    for i in range(n):
        scale_r = max(scale_r, abs(p0[5 + 2 * i]), abs(p0[6 + 2 * i]))
    for j in range(P):
        if j < 2:
            delta[j] = 1e-5 * abs(p0[j])
        elif j < 5:
            delta[j] = 1e-5 * (1.0 + abs(p0[j]))
        else:
            delta[j] = 1e-5 * max(scale_r, 1e-3)
    for c in range(2 * P):
        for j in range(P):
            par[c, j] = p0[j]
        jj = c // 2
        par[c, jj] += delta[jj] if c % 2 == 0 else -delta[jj]
    for c in range(2 * P):
        st[0, c] = par[c, 2]
        st[1, c] = par[c, 3]
        st[2, c] = par[c, 4]
        st[3, c] = 0.0


@njit_inline
def _add_sample(
    par: np.ndarray,
    st: np.ndarray,
    delta: np.ndarray,
    D: np.ndarray,
    out: np.ndarray,
    inv_s2: float,
) -> None:
    """One sample of every contact velocity: its derivatives ``D`` (2n, P) by central
    differences of the copies, ``D^T D / sigma^2`` added to the upper triangle of
    ``out``."""
    P = par.shape[1]
    n = (P - 5) // 2
    vx = st[0]
    vy = st[1]
    w = st[2]
    th = st[3]
    for j in range(P):
        cp = 2 * j
        cm = 2 * j + 1
        ccp = math.cos(th[cp])
        scp = math.sin(th[cp])
        ccm = math.cos(th[cm])
        scm = math.sin(th[cm])
        for i in range(n):
            rxp = ccp * par[cp, 5 + 2 * i] - scp * par[cp, 6 + 2 * i]
            ryp = scp * par[cp, 5 + 2 * i] + ccp * par[cp, 6 + 2 * i]
            rxm = ccm * par[cm, 5 + 2 * i] - scm * par[cm, 6 + 2 * i]
            rym = scm * par[cm, 5 + 2 * i] + ccm * par[cm, 6 + 2 * i]
            hxp = vx[cp] - w[cp] * ryp
            hyp = vy[cp] + w[cp] * rxp
            hxm = vx[cm] - w[cm] * rym
            hym = vy[cm] + w[cm] * rxm
            D[2 * i, j] = (hxp - hxm) / (2.0 * delta[j])
            D[2 * i + 1, j] = (hyp - hym) / (2.0 * delta[j])
    for a in range(P):
        for b in range(a, P):
            acc = 0.0
            for r in range(2 * n):
                acc += D[r, a] * D[r, b]
            out[a, b] += acc * inv_s2


@njit_inline
def _advance(
    par: np.ndarray, st: np.ndarray, forces: np.ndarray, torques: np.ndarray, k: int, dt: float
) -> None:
    """Advance every copy by control step ``k`` (zero-order-hold wrench, midpoint
    attitude)."""
    P = par.shape[1]
    n = (P - 5) // 2
    vx = st[0]
    vy = st[1]
    w = st[2]
    th = st[3]
    Fx = 0.0
    Fy = 0.0
    Tq = 0.0
    for i in range(n):
        Fx += forces[k, i, 0]
        Fy += forces[k, i, 1]
        Tq += torques[k, i]
    for c in range(2 * P):
        m = par[c, 0]
        J = par[c, 1]
        thm = th[c] + 0.5 * dt * w[c]
        cm_ = math.cos(thm)
        sm_ = math.sin(thm)
        T = Tq
        for i in range(n):
            rx = cm_ * par[c, 5 + 2 * i] - sm_ * par[c, 6 + 2 * i]
            ry = sm_ * par[c, 5 + 2 * i] + cm_ * par[c, 6 + 2 * i]
            T += -ry * forces[k, i, 0] + rx * forces[k, i, 1]
        wn = w[c] + dt * T / J
        th[c] += 0.5 * dt * (w[c] + wn)
        w[c] = wn
        vx[c] += dt * Fx / m
        vy[c] += dt * Fy / m


@njit
def _integrate_info(
    p0: np.ndarray,
    steps: np.ndarray,
    forces: np.ndarray,
    torques: np.ndarray,
    dt: float,
    every: int,
    sigma: float,
    out: np.ndarray,
    par: np.ndarray,
    delta: np.ndarray,
    st: np.ndarray,
    D: np.ndarray,
) -> None:
    """Accumulate the Fisher matrix of ``p0`` over control steps ``k0 .. k1-1``.

    ``p0`` (P,) the true parameters ``(m, J, v_x, v_y, omega, r_1x, r_1y, ...)``; ``steps``
    ``[k0, k1]`` indices into ``forces`` (K, n, 2) and ``torques`` (K, n); a sample is taken
    every ``every`` steps (counted from ``k0``) before the wrench of that step acts.
    ``out`` (P, P) receives the information; ``par`` (2P, P), ``delta`` (P,), ``st``
    (4, 2P) and ``D`` (2n, P) are work arrays (the kernel does not allocate).
    """
    P = p0.shape[0]
    _perturbed_copies(p0, par, delta, st)
    inv_s2 = 1.0 / (sigma * sigma)
    k0 = steps[0]
    k1 = steps[1]
    for k in range(k0, k1):
        if (k - k0) % every == 0:
            _add_sample(par, st, delta, D, out, inv_s2)
        _advance(par, st, forces, torques, k, dt)
    for a in range(P):
        for b in range(a):
            out[a, b] = out[b, a]


def fisher_information(
    m: float,
    J: float,
    v0: np.ndarray,
    omega0: float,
    r: np.ndarray,
    forces: np.ndarray,
    torques: np.ndarray,
    dt: float,
    sigma: float,
    k0: int = 0,
    k1: int | None = None,
    every: int = 1,
) -> np.ndarray:
    """Fisher information of ``p = (m, J, v_x, v_y, omega, r_1x, r_1y, ..., r_nx, r_ny)``.

    ``v0`` (m/s), ``omega0`` (rad/s) and ``r`` ((n, 2), m, the contacts relative to the CoM
    in the load's frame at step ``k0``) are the true values at step ``k0``; ``forces``
    ((K, n, 2), N, world frame) and ``torques`` ((K, n), N m) the wrench each robot applies
    over each control step of ``dt`` seconds; ``sigma`` (m/s) the noise std per component
    of each contact-velocity sample, taken every ``every`` steps. Returns ``(P, P)``.
    """
    if not sigma > 0.0:
        raise ValueError(f"sigma must be > 0 for a Cramér–Rao bound, got {sigma!r}")
    r = np.asarray(r, dtype=np.float64)
    p0 = np.concatenate([[m, J], np.asarray(v0, dtype=np.float64), [omega0], r.ravel()])
    K = forces.shape[0]
    k1 = K if k1 is None else min(k1, K)
    P = p0.size
    out = np.zeros((P, P))
    _integrate_info(
        p0,
        np.array([k0, k1], dtype=np.int64),
        np.ascontiguousarray(forces, dtype=np.float64),
        np.ascontiguousarray(torques, dtype=np.float64),
        float(dt),
        int(every),
        float(sigma),
        out,
        np.empty((2 * P, P)),
        np.empty(P),
        np.empty((4, 2 * P)),
        np.empty((r.size, P)),
    )
    return out


def _variance(info: np.ndarray, g: np.ndarray) -> float:
    """``g^T I^+ g``, or inf if ``g`` has a component in the null space of ``I``."""
    d = np.sqrt(np.maximum(np.diag(info), 1e-300))
    A = info / np.outer(d, d)  # unit diagonal: well scaled
    gs = g / d
    lam, U = np.linalg.eigh(A)
    tol = lam.max() * 1e-12
    c = U.T @ gs
    small = lam <= tol
    if np.any(np.abs(c[small]) > 1e-6 * max(float(np.linalg.norm(gs)), 1e-300)):
        return math.inf
    return float(np.sum(c[~small] ** 2 / lam[~small]))


def bounds_from_fisher(
    info: np.ndarray, m: float, J: float, r: np.ndarray, edges: np.ndarray
) -> dict[str, Any]:
    """Bounds (1-sigma std) of the reported quantities from a Fisher matrix.

    Returns ``{"m": {"abs", "rel"}, "J": ..., "m_geometry_known": ..., "J_geometry_known":
    ..., "z_C": {"abs": [x, y]} (m, body frame), "edges": {"abs": [...], "rel": [...],
    "rel_max"}}``; ``abs`` in SI units, ``rel`` as a fraction of the true value.
    """
    r = np.asarray(r, dtype=np.float64)
    n = r.shape[0]
    P = info.shape[0]

    def e(j: int) -> np.ndarray:
        g = np.zeros(P)
        g[j] = 1.0
        return g

    out: dict[str, Any] = {}
    for name, j, val in (("m", 0, m), ("J", 1, J)):
        sd = math.sqrt(_variance(info, e(j)))
        out[name] = {"abs": sd, "rel": sd / val}
    known = info[:5, :5]
    for name, j, val in (("m", 0, m), ("J", 1, J)):
        sd = math.sqrt(_variance(known, e(j)[:5]))
        out[f"{name}_geometry_known"] = {"abs": sd, "rel": sd / val}
    zc = []
    for comp in range(2):
        g = np.zeros(P)
        g[5 + comp :: 2] = 1.0 / n
        zc.append(math.sqrt(_variance(info, g)))
    out["z_C"] = {"abs": zc}
    ab, rel = [], []
    for i, j in np.asarray(edges, dtype=np.int64).reshape(-1, 2):
        d = r[i] - r[j]
        L = float(np.hypot(*d))
        g = np.zeros(P)
        g[5 + 2 * i : 7 + 2 * i] = d / L
        g[5 + 2 * j : 7 + 2 * j] = -d / L
        sd = math.sqrt(_variance(info, g))
        ab.append(sd)
        rel.append(sd / L)
    out["edges"] = {"abs": ab, "rel": rel, "rel_max": max(rel) if rel else None}
    return out


def windows_of(scenario: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """The estimator's windows (s) of a resolved scenario (its table,
    ``Scenario.as_dict()``), by name."""
    from coopmanip.estimation.edges import FIT_END, FIT_START

    e = scenario["estimator"]
    t1, t2, t3, t4, w = e["t1"], e["t2"], e["t3"], e["t4"], e["window"]
    return {
        "step1_edges": (FIT_START * t1, FIT_END * t1),
        "step2_J": (t1 + 2 * w, t2 - w),
        "step3_zC": (t2, t3 - w),
        "step4_m": (t3, t4 - w),
        "schedule": (0.0, t4),
    }


def bound_for_scenario(scenario: Scenario) -> dict[str, Any]:
    """The Cramér–Rao bounds of a resolved scenario (``scenario.loader.load_scenario``).

    Runs the scenario's estimation schedule (``[0, estimator.t4]``, controller off, every
    step logged) to obtain the wrenches the robots apply and the true trajectory, then
    evaluates the bound for each window of :func:`windows_of`. Returns a JSON-ready dict::

        {"sigma": .., "n": .., "mass": .., "inertia": .., "edges": [[i, j], ...],
         "edge_lengths": [...], "windows": {name: {"t": [t_a, t_b], "m": {"abs", "rel"},
         "J": ..., "m_geometry_known": .., "J_geometry_known": .., "z_C": {"abs": [x, y]},
         "edges": {"abs", "rel", "rel_max"}}}}

    Raises ``CoopmanipError`` if the scenario has no estimator or no sensor noise.
    """
    from coopmanip.errors import CoopmanipError
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import resolve_table
    from coopmanip.sim.engine import simulate

    table = scenario.as_dict()  # typed -> table bridge (issue 12)
    if not table["estimator"]["enabled"]:
        raise CoopmanipError("estimator.enabled: the bound needs the estimator's schedule (true)")
    sigma = float(table["sensors"]["sigma"])
    if not sigma > 0.0:
        raise CoopmanipError("sensors.sigma: the bound needs sensor noise (> 0 m/s)")
    t4 = float(table["estimator"]["t4"])
    s = dict(table)
    s["duration"] = t4
    s["controller"] = dict(s["controller"], type="none")
    s["log"] = dict(s["log"], every=1)
    spec = build_spec(resolve_table(s))
    # every step is logged: keep only the load and the wrenches (the robots' estimator
    # fields would take ~10x the memory), and run the estimator as in the scenario
    spec = dataclasses.replace(spec, log_fields={})
    a, _ = simulate(spec)
    dt = float(s["dt"])
    t = np.asarray(a["t"])
    forces = np.asarray(a["forces"], dtype=np.float64)
    torques = np.asarray(a["torques"], dtype=np.float64)
    body = np.asarray(spec.load.contacts_body, dtype=np.float64)  # (n, 2), CoM frame
    edges = np.asarray(spec.graph.edges, dtype=np.int64).reshape(-1, 2)
    m, J = float(spec.load.mass), float(spec.load.inertia)
    every = int(s["sensors"]["period_steps"])
    out: dict[str, Any] = {
        "sigma": sigma,
        "n": int(body.shape[0]),
        "mass": m,
        "inertia": J,
        "edges": edges.tolist(),
        "edge_lengths": [float(np.hypot(*(body[i] - body[j]))) for i, j in edges],
        "windows": {},
    }
    for name, (ta, tb) in windows_of(s).items():
        k0 = int(np.searchsorted(t, ta - 0.5 * dt))
        k1 = int(np.searchsorted(t, tb - 0.5 * dt))
        th = float(a["theta"][k0])
        c, sn = math.cos(th), math.sin(th)
        r = body @ np.array([[c, sn], [-sn, c]])  # R(theta) r: the frame at the window start
        info = fisher_information(
            m, J, a["v_C"][k0], float(a["omega"][k0]), r, forces, torques, dt, sigma,
            k0, k1, every,
        )  # fmt: skip
        res = bounds_from_fisher(info, m, J, r, edges)
        res["t"] = [float(t[k0]), float(t[min(k1, len(t) - 1)])]
        out["windows"][name] = res
    return out


#: median of |X| for X ~ N(0, 1): the typical error of an efficient unbiased estimator
MEDIAN_ABS_NORMAL = 0.6745


def attainable(quoted: float, schedule_bound: float) -> bool:
    """Whether an error ``quoted`` can be a typical error: not below the median absolute
    error ``0.6745 x bound`` of an efficient estimator using the whole schedule."""
    return quoted >= MEDIAN_ABS_NORMAL * schedule_bound
